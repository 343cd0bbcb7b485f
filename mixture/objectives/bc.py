"""Behavioural cloning of integer expert actions over recurrent segments (docs/original.md#bctrainer,
#bc-hidden-state-bug).

``loss_bc = coef * sum_i mean_t(-log pi_i(a_t [, m_t] | history))`` over every agent of every group, the
policy re-run in recurrent mode over ``[B, T]`` demo segments. TorchRL's own ``BCLoss`` cannot do this
with integer actions of a ``ProbabilisticActor`` (docs/torchrl_notes.md#behaviour-cloning).

Demos carry no hidden state: a missing ``(g, "rhs")`` starts each segment from zeros; ``"is_init"``
marks episode starts. ``forward`` runs the policy on a copy of its input and returns the losses only, so
to carry the state from segment to segment (the original ``BCTrainer``) run the policy yourself
(``policy.evaluate`` under ``torchrl.modules.set_recurrent_mode(True)``) and copy the
``("next", g, "rhs")`` of a segment's last step into the next segment's ``(g, "rhs")``, detached. The
trainer does not carry it: each segment starts from its stored state or zeros, which keeps the BC state
independent of the PPO minibatch (fixing the original's bug, docs/original.md#bc-hidden-state-bug).

Keys read: ``(g, "observation")``, ``(g, "action")`` [``(g, "message")``], optional ``(g, "rhs")``,
``"is_init"``, ``("collector", "mask")``. Output: ``loss_bc`` [, with ``own_fire``
(an ``OwnCellFireLoss`` on the same policy): ``loss_own_fire``, ``own_fire_accuracy`` of the same forward].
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


class BCLoss(LossMaskKey, LossModule):
    """Negative log-likelihood of the expert's integer actions (and messages)."""

    @dataclass
    class _AcceptedKeys:
        action: str = "action"
        message: str = "message"
        mask: NestedKey = ("collector", "mask")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(self, policy: MixturePolicy, coef: float = 1.0, *, own_fire=None) -> None:
        super().__init__()
        self.policy, self.coef = policy, coef
        self.own_fire = own_fire

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        if self.own_fire is not None and "mask" in kwargs:  # the own-fire term reads the same segments
            self.own_fire.set_keys(mask=kwargs["mask"])

    def _mask_subs(self) -> list:
        return [] if self.own_fire is None else [self.own_fire]

    def terms(self, td: TensorDictBase, evaluated: TensorDictBase) -> dict[str, torch.Tensor]:
        keys = self.tensor_keys
        mask = read_mask(td, keys.mask)
        total = None
        for lp, _ in self.policy.log_prob(
            evaluated, td, action_key=keys.action, message_key=keys.message
        ).values():
            nll = -agent_mean(lp, mask, td.batch_dims).sum()
            total = nll if total is None else total + nll
        return {"loss_bc": self.coef * total}

    @property
    def in_keys(self) -> list:
        """Every key ``forward`` reads (TorchRL's ``LossModule.in_keys``): the policy's, the expert's actions
        (and messages) and the mask [, the own-fire term's label]."""
        k, groups = self.tensor_keys, self.policy.agent_groups
        keys = list(self.policy.in_keys)
        for g in groups.groups:
            keys.append((g, k.action))
            if groups.comm_size:
                keys.append((g, k.message))
        keys.append(k.mask)
        if self.own_fire is not None:
            keys += [(self.own_fire.group, self.own_fire.tensor_keys.label), self.own_fire.tensor_keys.mask]
        return [key for key in dict.fromkeys(keys) if key is not None]  # None: masking off

    @property
    def out_keys(self) -> list[str]:
        return ["loss_bc"] + ([] if self.own_fire is None else self.own_fire.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``tensordict``: expert ``[B, T]`` segments (time last)."""
        if tensordict.batch_dims < 2:
            raise InputError(f"BCLoss needs [B, T] demo segments (time last); got batch "
                             f"{list(tensordict.batch_size)}")
        evaluated = self.policy.evaluate(tensordict.copy())
        out = self.terms(tensordict, evaluated)
        if self.own_fire is not None:
            out.update(self.own_fire.terms(tensordict, evaluated))
        return TensorDict(out, batch_size=[])
