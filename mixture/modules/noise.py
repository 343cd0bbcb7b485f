"""The modules' random draws, with one stream per seed inside a seed group's ``torch.vmap``.

Every random number the modules draw (the sampler's Gumbel noise, the within-class shuffles, the
gradient penalty's interpolation weights) comes from :func:`uniform`. Outside ``torch.vmap`` that is
``torch.rand`` on torch's global RNG, exactly what a solo run always drew. Inside a vmapped call over a
group of seeds (mixture.training.ensemble) run under :func:`seed_streams`, seed ``k`` draws from its own
``torch.Generator``, which holds the state its solo run's global RNG would hold at that point: the draws
of seed ``k`` in a group are the draws of its solo run (no randomness shared across seeds, and the group
reproduces each seed's solo stream).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence

import torch
from torch._C._functorch import _add_batch_dim, maybe_current_level

_streams: list[Sequence[torch.Generator]] = []


def in_vmap() -> bool:
    """Whether the caller runs inside a ``torch.vmap``."""
    return maybe_current_level() is not None


@contextlib.contextmanager
def seed_streams(generators: Sequence[torch.Generator]) -> Iterator[None]:
    """Inside this context, :func:`uniform` under one ``torch.vmap`` level of size ``len(generators)``
    draws seed ``k``'s values from ``generators[k]``."""
    _streams.append(list(generators))
    try:
        yield
    finally:
        _streams.pop()


def uniform(*shape: int, dtype: torch.dtype | None = None, device=None) -> torch.Tensor:
    """``torch.rand(*shape)``: global RNG outside vmap; per-seed generators inside a vmapped group."""
    if _streams and in_vmap():
        gens, level = _streams[-1], maybe_current_level()
        with torch._C._DisableFuncTorch():  # plain draws (vmap would batch each one itself)
            phys = torch.stack([torch.rand(shape, generator=g, dtype=dtype, device=device) for g in gens])
        return _add_batch_dim(phys, 0, level)
    return torch.rand(shape, dtype=dtype, device=device)


def uniform_like(t: torch.Tensor) -> torch.Tensor:
    """``torch.rand_like(t)`` through :func:`uniform` (``t``'s per-seed shape inside vmap)."""
    return uniform(*t.shape, dtype=t.dtype, device=t.device)
