"""Own-cell fire prediction: an auxiliary loss that makes the team *communicate* where the fire is.

Not in the paper. On FireCommander an action agent observes only its position; whether the cell under it
burns reaches it only through the perception agents' messages, and on fc-10x10 that one bit is about half
of the gap between the learned team and the expert (docs/investigations/fc-10x10.md, the oracle check).
This term asks each action agent to *predict* the bit from what it has after communication:

``loss_own_fire = coef * sum_i mean_t BCE(w . c_i(t) + b, y_i(t))``

where ``c_i(t)`` is agent ``i``'s ``(g, "comm_embedding")`` ``[*B, n_g, F]`` (its GRU state plus the
messages it attended to, the input of its action head), ``w, b`` a ``Linear(F, 1)`` of its own and
``y_i(t)`` ``(g, "own_cell_fire")`` ``[*B, n_g, 1]``, 1 when agent ``i``'s cell burns at step ``t``: the
label the env writes with ``own_cell_fire_label=True`` (mixture.envs.presets). The policy never observes
the label; its gradient flows through the attention channel into the perception agents' encoders, so the
messages learn to carry it. That is centralised training with decentralised execution: the label is used
in the update only, and an evaluated policy acts from its observations and messages as before.

Keys read: ``(g, "comm_embedding")`` of the evaluated segments, ``(g, "own_cell_fire")`` and
``("collector", "mask")`` of the input segments. Outputs: ``loss_own_fire`` and ``own_fire_accuracy``
(the share of agent-steps whose prediction has the label's sign; a diagnostic, no gradient).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives import LossModule

from mixture.errors import InputError
from mixture.modules.policy import MixturePolicy
from mixture.modules.rows import linear_rows
from mixture.objectives._utils import LossMaskKey, agent_mean, read_mask, require

#: The group whose agents predict their own cell, and the label's key within the group.
GROUP = "action"
LABEL = "own_cell_fire"


class OwnCellFireLoss(LossMaskKey, LossModule):
    """Binary cross-entropy of each action agent's prediction of whether its own cell burns.

    Args:
        policy: the ``MixturePolicy`` whose ``(group, "comm_embedding")`` is read (its comm channel's
            ``out_features`` sets the head's input size).
        coef: the weight of ``loss_own_fire``.
        group: the predicting group (``"action"``).
    """

    @dataclass
    class _AcceptedKeys:
        label: str = LABEL
        mask: NestedKey = ("collector", "mask")

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    def __init__(self, policy: MixturePolicy, coef: float = 1.0, *, group: str = GROUP) -> None:
        super().__init__()
        if group not in policy.agent_groups.groups:
            raise InputError(f"OwnCellFireLoss: the policy has no group {group!r} "
                             f"(groups {list(policy.agent_groups.groups)}); it applies to FireCommander")
        self.policy, self.coef, self.group = policy, coef, group
        self.head = nn.Linear(policy.feature_dim, 1)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self) -> list:
        """Every key ``forward`` reads: the policy's, the label and the mask."""
        keys = [*self.policy.in_keys, (self.group, self.tensor_keys.label), self.tensor_keys.mask]
        return [k for k in dict.fromkeys(keys) if k is not None]  # None: masking off

    @property
    def out_keys(self) -> list[str]:
        return ["loss_own_fire", "own_fire_accuracy"]

    def terms(self, td: TensorDictBase, evaluated: TensorDictBase) -> dict[str, torch.Tensor]:
        """``td``: input segments ``[B, T]`` (labels, mask); ``evaluated``: the policy's forward of them."""
        g = self.group
        label = require(td, (g, self.tensor_keys.label), type(self).__name__)
        feats = evaluated.get((g, "comm_embedding"))  # [B, T, n, F]
        logit = linear_rows(self.head, feats)  # [B, T, n, 1] (feats is a view: mixture.modules.rows)
        if label.shape != logit.shape:
            raise InputError(f"{type(self).__name__}: label {(g, self.tensor_keys.label)!r} has shape "
                             f"{tuple(label.shape)}, expected {tuple(logit.shape)}")
        label = label.to(logit.dtype)
        mask = read_mask(td, self.tensor_keys.mask)
        bce = F.binary_cross_entropy_with_logits(logit, label, reduction="none")
        loss = agent_mean(bce, mask, td.batch_dims).sum()
        with torch.no_grad():
            hit = ((logit > 0) == (label > 0.5)).to(logit.dtype)
            acc = agent_mean(hit, mask, td.batch_dims).mean()
        return {"loss_own_fire": self.coef * loss, "own_fire_accuracy": acc}

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``tensordict``: ``[B, T]`` segments (time last) with the labels."""
        if tensordict.batch_dims < 2:
            raise InputError(f"OwnCellFireLoss needs [B, T] segments (time last); got batch "
                             f"{list(tensordict.batch_size)}")
        evaluated = self.policy.evaluate(tensordict.copy())
        return TensorDict(self.terms(tensordict, evaluated), batch_size=[])
