"""Per-class recurrent encoder: ``Linear + ReLU -> GRU`` (docs/original.md#recurrent-encoder), one parameter
set per agent class.

All agents of a class share the weights, so each group costs one batched matmul per layer (no loop over
agents). The hidden state is handled the TorchRL way:

* **step mode** (collection, default): reads ``(g, "rhs")`` ``[*B, n_g, 1, H]`` (zeros if absent),
  zeroes it where the root ``"is_init"`` ``[*B, 1]`` is True, runs one GRU step and writes
  ``(g, "embedding")`` ``[*B, n_g, H]`` and ``("next", g, "rhs")`` ``[*B, n_g, 1, H]``;
* **recurrent mode** (inside ``torchrl.modules.set_recurrent_mode(True)``, which every ``LossModule``
  enters): the input is laid out ``[*B, T]`` with time as the **last** batch dim; the stored
  ``(g, "rhs")`` of step 0 starts each row and the state is zeroed wherever ``is_init`` is True (also in
  the middle of a row), which is MixTURE's "stored state at segment start, no burn-in"
  (docs/original.md#ppotrainer).

``make_tensordict_primer()`` returns the ``TensorDictPrimer`` that registers ``(g, "rhs")`` (with the
agent dimension) for every group; a collector needs it, otherwise the state silently restarts from zero
at every step (docs/torchrl_notes.md#recurrent-state-needs-a-primer).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.data import Composite, Unbounded
from torchrl.envs import TensorDictPrimer
from torchrl.modules import recurrent_mode

from mixture.errors import InputError
from mixture.modules.fused_gru import gru_sequence
from mixture.modules.noise import in_vmap
from mixture.modules.rows import linear_rows
from mixture.modules.spec import AgentGroups, check_tensor, ensure_group

FUSED_MAX_ROWS = 512  # sequences (segments x agents) up to which the fused GRU is used


class _GroupRecurrentEncoder(nn.Module):
    """``Linear(obs_dim, H) + ReLU -> GRU(H, H)`` of one class."""

    def __init__(self, obs_dim: int, hidden: int) -> None:
        super().__init__()
        self.encoder = nn.Linear(obs_dim, hidden)
        self.gru = nn.GRU(hidden, hidden, num_layers=1, batch_first=True)

    def step(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        g = self.gru
        if in_vmap():  # a group of seeds: gru_cell has no batching rule, the fused GRU does (one step)
            return gru_sequence(x.unsqueeze(-2), h, None, g.weight_ih_l0, g.weight_hh_l0, g.bias_ih_l0,
                                g.bias_hh_l0).squeeze(-2)
        return torch._VF.gru_cell(x, h, g.weight_ih_l0, g.weight_hh_l0, g.bias_ih_l0, g.bias_hh_l0)

    def sequence(self, obs: torch.Tensor, h0: torch.Tensor, keep: torch.Tensor | None) -> torch.Tensor:
        """``obs [M, T, F]``, ``h0 [M, H]``, ``keep [M, T]`` (the state entering step ``t`` is multiplied by
        ``keep[:, t]``: 0 at ``is_init`` steps, step 0 included) or ``None``. Returns ``[M, T, H]``.

        Minibatch-sized inputs (``M <= FUSED_MAX_ROWS``, what the trainer sends) use the fused GRU with a
        hand-written backward (``mixture.modules.fused_gru``; fewer ops, no host sync, resets inside a
        segment at no extra cost); larger batches are memory-bound and ``nn.GRU`` is faster there
        (measured on the 2-core box), so they take ``sequence_reference``. Both agree to float rounding."""
        if obs.shape[0] > FUSED_MAX_ROWS and not in_vmap():  # (nn.GRU has no batching rule)
            return self.sequence_reference(obs, h0, keep)
        g = self.gru
        x = torch.relu(linear_rows(self.encoder, obs))  # obs may be a view (the channel's memory reads one)
        return gru_sequence(x, h0, keep, g.weight_ih_l0, g.weight_hh_l0, g.bias_ih_l0, g.bias_hh_l0)

    def sequence_reference(
        self, obs: torch.Tensor, h0: torch.Tensor, keep: torch.Tensor | None
    ) -> torch.Tensor:
        """Reference: ``nn.GRU`` when no reset after step 0, else a ``gru_cell`` loop (tests only)."""
        x = torch.relu(self.encoder(obs))
        if keep is not None:
            keep = keep.to(x.dtype)
            h0 = h0 * keep[:, :1]
        if keep is None or bool((keep[:, 1:] == 1).all()):
            y, _ = self.gru(x, h0.unsqueeze(0))
            return y
        h, out = h0, []
        for t in range(x.shape[1]):
            if t:
                h = h * keep[:, t : t + 1]
            h = self.step(x[:, t], h)
            out.append(h)
        return torch.stack(out, 1)


class RecurrentEncoder(TensorDictModuleBase):
    """Encoder + GRU of every group (one set of weights per class).

    Keys read: ``(g, "observation")`` ``[*B, n_g, obs_dim_g]`` float, ``(g, "rhs")`` ``[*B, n_g, 1, H]``
    (optional, zeros), ``"is_init"`` ``[*B, 1]`` bool (optional, no reset).
    Keys written: ``(g, "embedding")`` ``[*B, n_g, H]`` (the GRU output, i.e. agent i's message ``h_i``)
    and ``("next", g, "rhs")`` ``[*B, n_g, 1, H]``.

    ``in_key`` / ``out_key`` / ``state_key`` (with ``in_dims``, the per-group input width) rename the three
    entries, so the same module also serves as the receivers' memory of the channel
    (``make_policy(..., comm_memory=True)``): ``(g, "comm_embedding")`` in, the same key out, state
    ``(g, "comm_rhs")``.
    """

    def __init__(
        self,
        spec: AgentGroups,
        hidden: int = 64,
        *,
        validate: bool = True,
        in_key: str = "observation",
        out_key: str = "embedding",
        state_key: str = "rhs",
        in_dims: dict[str, int] | None = None,
    ) -> None:
        super().__init__()
        self.spec = spec
        self.hidden = hidden
        self.validate = validate
        self.in_key, self.out_key, self.state_key = in_key, out_key, state_key
        self.in_dims = dict(spec.obs_dims if in_dims is None else in_dims)
        self.nets = nn.ModuleDict({g: _GroupRecurrentEncoder(self.in_dims[g], hidden) for g in spec.groups})
        self.in_keys = [k for g in spec.groups for k in ((g, in_key), (g, state_key))] + ["is_init"]
        self.out_keys = [k for g in spec.groups for k in ((g, out_key), ("next", g, state_key))]

    def _obs(self, td: TensorDictBase, g: str) -> torch.Tensor:
        key = (g, self.in_key)
        if self.validate:
            return check_tensor(
                td,
                key,
                (self.spec.teams[g], self.in_dims[g]),
                what=type(self).__name__,
                dtype_float=True,
                dtype=self.nets[g].encoder.weight.dtype,
            )
        return td.get(key)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        rec = bool(recurrent_mode())
        if rec and td.batch_dims == 0:
            raise InputError("RecurrentEncoder in recurrent mode needs a [*B, T] TensorDict (time last)")
        is_init = td.get("is_init", None)
        if self.validate and is_init is not None and tuple(is_init.shape) != (*td.batch_size, 1):
            # a [*B] flag would broadcast against the agent / hidden dims and reset the wrong states
            raise InputError(f"{type(self).__name__}: 'is_init' has shape {tuple(is_init.shape)}, expected "
                             f"{(*td.batch_size, 1)} (the batch {tuple(td.batch_size)} + 1, as TorchRL's "
                             "InitTracker writes it)")
        for g in self.spec.groups:
            n, H = self.spec.teams[g], self.hidden
            net = self.nets[g]
            obs = self._obs(td, g)
            rhs = td.get((g, self.state_key), None)
            if self.validate and rhs is not None and tuple(rhs.shape) != (*td.batch_size, n, 1, H):
                raise InputError(f"{type(self).__name__}: {(g, self.state_key)!r} has shape "
                                 f"{tuple(rhs.shape)}, expected {(*td.batch_size, n, 1, H)} "
                                 f"([*B, n_{g}, 1, hidden]; the policy's make_tensordict_primer() writes it)")
            if rec:
                *B, T = td.batch_size
                M = int(torch.Size(B).numel()) * n
                if rhs is None:
                    h0 = obs.new_zeros(M, H)
                else:
                    h0 = rhs[..., 0, :, 0, :].reshape(M, H)  # stored state at the first step of each row
                keep = None
                if is_init is not None:
                    ii = is_init[..., 0].unsqueeze(-1).expand(*B, T, n)  # [*B, T, n]
                    keep = ~ii.movedim(-2, -1).reshape(M, T)  # [M, T]: 0 where the state restarts
                x = obs.movedim(-3, -2).reshape(M, T, obs.shape[-1])  # [*B, n, T, F] -> [M, T, F]
                y = net.sequence(x, h0, keep)  # [M, T, H]
                y = y.reshape(*B, n, T, H).movedim(-2, -3)  # [*B, T, n, H]
            else:
                h = obs.new_zeros(*obs.shape[:-1], H) if rhs is None else rhs[..., 0, :]
                if is_init is not None:
                    h = h * (~is_init).unsqueeze(-1).to(h.dtype)
                x = torch.relu(linear_rows(net.encoder, obs))
                y = net.step(x.reshape(-1, H), h.reshape(-1, H)).reshape(*obs.shape[:-1], H)
            td.set((g, self.out_key), y)
            ensure_group(td, ("next",), g, n)  # agent dim: docs/torchrl_notes.md#nested-groups-under-next
            td.set(("next", g, self.state_key), y.unsqueeze(-2))
        return td

    def state_spec(self) -> Composite:
        """``Composite`` of the zero state ``(g, state_key)`` ``[n_g, 1, H]`` of every group."""
        return Composite({
            g: Composite({self.state_key: Unbounded((n, 1, self.hidden))}, shape=(n,))
            for g, n in self.spec.teams.items()
        })

    def make_tensordict_primer(self) -> TensorDictPrimer:
        """Primer writing zero ``(g, state_key)`` ``[n_g, 1, H]`` for every group at reset."""
        return TensorDictPrimer(self.state_spec(), expand_specs=True, reset_key="_reset")
