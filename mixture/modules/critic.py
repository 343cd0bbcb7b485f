"""Centralised critic, one MLP per class (docs/original.md#centralised-critic).

For agent i of class c: input ``[obs_j, onehot(a_j) for every other agent j (class blocks in env order,
agents within a class in a random order at each call)] ++ [obs_i]`` -> ``Linear(width) -> ReLU ->
Linear(width) -> ReLU -> Linear(1)`` (final weight x 0.01). Not recurrent. It sees every observation and
the **other** agents' current actions, never agent i's own action. With messages (``comm_size``) an
agent's action encoding is ``[onehot(message), onehot(action)]`` (docs/original.md#observation-encoding).

Keys read: ``(g, "observation")`` ``[*B, n_g, obs_dim_g]``, ``(g, "action")`` ``[*B, n_g]`` int64
[, ``(g, "message")``] for every group. Keys written: ``(g, "state_value")`` ``[*B, n_g, 1]``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from mixture.modules.heads import scaled_linear
from mixture.modules.shuffle import ClassGather
from mixture.modules.spec import AgentGroups, check_index, check_tensor


def encode_actions(
    td: TensorDictBase,
    spec: AgentGroups,
    g: str,
    *,
    what: str,
    validate: bool = True,
    action_key: str = "action",
    message_key: str = "message",
    dtype: torch.dtype | None = None,
) -> torch.Tensor:
    """``[onehot(message), onehot(action)]`` of group ``g``: ``[*B, n_g, action_dim_g]`` of ``dtype``
    (default: torch's default dtype); the indices may be of any integer dtype."""
    n = spec.teams[g]
    read = (
        (lambda k, size: check_index(td, (g, k), n, size, what=what))
        if validate
        else (lambda k, size: td.get((g, k)))
    )
    a = nn.functional.one_hot(read(action_key, spec.n_actions[g]).long(), spec.n_actions[g])
    if spec.comm_size:
        m = nn.functional.one_hot(read(message_key, spec.comm_size).long(), spec.comm_size)
        a = torch.cat([m, a], -1)
    return a.to(torch.get_default_dtype() if dtype is None else dtype)


def read_observation(td: TensorDictBase, spec: AgentGroups, g: str, *, what: str, validate: bool = True,
                     dtype: torch.dtype | None = None):
    """``(g, "observation")`` ``[*B, n_g, obs_dim_g]``, checked (shape, finite, ``dtype``) if ``validate``."""
    key = (g, "observation")
    if validate:
        return check_tensor(td, key, (spec.teams[g], spec.obs_dims[g]), what=what, dtype_float=True,
                            dtype=dtype)
    return td.get(key)


def mlp(in_features: int, width: int, out_features: int, *, head_scale: float | None = None) -> nn.Sequential:
    """``Linear -> ReLU -> Linear -> ReLU -> Linear`` (final weight scaled by ``head_scale``)."""
    last = scaled_linear(width, out_features, head_scale) if head_scale else nn.Linear(width, out_features)
    return nn.Sequential(nn.Linear(in_features, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU(), last)


class CentralCritic(TensorDictModuleBase):
    """Per-class centralised value ``V_i`` over all observations and the other agents' one-hot actions."""

    def __init__(
        self,
        spec: AgentGroups,
        width: int = 64,
        *,
        shuffle: bool = True,
        validate: bool = True,
        value_key: str = "state_value",
    ) -> None:
        super().__init__()
        self.spec, self.width, self.validate, self.value_key = spec, width, validate, value_key
        feat = {g: spec.obs_dims[g] + spec.action_dim(g) for g in spec.groups}
        self.gather = nn.ModuleDict(
            {g: ClassGather(spec.teams, g, include_self=False, shuffle=shuffle) for g in spec.groups}
        )
        self.nets = nn.ModuleDict(
            {
                g: mlp(self.gather[g].in_features(feat) + spec.obs_dims[g], width, 1, head_scale=0.01)
                for g in spec.groups
            }
        )
        self.in_keys = [(g, "observation") for g in spec.groups] + [(g, "action") for g in spec.groups]
        if spec.comm_size:
            self.in_keys += [(g, "message") for g in spec.groups]
        self.out_keys = [(g, value_key) for g in spec.groups]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        what = type(self).__name__
        dtype = next(self.parameters()).dtype
        obs = {
            g: read_observation(td, self.spec, g, what=what, validate=self.validate, dtype=dtype)
            for g in self.spec.groups
        }
        feats = {
            g: torch.cat([obs[g], encode_actions(td, self.spec, g, what=what, validate=self.validate,
                                                 dtype=dtype)], -1)
            for g in self.spec.groups
        }
        for g in self.spec.groups:
            parts = [obs[g]]
            if self.spec.n_agents > 1:
                parts.insert(0, self.gather[g](feats))
            td.set((g, self.value_key), self.nets[g](torch.cat(parts, -1)))
        return td


def make_critic(spec, width: int = 64, *, shuffle: bool = True, validate: bool = True) -> CentralCritic:
    """Centralised critic per class (``width`` = policy width: 64 for 5x5, 256 otherwise)."""
    return CentralCritic(AgentGroups.coerce(spec), width, shuffle=shuffle, validate=validate)
