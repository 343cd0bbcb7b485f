"""Communication between agents at the same timestep, after the GRU (docs/original.md#agent-architectures).

Each module reads every group's ``(g, "embedding")`` ``[*B, n_g, H]`` (the messages ``h_j``) and writes
``(g, "comm_embedding")`` ``[*B, n_g, out_features]``, the input of the action heads.

* ``AttentionComm``: one 2-head ``nn.MultiheadAttention`` and one ``LayerNorm`` shared by all classes over
  all agents of all groups, ``E = LayerNorm(H + ReLU(MHA(H, H, H)))``; no positional / identity embedding,
  so it is permutation-equivariant. Cost O(n^2) in the number of agents.
* ``ConcatComm``: the fully-connected channel; agent i's head reads ``[h_j for j != i] ++ [h_i]`` with the
  other agents of each class in a random order at every call (docs/original.md#within-class-shuffling);
  ``out_features = n_agents * H``.
* ``NoComm``: ``comm_embedding = embedding``.

All are differentiable: agent i's loss reaches agent j's encoder and GRU.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from mixture.errors import InputError
from mixture.modules.noise import in_vmap
from mixture.modules.shuffle import ClassGather
from mixture.modules.spec import AgentGroups


class _CommBase(TensorDictModuleBase):
    out_features: int

    def __init__(self, spec: AgentGroups, hidden: int) -> None:
        super().__init__()
        self.spec = spec
        self.hidden = hidden
        self.in_keys = [(g, "embedding") for g in spec.groups]
        self.out_keys = [(g, "comm_embedding") for g in spec.groups]


class NoComm(_CommBase):
    """No communication: ``(g, "comm_embedding") = (g, "embedding")``."""

    def __init__(self, spec: AgentGroups, hidden: int) -> None:
        super().__init__(spec, hidden)
        self.out_features = hidden

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        for g in self.spec.groups:
            td.set((g, "comm_embedding"), td.get((g, "embedding")))
        return td


class AttentionComm(_CommBase):
    """``LayerNorm(h + ReLU(MHA(h)))`` over all agents of all groups at one timestep (shared by classes)."""

    def __init__(self, spec: AgentGroups, hidden: int, num_heads: int = 2) -> None:
        super().__init__(spec, hidden)
        if hidden % num_heads:
            raise InputError(f"hidden width {hidden} is not divisible by num_heads={num_heads}")
        self.attention = nn.MultiheadAttention(hidden, num_heads, batch_first=True)
        self.norm = nn.LayerNorm(hidden)
        self.out_features = hidden

    def mix(self, h: torch.Tensor) -> torch.Tensor:
        """``LayerNorm(h + ReLU(MHA(h, h, h)))`` of ``h [R, N, H]``.

        The ``nn.MultiheadAttention`` written out with its own parameters (one ``in_proj``, the scaled dot
        product on strided views, ``out_proj``): the module's training path transposes and copies the
        whole batch several times; this is the same math (``mix_reference``) at a fraction of the cost."""
        mha = self.attention
        R, N, H = h.shape
        heads = mha.num_heads
        qkv = nn.functional.linear(h, mha.in_proj_weight, mha.in_proj_bias)  # [R, N, 3H]
        q, k, v = qkv.view(R, N, 3, heads, H // heads).permute(2, 0, 3, 1, 4).unbind(0)  # [R, h, N, d]
        o = attention(q, k, v)  # [R, h, N, d]
        att = mha.out_proj(o.transpose(1, 2).reshape(R, N, H))
        return self.norm(h + torch.relu(att))

    def mix_reference(self, h: torch.Tensor) -> torch.Tensor:
        """Reference: ``nn.MultiheadAttention`` itself (tests)."""
        att, _ = self.attention(h, h, h, need_weights=False)
        return self.norm(h + torch.relu(att))

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        hs = [td.get((g, "embedding")) for g in self.spec.groups]
        h = torch.cat(hs, dim=-2) if len(hs) > 1 else hs[0]  # [*B, N, H]
        lead = h.shape[:-2]
        e = self.mix(h.reshape(-1, *h.shape[-2:])).reshape(*lead, *h.shape[-2:])
        for g, part in zip(self.spec.groups, e.split(list(self.spec.teams.values()), dim=-2)):
            td.set((g, "comm_embedding"), part)
        return td


def attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """``softmax(q kᵀ / √d) v`` over ``[..., N, d]``: ``scaled_dot_product_attention``, or written out
    inside ``torch.vmap`` (a group of seeds), where SDPA has no batching rule and would loop per seed."""
    if in_vmap():
        w = torch.softmax(q @ (k.transpose(-1, -2) * q.shape[-1] ** -0.5), -1)
        return w @ v
    return nn.functional.scaled_dot_product_attention(q, k, v)


class ConcatComm(_CommBase):
    """Fully-connected channel: agent i reads ``[h_j, j != i (within-class shuffled)] ++ [h_i]``."""

    def __init__(self, spec: AgentGroups, hidden: int, *, shuffle: bool = True) -> None:
        super().__init__(spec, hidden)
        self.gather = nn.ModuleDict(
            {g: ClassGather(spec.teams, g, include_self=False, shuffle=shuffle) for g in spec.groups}
        )
        self.out_features = spec.n_agents * hidden

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        hs = {g: td.get((g, "embedding")) for g in self.spec.groups}
        for g in self.spec.groups:
            if self.spec.n_agents == 1:
                td.set((g, "comm_embedding"), hs[g])
                continue
            others = self.gather[g](hs)  # [*B, n_g, (N-1) H]
            td.set((g, "comm_embedding"), torch.cat([others, hs[g]], dim=-1))
        return td


COMM_TYPES = {"attention": AttentionComm, "concat": ConcatComm, "none": NoComm}


def make_comm(kind: str, spec: AgentGroups, hidden: int, **kwargs) -> _CommBase:
    """``kind`` in ``"attention" | "concat" | "none"``."""
    if kind not in COMM_TYPES:
        raise InputError(f"unknown comm {kind!r}; choose one of {sorted(COMM_TYPES)}")
    return COMM_TYPES[kind](spec, hidden, **kwargs)
