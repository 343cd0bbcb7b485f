"""Per-class policy heads and the categorical sampler (docs/original.md#policy-heads).

``GroupHeads`` maps ``(g, "comm_embedding")`` ``[*B, n_g, F]`` to ``(g, "logits")`` ``[*B, n_g, A_g]``
and, when the env has a discrete message (``comm_size = M``), ``(g, "message_logits")`` ``[*B, n_g, M]``
(one ``Linear`` per class, final weight x 0.01 as ``reduce_head_weights=True``).

``CategoricalSampler`` draws ``(g, "action")`` ``[*B, n_g]`` int64 (and ``(g, "message")``) from those
logits and writes ``(g, "action_log_prob")`` ``[*B, n_g]``, the **joint** log-probability of action and
message (the heads are independent; docs/original.md#policy-heads). It samples unless the exploration type is
``DETERMINISTIC`` / ``MODE`` (argmax), like the original, which always samples.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type

from mixture.modules.noise import uniform_like
from mixture.modules.rows import linear_rows
from mixture.modules.spec import AgentGroups, check_index


def scaled_linear(in_features: int, out_features: int, scale: float = 0.01) -> nn.Linear:
    """``nn.Linear`` with its weight (not bias) multiplied by ``scale`` (docs/original.md#initialisation)."""
    layer = nn.Linear(in_features, out_features)
    with torch.no_grad():
        layer.weight.mul_(scale)
    return layer


class GroupHeads(TensorDictModuleBase):
    """One ``Linear(in_features, n_actions [+ comm_size])`` per class.

    Reads ``(g, "comm_embedding")``; writes ``(g, "logits")`` and (with messages) ``(g, "message_logits")``.
    """

    def __init__(self, spec: AgentGroups, in_features: int) -> None:
        super().__init__()
        self.spec = spec
        self.heads = nn.ModuleDict({g: scaled_linear(in_features, spec.n_logits(g)) for g in spec.groups})
        self.in_keys = [(g, "comm_embedding") for g in spec.groups]
        self.out_keys = [(g, "logits") for g in spec.groups]
        if spec.comm_size:
            self.out_keys += [(g, "message_logits") for g in spec.groups]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        for g in self.spec.groups:
            # the class's slice of the joint attention output: one matrix product for the group's vmap too
            out = linear_rows(self.heads[g], td.get((g, "comm_embedding")))
            if self.spec.comm_size:
                a = self.spec.n_actions[g]
                td.set((g, "logits"), out[..., :a])
                td.set((g, "message_logits"), out[..., a:])
            else:
                td.set((g, "logits"), out)
        return td


def _gumbel_argmax(logits: torch.Tensor) -> torch.Tensor:
    u = uniform_like(logits).clamp(1e-20, 1.0)
    return (logits - torch.log(-torch.log(u))).argmax(-1)


def joint_log_prob(
    td: TensorDictBase,
    spec: AgentGroups,
    g: str,
    *,
    actions: TensorDictBase | None = None,
    action_key: str = "action",
    message_key: str = "message",
    what: str = "log_prob",
    with_entropy: bool = False,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Log-probability ``[*B, n_g]`` of the stored ``(g, action_key)`` (+ ``(g, message_key)``), read from
    ``actions`` (default ``td``), under the logits in ``td``; optionally the joint entropy ``[*B, n_g]``."""
    actions = td if actions is None else actions
    n = spec.teams[g]
    parts = [((g, "logits"), (g, action_key), spec.n_actions[g])]
    if spec.comm_size:
        parts.append(((g, "message_logits"), (g, message_key), spec.comm_size))
    lp = ent = None
    for lkey, akey, size in parts:
        logp = torch.log_softmax(td.get(lkey), dim=-1)
        act = check_index(actions, akey, n, size, what=what)
        term = logp.gather(-1, act.unsqueeze(-1)).squeeze(-1)
        lp = term if lp is None else lp + term
        if with_entropy:
            e = -(logp.exp() * logp).sum(-1)
            ent = e if ent is None else ent + e
    return lp, ent


class CategoricalSampler(TensorDictModuleBase):
    """Sample integer actions (and messages) from the heads' logits; write their joint log-prob.

    Reads ``(g, "logits")`` [, ``(g, "message_logits")``]; writes ``(g, "action")`` [, ``(g, "message")``]
    ``[*B, n_g]`` int64 and ``(g, "action_log_prob")`` ``[*B, n_g]``.
    """

    def __init__(self, spec: AgentGroups) -> None:
        super().__init__()
        self.spec = spec
        self.in_keys = [(g, "logits") for g in spec.groups]
        self.out_keys = [(g, "action") for g in spec.groups] + [(g, "action_log_prob") for g in spec.groups]
        if spec.comm_size:
            self.in_keys += [(g, "message_logits") for g in spec.groups]
            self.out_keys += [(g, "message") for g in spec.groups]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        mode = exploration_type()
        greedy = mode in (ExplorationType.DETERMINISTIC, ExplorationType.MODE)
        for g in self.spec.groups:
            heads = [("logits", "action")]
            if self.spec.comm_size:
                heads.append(("message_logits", "message"))
            lp = None
            for lkey, akey in heads:
                logits = td.get((g, lkey))
                a = logits.argmax(-1) if greedy else _gumbel_argmax(logits)
                td.set((g, akey), a)
                term = torch.log_softmax(logits, -1).gather(-1, a.unsqueeze(-1)).squeeze(-1)
                lp = term if lp is None else lp + term
            td.set((g, "action_log_prob"), lp)
        return td
