"""A counter-based random number generator with one independent stream per env.

A batched env must give env ``i`` the same episodes whatever the batch size, so every env owns a stream
``(seed_i, counter_i)``. A draw for a subset of envs hashes ``(seed, counter, j)`` with the splitmix64
finaliser (int64 arithmetic wraps, which torch does on every backend) and advances only those envs'
counters. Pure torch, vectorised over envs, deterministic on CPU.
"""

from __future__ import annotations

import math

import torch

_GOLDEN = -7046029254386353131  # 0x9E3779B97F4A7C15 as signed int64
_C1 = -4658895280553007687  # 0xBF58476D1CE4E5B9
_C2 = -7723592293110705685  # 0x94D049BB133111EB
_SALT = 0x5EED


def _shr(z: torch.Tensor, s: int) -> torch.Tensor:
    """Logical right shift of int64 values."""
    return (z >> s) & ((1 << (64 - s)) - 1)


def _mix(z: torch.Tensor) -> torch.Tensor:
    z = z + _GOLDEN
    z = (z ^ _shr(z, 30)) * _C1
    z = (z ^ _shr(z, 27)) * _C2
    return z ^ _shr(z, 31)


class StreamRNG:
    """Per-env random streams.

    Args:
        num_envs: number of streams.
        device: where the state lives.

    State: ``seeds`` ``[num_envs]`` int64 and ``counters`` ``[num_envs]`` int64.
    """

    def __init__(self, num_envs: int, device: torch.device | str = "cpu"):
        self.device = torch.device(device)
        self.seeds = torch.zeros(num_envs, dtype=torch.int64, device=self.device)
        self.counters = torch.zeros(num_envs, dtype=torch.int64, device=self.device)
        self._j = {}
        self._seed_key = None  # cached ``_mix(seeds ^ _SALT)``, keyed by the version of ``seeds``
        self._seed_version = -1

    def seed(self, seeds: torch.Tensor) -> None:
        """Set every stream's seed (``[num_envs]`` int64) and reset the counters."""
        self.seeds.copy_(seeds.to(self.seeds))
        self.counters.zero_()

    def _bits(self, idx: torch.Tensor | None, k: int) -> torch.Tensor:
        """Raw int64 hashes ``[len(idx), k]`` for the envs ``idx`` (all envs when ``None``)."""
        # ``_mix(seeds ^ _SALT)`` only changes with the seeds: cache it (``_version`` counts in-place writes,
        # so direct writes to ``seeds`` are seen too).
        if self._seed_version != self.seeds._version or self._seed_key is None:
            self._seed_key = _mix(self.seeds ^ _SALT)
            self._seed_version = self.seeds._version
        if idx is None:
            self.counters += 1
            seed_key, ctr = self._seed_key, self.counters  # the advanced counters (as it always was)
        else:
            seed_key, ctr = self._seed_key[idx], self.counters[idx]
            self.counters[idx] = ctr + 1
        key = _mix(seed_key + ctr * _C1)
        j = self._j.get(k)
        if j is None:
            j = self._j[k] = torch.arange(1, k + 1, dtype=torch.int64, device=self.device) * _GOLDEN
        return _mix(key.unsqueeze(-1) + j)

    def uniform(self, idx: torch.Tensor | None, k: int, dtype=torch.float32) -> torch.Tensor:
        """Uniform floats in ``[0, 1)``, shape ``[len(idx), k]``."""
        bits = _shr(self._bits(idx, k), 11)  # 53 random bits
        return (bits.to(torch.float64) * (1.0 / (1 << 53))).to(dtype)

    def randint(self, idx: torch.Tensor | None, k: int, high: int) -> torch.Tensor:
        """Integers uniform in ``[0, high)``, shape ``[len(idx), k]`` (int64)."""
        return (self.uniform(idx, k, torch.float64) * high).long().clamp_(max=high - 1)

    def normal(self, idx: torch.Tensor | None, k: int, dtype=torch.float32) -> torch.Tensor:
        """Standard normal floats (Box-Muller), shape ``[len(idx), k]``."""
        u = self.uniform(idx, 2 * k, torch.float64)
        u1, u2 = u[:, :k], u[:, k:]
        z = torch.sqrt(-2.0 * torch.log1p(-u1)) * torch.cos(2.0 * math.pi * u2)
        return z.to(dtype)

    def state_dict(self) -> dict:
        return {"seeds": self.seeds.clone(), "counters": self.counters.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.seeds.copy_(state["seeds"])
        self.counters.copy_(state["counters"])
