"""Reward normalisation by the running std of the discounted reward sum
(docs/original.md#reward-normalisation).

Per agent, a discounted sum ``G <- gamma * G + r_t`` runs over the concatenated stream of all batches
(never reset at episode or batch boundaries, as the original); ``G`` feeds a running mean / variance
(Welford, combined batch-wise over the ``num_envs`` parallel streams), and every reward is divided by
``std(G) + eps`` with the std as of that step (including the current step). No mean subtraction, no
clipping. Differences from the original: the statistics are pooled over the parallel envs of the batch
(one env stream in the original), and the std is taken as 1 for the first time step (the original
returned the first reward there, flipping its sign — docs/original.md#reward-normalisation). "Two samples"
means two *time steps*, not two envs: at the first step every env's ``G`` is its first reward, nearly equal
across envs (the same step penalty, an untrained discriminator's ``log D``), and their spread alone would
divide that step's rewards by ~0 (an env penalty of -0.05 became -5e6 in the first update before this rule).

Keys read / written (in place): ``(*prefix, g, "reward")`` ``[*E, T, n_g, 1]`` with time the last batch
dim (``time_batch=True``, a collected batch) or ``[*E, n_g, 1]`` as one step (``time_batch=False``).
State: ``G`` per parallel stream (re-created if the number of
streams changes), ``count / mean / m2`` per agent and the number of time steps seen, all in ``state_dict``
(``load_state_dict`` adopts the saved number of streams).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from mixture.errors import InputError
from mixture.modules.spec import AgentGroups


class RewardNormalizer(TensorDictModuleBase):
    """Divide each agent's reward by the running std of its discounted reward sum."""

    def __init__(
        self,
        spec,
        gamma: float = 0.99,
        eps: float = 1e-8,
        *,
        reward_key: str = "reward",
        prefix: tuple[str, ...] = ("next",),
        time_batch: bool = True,
    ) -> None:
        super().__init__()
        self.spec = AgentGroups.coerce(spec)
        self.gamma, self.eps, self.prefix, self.reward_key, self.time_batch = (
            gamma,
            eps,
            tuple(prefix),
            reward_key,
            time_batch,
        )
        for g, n in self.spec.teams.items():
            self.register_buffer(f"count_{g}", torch.zeros(n, 1, dtype=torch.float64))
            self.register_buffer(f"mean_{g}", torch.zeros(n, 1, dtype=torch.float64))
            self.register_buffer(f"m2_{g}", torch.zeros(n, 1, dtype=torch.float64))
            self.register_buffer(f"ret_{g}", torch.zeros(0, n, 1, dtype=torch.float64))
            self.register_buffer(f"steps_{g}", torch.zeros((), dtype=torch.int64))
        self.in_keys = [(*self.prefix, g, reward_key) for g in self.spec.groups]
        self.out_keys = list(self.in_keys)

    def std(self, g: str) -> torch.Tensor:
        """Current running std of the discounted sum, ``[n_g, 1]`` (1 before two time steps)."""
        count, m2 = getattr(self, f"count_{g}"), getattr(self, f"m2_{g}")
        if int(getattr(self, f"steps_{g}")) < 2:
            return torch.ones_like(m2)
        return (m2 / count.clamp_min(1)).sqrt()

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys,
                              unexpected_keys, error_msgs):
        for g in self.spec.groups:
            ret = state_dict.get(f"{prefix}ret_{g}")
            if ret is not None:  # G is sized by the number of streams, known once data has flowed
                device = getattr(self, f"count_{g}").device  # the module's, not the checkpoint's
                self._buffers[f"ret_{g}"] = torch.empty(ret.shape, dtype=torch.float64, device=device)
            key, count = f"{prefix}steps_{g}", state_dict.get(f"{prefix}count_{g}")
            if key not in state_dict and count is not None:  # saved before the counter existed
                state_dict[key] = torch.tensor(2 if bool((count > 0).any()) else 0)
        super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys,
                                      unexpected_keys, error_msgs)

    @torch.no_grad()
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        for g in self.spec.groups:
            key = (*self.prefix, g, self.reward_key)
            r = td.get(key)
            n = self.spec.teams[g]
            if tuple(r.shape[-2:]) != (n, 1):
                raise InputError(
                    f"RewardNormalizer: {key!r} has shape {tuple(r.shape)}, expected [*B, {n}, 1]"
                )
            steps = r if (self.time_batch and td.batch_dims >= 1) else r.unsqueeze(td.batch_dims)
            t_dim = td.batch_dims - 1 if (self.time_batch and td.batch_dims >= 1) else td.batch_dims
            x = steps.movedim(t_dim, 0).to(torch.float64)  # [T, *E, n, 1]
            T = x.shape[0]
            x = x.reshape(T, -1, n, 1)  # [T, E, n, 1]
            E = x.shape[1]
            ret = getattr(self, f"ret_{g}")
            if ret.shape[0] != E:
                ret = torch.zeros(E, n, 1, dtype=torch.float64, device=x.device)
            count, mean, m2 = (getattr(self, f"{s}_{g}").clone() for s in ("count", "mean", "m2"))
            t_seen = int(getattr(self, f"steps_{g}"))
            out = torch.empty_like(x)
            for t in range(T):
                ret = self.gamma * ret + x[t]
                b_mean = ret.mean(0)
                b_m2 = ((ret - b_mean) ** 2).sum(0)
                tot = count + E
                delta = b_mean - mean
                mean = mean + delta * E / tot
                m2 = m2 + b_m2 + delta**2 * count * E / tot
                count = tot
                t_seen += 1
                std = (m2 / count).sqrt() if t_seen >= 2 else torch.ones_like(m2)
                out[t] = x[t] / (std + self.eps)
            setattr(self, f"ret_{g}", ret)
            getattr(self, f"steps_{g}").fill_(t_seen)
            getattr(self, f"count_{g}").copy_(count)
            getattr(self, f"mean_{g}").copy_(mean)
            getattr(self, f"m2_{g}").copy_(m2)
            out = out.reshape(steps.movedim(t_dim, 0).shape).movedim(0, t_dim).to(r.dtype)
            td.set(key, out if steps is r else out.squeeze(td.batch_dims))
        return td
