"""MIM reverse models: reconstruct agent i's message ``h_i`` from what the others sent
(docs/original.md#mim-reverse-models).

Both variants predict ``h_i`` (agent i's GRU output, ``(g, "embedding")``) from the other agents'
``[logits_j, h_j]`` and agent i's own logits — **never from h_i itself**. The original attention variant
(``FullAttentionMIMAgents``) also fed ``h_i`` as one of its tokens, so it could copy its target (a bug,
docs/original.md#mim-reverse-models); this re-implementation excludes it in both variants. ``logits`` are the
raw head outputs ``[message_logits, logits]`` of the same forward pass.

* ``MLPMimDecoder`` (``RecurrentMIMAgents2``): per receiver class, an MLP on
  ``[logits_j, h_j for j != i (within-class shuffled)] ++ [logits_i]`` -> width -> ReLU -> width -> ReLU -> H.
* ``AttentionMimDecoder`` (``FullAttentionMIMAgents`` without the leak): tokens
  ``t_j = ReLU(Linear_class(j)([logits_j, h_j]))`` for j != i and ``q_i = ReLU(Linear_class(i)(logits_i))``;
  a 2-head attention per receiver class over ``[q_i, t_j...]``, output at ``q_i``; ReLU; one ``Linear(H, H)``
  shared by all classes. Attention is permutation-invariant over the keys, so no shuffle is needed.

Keys read: ``(g, "logits")`` [, ``(g, "message_logits")``], ``(g, "embedding")`` ``[*B, n_g, H]``.
Keys written: ``(g, "mim_prediction")`` ``[*B, n_g, H]``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from mixture.errors import InputError
from mixture.modules.critic import mlp
from mixture.modules.shuffle import ClassGather
from mixture.modules.spec import AgentGroups


class _MimBase(TensorDictModuleBase):
    def __init__(self, spec: AgentGroups, hidden: int) -> None:
        super().__init__()
        if spec.n_agents < 2:
            raise InputError("a MIM decoder needs at least two agents (it reconstructs h_i from the others)")
        self.spec, self.hidden = spec, hidden
        self.in_keys = [(g, "logits") for g in spec.groups] + [(g, "embedding") for g in spec.groups]
        if spec.comm_size:
            self.in_keys += [(g, "message_logits") for g in spec.groups]
        self.out_keys = [(g, "mim_prediction") for g in spec.groups]

    def _logits(self, td: TensorDictBase, g: str) -> torch.Tensor:
        z = td.get((g, "logits"))
        if self.spec.comm_size:
            z = torch.cat([td.get((g, "message_logits")), z], -1)
        return z


class MLPMimDecoder(_MimBase):
    """MLP reverse model per receiver class (MixTURE easy)."""

    def __init__(
        self, spec: AgentGroups, hidden: int, width: int | None = None, *, shuffle: bool = True
    ) -> None:
        super().__init__(spec, hidden)
        width = width or hidden
        dims = {g: spec.n_logits(g) + hidden for g in spec.groups}
        self.gather = nn.ModuleDict(
            {g: ClassGather(spec.teams, g, include_self=False, shuffle=shuffle) for g in spec.groups}
        )
        self.nets = nn.ModuleDict(
            {g: mlp(self.gather[g].in_features(dims) + spec.n_logits(g), width, hidden) for g in spec.groups}
        )

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        logits = {g: self._logits(td, g) for g in self.spec.groups}
        tokens = {g: torch.cat([logits[g], td.get((g, "embedding"))], -1) for g in self.spec.groups}
        for g in self.spec.groups:
            x = torch.cat([self.gather[g](tokens), logits[g]], -1)
            td.set((g, "mim_prediction"), self.nets[g](x))
        return td


class AttentionMimDecoder(_MimBase):
    """Attention reverse model per receiver class (MixTURE medium/hard), without the target leak."""

    def __init__(self, spec: AgentGroups, hidden: int, num_heads: int = 2) -> None:
        super().__init__(spec, hidden)
        self.token = nn.ModuleDict({g: nn.Linear(spec.n_logits(g) + hidden, hidden) for g in spec.groups})
        self.query = nn.ModuleDict({g: nn.Linear(spec.n_logits(g), hidden) for g in spec.groups})
        self.attention = nn.ModuleDict(
            {g: nn.MultiheadAttention(hidden, num_heads, batch_first=True) for g in spec.groups}
        )
        self.out = nn.Linear(hidden, hidden)  # shared by all classes
        self.gather = nn.ModuleDict(
            {g: ClassGather(spec.teams, g, include_self=False, shuffle=False) for g in spec.groups}
        )
        # ``[n_g, N]``: True at receiver i's own token among all N stacked tokens (masked out of its keys)
        N, offset = spec.n_agents, 0
        for g in spec.groups:
            n = spec.teams[g]
            mask = torch.zeros(n, N, dtype=torch.bool)
            mask[torch.arange(n), offset + torch.arange(n)] = True
            self.register_buffer(f"_self_mask_{g}", mask, persistent=False)
            offset += n

    def _tokens(self, td: TensorDictBase):
        logits = {g: self._logits(td, g) for g in self.spec.groups}
        tokens = {
            g: torch.relu(self.token[g](torch.cat([logits[g], td.get((g, "embedding"))], -1)))
            for g in self.spec.groups
        }
        return logits, tokens

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        """For receiver i of class g: keys / values are its own query token and every other agent's token.

        Computed against **all** N tokens at once (one key / value projection of the stacked tokens per
        receiver class, one batched score product) with the score of i's own token masked to -inf, which
        equals attending over ``[q_i, t_j, j != i]`` (attention is order-invariant over the keys) without
        gathering an ``[n, N - 1]`` copy of the keys per receiver (``forward_reference``)."""
        logits, tokens = self._tokens(td)
        H = self.hidden
        t_all = (
            torch.cat([tokens[g] for g in self.spec.groups], -2)
            if len(tokens) > 1
            else tokens[self.spec.groups[0]]
        )
        lead, N = t_all.shape[:-2], t_all.shape[-2]
        t_all = t_all.reshape(-1, N, H)  # [R, N, H]
        R = t_all.shape[0]
        for g in self.spec.groups:
            n = self.spec.teams[g]
            mha = self.attention[g]
            heads, d = mha.num_heads, H // mha.num_heads
            w, b = mha.in_proj_weight, mha.in_proj_bias
            q = torch.relu(self.query[g](logits[g])).reshape(R, n, -1)  # [R, n, H]
            own = nn.functional.linear(q, w, b).view(R, n, 3, heads, d)  # the receiver's own token
            qq, qk, qv = own.permute(2, 0, 3, 1, 4).unbind(0)  # [R, h, n, d]
            kv = nn.functional.linear(t_all, w[H:], b[H:]).view(R, N, 2, heads, d)
            k, v = kv.permute(2, 0, 3, 1, 4).unbind(0)  # [R, h, N, d]
            scale = d**-0.5
            s_own = (qq * qk).sum(-1, keepdim=True) * scale  # [R, h, n, 1]
            s_all = torch.matmul(qq, k.transpose(-1, -2)) * scale  # [R, h, n, N]
            s_all = s_all.masked_fill(getattr(self, f"_self_mask_{g}"), float("-inf"))
            att = torch.cat([s_own, s_all], -1).softmax(-1)
            o = att[..., :1] * qv + torch.matmul(att[..., 1:], v)  # [R, h, n, d]
            o = mha.out_proj(o.transpose(1, 2).reshape(R, n, H))
            td.set((g, "mim_prediction"), self.out(torch.relu(o)).reshape(*lead, n, H))
        return td

    def forward_reference(self, td: TensorDictBase) -> TensorDictBase:
        """Reference (tests): attention over the gathered ``[q_i, t_j, j != i]`` of every receiver."""
        logits, tokens = self._tokens(td)
        H = self.hidden
        for g in self.spec.groups:
            mha = self.attention[g]
            heads, d = mha.num_heads, H // mha.num_heads
            w, b = mha.in_proj_weight, mha.in_proj_bias
            q = torch.relu(self.query[g](logits[g]))  # [*B, n, H]
            qq, qk, qv = nn.functional.linear(q, w, b).chunk(3, -1)  # the receiver's own token
            kv = {c: nn.functional.linear(t, w[H:], b[H:]) for c, t in tokens.items()}  # [*B, n_c, 2H]
            others = self.gather[g](kv).unflatten(-1, (-1, 2 * H))  # [*B, n, N-1, 2H]
            k = torch.cat([qk.unsqueeze(-2), others[..., :H]], -2)  # [*B, n, N, H]
            v = torch.cat([qv.unsqueeze(-2), others[..., H:]], -2)
            qh = qq.unflatten(-1, (heads, d))  # [*B, n, h, d]
            kh, vh = k.unflatten(-1, (heads, d)), v.unflatten(-1, (heads, d))  # [*B, n, N, h, d]
            att = torch.einsum("...hd,...khd->...hk", qh, kh).mul(d**-0.5).softmax(-1)
            o = mha.out_proj(torch.einsum("...hk,...khd->...hd", att, vh).flatten(-2))  # [*B, n, H]
            td.set((g, "mim_prediction"), self.out(torch.relu(o)))
        return td


def make_mim_decoder(
    spec,
    hidden: int,
    kind: str = "attention",
    *,
    num_heads: int = 2,
    shuffle: bool = True,
    width: int | None = None,
) -> _MimBase:
    """``kind`` in ``"mlp" | "attention"``; ``hidden`` is the policy width (the size of ``h_i``)."""
    spec = AgentGroups.coerce(spec)
    if kind == "mlp":
        return MLPMimDecoder(spec, hidden, width, shuffle=shuffle)
    if kind == "attention":
        return AttentionMimDecoder(spec, hidden, num_heads)
    raise InputError(f"unknown MIM decoder kind {kind!r}; choose 'mlp' or 'attention'")
