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


#: Look-ahead of all-env :meth:`StreamRNG.randint` draws: at most this many calls per block, and at most
#: this many values per block (so it only runs for small ``num_envs``).
AHEAD_CALLS = 64
AHEAD_ELEMENTS = 8192


def _to_uniform(bits: torch.Tensor) -> torch.Tensor:
    """int64 hashes -> float64 uniforms in ``[0, 1)`` (their top 53 bits)."""
    return _shr(bits, 11).to(torch.float64) * (1.0 / (1 << 53))


def _to_randint(u: torch.Tensor, high: int) -> torch.Tensor:
    """float64 uniforms in ``[0, 1)`` -> int64 in ``[0, high)``."""
    return (u * high).long().clamp_(max=high - 1)


def stream_seed(*keys: int) -> int:
    """An env seed in ``[0, 2**62)`` derived from the integers ``keys`` (splitmix64, chained).

    An env seeded ``s`` gives env ``i`` the stream ``s + i`` (Gymnasium's convention), so envs seeded ``0``
    and ``1`` share all their streams but one. Seeding with ``stream_seed(kind, seed, ...)`` instead starts
    each key's streams at an unrelated point of a ``2**62``-stream space: two keys' ranges of ``n`` envs
    overlap with probability about ``2 n / 2**62``. The trainer seeds its training and evaluation envs this
    way (mixture.training.trainer), so no two seeds of a study, and no two blocks of a seed group, share an
    episode.
    """
    z = torch.tensor(_SALT, dtype=torch.int64)
    for k in keys:
        z = _mix(z ^ int(k))
    return int(z) & ((1 << 62) - 1)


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
        self._ahead: dict | None = None  # the :meth:`randint` look-ahead block (see there)

    def seed(self, seeds: torch.Tensor) -> None:
        """Set every stream's seed (``[num_envs]`` int64) and reset the counters."""
        self.seeds.copy_(seeds.to(self.seeds))
        self.counters.zero_()

    def _seed_keys(self) -> torch.Tensor:
        # ``_mix(seeds ^ _SALT)`` only changes with the seeds: cache it (``_version`` counts in-place writes,
        # so direct writes to ``seeds`` are seen too).
        if self._seed_version != self.seeds._version or self._seed_key is None:
            self._seed_key = _mix(self.seeds ^ _SALT)
            self._seed_version = self.seeds._version
        return self._seed_key

    def _offsets(self, k: int) -> torch.Tensor:
        j = self._j.get(k)
        if j is None:
            j = self._j[k] = torch.arange(1, k + 1, dtype=torch.int64, device=self.device) * _GOLDEN
        return j

    def _bits(self, idx: torch.Tensor | None, k: int) -> torch.Tensor:
        """Raw int64 hashes ``[len(idx), k]`` for the envs ``idx`` (all envs when ``None``)."""
        seed_key = self._seed_keys()
        if idx is None:
            self.counters += 1
            ctr = self.counters  # the advanced counters (as it always was)
        else:
            seed_key, ctr = seed_key[idx], self.counters[idx]
            self.counters[idx] = ctr + 1
        key = _mix(seed_key + ctr * _C1)
        return _mix(key.unsqueeze(-1) + self._offsets(k))

    def _bits_ahead(self, k: int, n: int) -> torch.Tensor:
        """The hashes the next ``n`` calls of ``_bits(None, k)`` would return, ``[num_envs, n, k]``, without
        advancing the counters."""
        steps = torch.arange(1, n + 1, dtype=torch.int64, device=self.device)
        key = _mix(self._seed_keys().unsqueeze(-1) + (self.counters.unsqueeze(-1) + steps) * _C1)
        return _mix(key.unsqueeze(-1) + self._offsets(k))

    def uniform(self, idx: torch.Tensor | None, k: int, dtype=torch.float32) -> torch.Tensor:
        """Uniform floats in ``[0, 1)``, shape ``[len(idx), k]``."""
        return _to_uniform(self._bits(idx, k)).to(dtype)

    def randint(self, idx: torch.Tensor | None, k: int, high: int) -> torch.Tensor:
        """Integers uniform in ``[0, high)``, shape ``[len(idx), k]`` (int64).

        A draw for all envs (``idx=None``, FireCommander's spread every step) of few values is hashed
        :data:`AHEAD_ELEMENTS` values at a time: the block holds the next calls' values (counters + 1, + 2,
        ...) and is served one call at a time while nothing else moves the stream (any write to ``seeds``
        or ``counters`` — another draw, a reset, ``seed``, ``load_state_dict`` — bumps their ``_version``
        and drops the block). The values are the ones the calls would hash one by one; it only saves the
        ~35 tiny ops of a hash per call when ``num_envs`` is small."""
        if idx is None:
            n = min(AHEAD_CALLS, AHEAD_ELEMENTS // max(self.counters.numel() * k, 1))
            if n >= 4:
                return self._randint_ahead(k, high, n)
        return _to_randint(self.uniform(idx, k, torch.float64), high)

    def _randint_ahead(self, k: int, high: int, n: int) -> torch.Tensor:
        c = self._ahead
        if (c is None or c["key"] != (k, high) or c["pos"] == c["n"]
                or c["versions"] != (self.seeds._version, self.counters._version)):
            values = _to_randint(_to_uniform(self._bits_ahead(k, n)), high)
            c = self._ahead = {"key": (k, high), "values": values, "pos": 0, "n": n}
        self.counters += 1
        out = c["values"][:, c["pos"]]
        c["pos"] += 1
        c["versions"] = (self.seeds._version, self.counters._version)
        return out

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
