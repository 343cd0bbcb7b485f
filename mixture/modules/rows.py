"""``Linear`` over the rows of a ``[*B, F]`` tensor as one 2-D matrix product, whatever its strides.

Inside ``torch.vmap`` (a group of seeds with stacked weights, mixture.training.ensemble), ``nn.Linear`` on a
non-contiguous input of three or more dims does not fold it into one matrix: it expands the weight per row
and runs ``prod(B) * S`` products of ``[1, F] @ [F, O]`` (``bmm``), forward and backward. A solo run folds
it either way (its weight requires grad), so this changes nothing there but the copy ``reshape`` makes.
Measured: docs/performance.md, seeds in parallel (2026-12-24).
"""

from __future__ import annotations

import torch
from torch import nn


def linear_rows(layer: nn.Linear, x: torch.Tensor) -> torch.Tensor:
    """``layer(x)`` for ``x [*B, F]``, computed on ``x.reshape(-1, F)``; returns ``[*B, O]``."""
    if x.dim() <= 2:
        return layer(x)
    return layer(x.reshape(-1, x.shape[-1])).unflatten(0, x.shape[:-1])
