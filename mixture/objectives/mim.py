"""MIM loss: ``loss_mim = coef * sum_i MSE(decoder_i(...), h_i)`` (docs/original.md#mim-reverse-models).

``h_i`` is agent i's GRU output ``(g, "embedding")`` of the same policy forward; the MSE is the mean over
the batch and the features, summed over agents. Nothing is detached by default (the original lets the MIM
gradient shape ``h_i`` and the logits too); ``detach_target=True`` stops the gradient through the target.
The decoder never reads ``h_i`` (see ``mixture.modules.mim``; the original attention variant leaked it).
The original never trained the MLP decoder of MixTURE-easy (not in any optimiser, a bug:
docs/original.md#untrained-modules); here its parameters are part of this loss and get gradients.

Keys read: those of the policy, plus ``("collector", "mask")`` if present. Output: ``loss_mim``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from mixture.errors import InputError
from mixture.modules.policy import MixturePolicy
from mixture.objectives._utils import LossMaskKey, agent_mean, read_mask


class MIMLoss(LossMaskKey, LossModule):
    """Message reconstruction loss of a MIM decoder on the policy's own forward pass."""

    @dataclass
    class _AcceptedKeys:
        mask: NestedKey = ("collector", "mask")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(
        self, policy: MixturePolicy, decoder, coef: float = 0.01, *, detach_target: bool = False
    ) -> None:
        super().__init__()
        self.policy, self.decoder, self.coef, self.detach_target = policy, decoder, coef, detach_target

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def terms(self, td: TensorDictBase, evaluated: TensorDictBase) -> dict[str, torch.Tensor]:
        mask = read_mask(td, self.tensor_keys.mask)
        pred = self.decoder(evaluated)
        total = None
        for g in self.policy.agent_groups.groups:
            h = evaluated.get((g, "embedding"))
            if self.detach_target:
                h = h.detach()
            mse = agent_mean((pred.get((g, "mim_prediction")) - h) ** 2, mask, td.batch_dims).sum()
            total = mse if total is None else total + mse
        return {"loss_mim": self.coef * total}

    @property
    def in_keys(self) -> list:
        """Every key ``forward`` reads: the policy's and the mask."""
        return [k for k in dict.fromkeys([*self.policy.in_keys, self.tensor_keys.mask]) if k is not None]

    @property
    def out_keys(self) -> list[str]:
        return ["loss_mim"]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if tensordict.batch_dims < 2:
            raise InputError(f"MIMLoss needs [B, T] segments (time last); got batch "
                             f"{list(tensordict.batch_size)}")
        evaluated = self.policy.evaluate(tensordict.copy())
        return TensorDict(self.terms(tensordict, evaluated), batch_size=[])
