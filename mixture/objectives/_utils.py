"""Small helpers shared by the losses: masks, per-agent reductions, the optimiser."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from mixture.errors import InputError
from mixture.modules.spec import MissingKeyError


class LossMaskKey:
    """TorchRL's ``LossModule.loss_mask_key``, read and written as this loss's ``mask`` tensor key.

    The losses of this library mask padded segment steps with one entry, their ``mask`` tensor key
    (``set_keys(mask=...)``; default ``("collector", "mask")``, which TorchRL's ``SliceSampler`` with
    ``pad_output=True`` and the trainer's segments write). A TorchRL user sets ``loss.loss_mask_key``
    instead: ``"auto"`` selects that default entry, a ``NestedKey`` another entry, and ``None`` turns
    masking off (every position counts). A loss holding sub-losses (``_mask_subs``) hands the setting on.
    """

    @property
    def loss_mask_key(self) -> NestedKey | None:
        return self.tensor_keys.mask

    @loss_mask_key.setter
    def loss_mask_key(self, value: NestedKey | None) -> None:
        if isinstance(value, str) and value == "auto":
            value = self.default_keys().mask
        elif value is not None and not isinstance(value, str) and not (
            isinstance(value, tuple) and value and all(isinstance(v, str) for v in value)
        ):
            raise InputError(f"loss_mask_key must be 'auto', None or a NestedKey (a str or a tuple of str), "
                             f"got {value!r}")
        self.tensor_keys.mask = value
        for sub in self._mask_subs():
            sub.loss_mask_key = value

    def _mask_subs(self) -> list:
        """The sub-losses that read the same segments' mask."""
        return []


def read_mask(td: TensorDictBase, key: NestedKey | None) -> torch.Tensor | None:
    """The validity mask ``[*B]`` bool (padded steps of short segments are False), or ``None``."""
    if key is None:
        return None
    mask = td.get(key, None)
    if mask is None:
        return None
    if tuple(mask.shape) != tuple(td.batch_size):
        raise InputError(
            f"mask {key!r} has shape {tuple(mask.shape)}, expected the batch {tuple(td.batch_size)}"
        )
    return mask.bool()


def agent_mean(x: torch.Tensor, mask: torch.Tensor | None, batch_dims: int) -> torch.Tensor:
    """Mean of ``x [*B, n, *F]`` over the batch dims (and features), per agent: returns ``[n]``."""
    if x.dim() > batch_dims + 1:
        x = x.flatten(batch_dims + 1).mean(-1)
    if mask is None:
        return x.flatten(0, batch_dims - 1).mean(0) if batch_dims else x
    m = mask.reshape(*mask.shape, *([1] * (x.dim() - mask.dim()))).to(x.dtype)
    total = (x * m).flatten(0, batch_dims - 1).sum(0)
    return total / m.flatten(0, batch_dims - 1).sum(0).clamp_min(1.0)


def agent_standardize(x: torch.Tensor, mask: torch.Tensor | None, batch_dims: int, eps: float = 1e-8):
    """``(x - mean) / (std + eps)`` per agent over the (valid) batch entries; ``x [*B, n]``.

    ``std`` is the unbiased sample std (``torch.std``)."""
    mean = agent_mean(x, mask, batch_dims)
    if mask is None:
        std = (
            x.flatten(0, batch_dims - 1).std(0)
            if x.flatten(0, batch_dims - 1).shape[0] > 1
            else torch.zeros_like(mean)
        )
    else:
        m = mask.reshape(*mask.shape, 1).to(x.dtype)
        cnt = m.flatten(0, batch_dims - 1).sum(0)
        var = (((x - mean) ** 2) * m).flatten(0, batch_dims - 1).sum(0) / (cnt - 1).clamp_min(1.0)
        std = var.sqrt()
    return (x - mean) / (std + eps)


def require(td: TensorDictBase | None, key: NestedKey, what: str) -> torch.Tensor:
    if td is None:
        raise MissingKeyError(f"{what}: no input TensorDict")
    value = td.get(key, None)
    if value is None:
        raise MissingKeyError(f"{what}: missing key {key!r} in the input TensorDict")
    return value


def make_adam(params, **kwargs) -> torch.optim.Adam:
    """Adam with the fused CPU kernel when this torch has it (3x faster than the per-tensor loop on the
    ~50 small tensors of a MixTURE model), else the default implementation."""
    params = list(params)
    try:
        return torch.optim.Adam(params, fused=True, **kwargs)
    except RuntimeError:  # this torch has no fused CPU Adam (before 2.4)
        return torch.optim.Adam(params, **kwargs)
