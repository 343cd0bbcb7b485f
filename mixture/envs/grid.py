"""The batched grid world shared by every environment of the paper.

:class:`GridEnv` is a :class:`torchrl.envs.EnvBase` with ``batch_size=[num_envs]`` and one sub-Composite
per agent class (docs/original.md#shared-mechanics). It owns what all four environments share: distinct
uniform placement, moves that stay on the grid, FOV crops with a boundary channel, the optional
one-step-delayed communication channel (docs/original.md#message-channel), team done flags, rendering and
per-env seeding. Subclasses implement the targets (prey or fire) and the class-specific step.

Internal state, every tensor batched over envs (``B = num_envs``, ``A`` = all agents in env order):

* ``x``, ``y`` ``[B, A]`` int64 agent cells; ``t`` ``[B]`` steps taken; ``won`` ``[B]`` bool;
* ``target`` ``[B, N*N]`` bool (prey cells or burning cells), row-major ``y*N + x``;
* ``messages`` ``[B, A]`` int64 (with ``comm_size``).

Every step is pure torch over all envs and agents: there is no Python loop over envs or agents.
"""

from __future__ import annotations

import functools

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl._utils import _make_ordinal_device
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from mixture.errors import InputError

from .presets import SENSING_GROUPS, EnvConfig
from .rng import StreamRNG


def _tensordict(source: dict, batch_size: torch.Size, device) -> TensorDict:
    """``TensorDict(source, batch_size, device)`` without re-validating every entry: the env builds each
    entry at its spec's shape and device (``check_env_specs`` in the tests holds it to that). Uses
    tensordict's unchecked constructor where it has one (~10 µs less per TensorDict, three per step)."""
    if _NEW_UNSAFE is None:
        return TensorDict(source, batch_size=batch_size, device=device)
    return _NEW_UNSAFE(source, batch_size=batch_size, device=device, nested=False)


_NEW_UNSAFE = getattr(TensorDict, "_new_unsafe", None)

#: Per action id: (dx, dy). 0 up, 1 right, 2 down, 3 left, 4 stay, 5 capture / extinguish.
ACTION_DX = (0, 1, 0, -1, 0, 0)
ACTION_DY = (-1, 0, 1, 0, 0, 0)
STAY, SPECIAL = 4, 5


def _float32(fn):
    """Run ``fn`` with float32 as torch's default dtype: the env's floats (observations, rewards, state and
    their specs) are float32 whatever the caller set (``torch.set_default_dtype(torch.float64)`` would give
    float64 specs beside float32 data, and mixed-dtype writes)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        prev = torch.get_default_dtype()
        if prev is torch.float32:
            return fn(*args, **kwargs)
        torch.set_default_dtype(torch.float32)
        try:
            return fn(*args, **kwargs)
        finally:
            torch.set_default_dtype(prev)

    return wrapper


class GridEnv(EnvBase):
    """Base class of the batched grid worlds. See the module docstring for the state layout.

    Args:
        config: the resolved :class:`~mixture.envs.presets.EnvConfig`.
        num_envs: number of episodes simulated together (the env's batch size).
        device: torch device of every tensor.
        seed: env ``i`` uses the random stream ``seed + i``; ``None`` draws a seed from torch's global RNG.
    """

    #: Human-readable names of the vision channels after the group channels.
    target_name = "target"

    #: Per-step scratch attributes (rewritten every step): set straight into ``__dict__``, past
    #: ``EnvBase.__setattr__`` and ``nn.Module.__setattr__`` (~3 µs each, several per step at B=1).
    _scratch_names = frozenset({"_cells_cache", "_pred_on_prey"})

    def __setattr__(self, name: str, value) -> None:
        if name in self._scratch_names:
            self.__dict__[name] = value
        else:
            super().__setattr__(name, value)

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        for name in ("__init__", "_reset", "_step"):  # a subclass's own, float32 as the base class's
            if name in cls.__dict__:
                setattr(cls, name, _float32(cls.__dict__[name]))

    @_float32
    def __init__(self, config: EnvConfig, num_envs: int = 1, device="cpu", seed: int | None = None):
        if not isinstance(num_envs, int) or num_envs < 1:
            raise InputError(f"num_envs must be a positive integer, got {num_envs!r}")
        if device is None:  # TorchRL's EnvBase default
            device = "cpu"
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.config = config
        self.num_envs = B = num_envs
        self.N = N = config.map_size
        self.v = v = config.vision
        self.P = N + 2 * v
        self.groups = config.groups
        self.sizes = [config.teams[g] for g in self.groups]
        #: Group -> agent names (``predator_0``, …), TorchRL's multi-agent convention (VMAS, PettingZoo);
        #: ``group_map[g][i]`` is row ``i`` of every ``(g, ...)`` entry and the PettingZoo agent name.
        self.group_map: dict[str, list[str]] = {g: [f"{g}_{i}" for i in range(n)]
                                                for g, n in zip(self.groups, self.sizes)}
        self.n_agents = A = sum(self.sizes)
        bounds, start = {}, 0
        for g, n in zip(self.groups, self.sizes):
            bounds[g] = (start, start + n)
            start += n
        self.slices = bounds
        self.sensing = [g for g in self.groups if g in SENSING_GROUPS]
        self._sensing_rows = [self.slices[g] for g in self.sensing]
        self.comm_size = config.comm_size
        self.null_message = config.null_message
        dev = self.device
        self.rng = StreamRNG(B, dev)

        # Agent state.
        self.x = torch.zeros(B, A, dtype=torch.long, device=dev)
        self.y = torch.zeros(B, A, dtype=torch.long, device=dev)
        self.t = torch.zeros(B, dtype=torch.long, device=dev)
        self.won = torch.zeros(B, dtype=torch.bool, device=dev)
        self.target = torch.zeros(B, N * N, dtype=torch.bool, device=dev)
        self.messages = torch.zeros(B, A, dtype=torch.long, device=dev)
        plane = torch.cat([torch.full((n,), c, dtype=torch.long) for c, n in enumerate(self.sizes)])
        self._group_plane = (plane * N * N).to(dev).expand(B, A)  # offset of each agent's class plane
        self._ones_agents = torch.ones(B, A, device=dev)

        # Moves: ``_move[cell * 6 + action]`` is the cell after the action (a move off the grid stays).
        NN, P = N * N, self.P
        cell = torch.arange(NN)
        cx, cy = cell % N, cell // N
        nx = cx[:, None] + torch.tensor(ACTION_DX)
        ny = cy[:, None] + torch.tensor(ACTION_DY)
        inside = (nx >= 0) & (nx < N) & (ny >= 0) & (ny < N)
        self._move = torch.where(inside, ny * N + nx, cell[:, None]).reshape(-1).to(dev)
        self._cell_x, self._cell_y = cx.to(dev), cy.to(dev)
        self._pos_scale = 2.0 / max(N - 1, 1)
        # ``pos`` of every cell, computed exactly as ``xy.float() * scale - 1`` would be.
        self._pos_lut = (torch.stack((cx, cy), dim=-1).to(torch.float32) * self._pos_scale - 1.0).to(dev)

        # Vision: every channel of the padded grid is kept as one bit mask per padded row (``_rows``
        # ``[B, C, P]``, bit ``X`` = padded column ``X``; the boundary channel is preset). A crop row of
        # channel ``c`` for an agent at ``(x, y)`` is ``(_rows[c, y + dy] >> x) & (2^K - 1)``, and a
        # ``[2^K, K]`` table turns those K-bit codes into K floats, already in channel-major order.
        self.n_channels = C = config.n_channels()
        K = 2 * v + 1
        self._K = K
        # (the target rows are float sums of powers of two up to 2^(N + v - 1): exact in float64 while
        # N + v <= 53; wider maps take the bit-unpacking path)
        self._lut_vision = K <= 12 and P <= 62 and N + v <= 53
        if self._lut_vision:
            G = len(self.groups)
            rdt = torch.int32 if P <= 30 else torch.int64
            full = (1 << P) - 1
            rows = torch.zeros(C, P, dtype=torch.int64)
            rows[C - 1] = full
            rows[C - 1, v : v + N] = full ^ (((1 << N) - 1) << v)
            self._rows = rows.to(rdt).unsqueeze(0).repeat(B, 1, 1).to(dev)
            self._row_dtype = rdt
            self._row_off = (torch.arange(C)[:, None] * P + torch.arange(K)[None, :]).reshape(-1).to(dev)
            self._row_mask = (1 << K) - 1
            # Target rows: mask of row Y = sum of 2^(X+v) over burning X (float sums of distinct powers of two
            # are exact below 2^24; float64 beyond).
            wdt = torch.float32 if N + v <= 24 else torch.float64
            self._row_weights = (2.0 ** (torch.arange(N, dtype=torch.float64) + v)).to(wdt).to(dev)
            # Agent rows: one agent per occupied cell (the one whose id survives a scatter) adds its bit.
            self._cell_bit = (1 << (cx + v)).to(rdt).to(dev)
            self._cell_row = (cy + v).to(dev)
            plane_row = torch.cat([torch.full((n,), c * P, dtype=torch.long)
                                   for c, n in enumerate(self.sizes)])
            self._agent_row_off = plane_row.to(dev).expand(B, A)
            self._agent_ids = torch.arange(A, dtype=torch.uint8).to(dev).expand(B, A)
            self._winner = torch.zeros(B, G * NN, dtype=torch.uint8, device=dev)
            codes = torch.arange(1 << K)[:, None]
            self._code_lut = ((codes >> torch.arange(K)) & 1).to(torch.float32).to(dev)  # [2^K, K]
        if C <= 8:  # the bit-packed crop: used for wide FOVs (and as the reference of the tests)
            ar = torch.arange(K, device=dev)
            self._offsets = (ar[:, None] * P + ar[None, :]).reshape(-1)  # row-major over (dy, dx)
            self._shifts = torch.arange(C, dtype=torch.uint8, device=dev).view(C, 1)
            boundary = torch.full((P, P), 1 << (C - 1), dtype=torch.uint8, device=dev)
            boundary[v : v + N, v : v + N] = 0
            self._grid = boundary.reshape(1, -1).repeat(B, 1)  # [B, P*P] channel bits, boundary preset
        sens = [a for s, e in self._sensing_rows for a in range(s, e)]
        self._n_sensing = len(sens)
        if sens and sens == list(range(sens[0], sens[-1] + 1)):
            self._sens_index = slice(sens[0], sens[-1] + 1)
        else:
            self._sens_index = torch.tensor(sens, dtype=torch.long, device=dev)
        self._highs = [config.n_actions(g) for g in self.groups]
        self._action_top = torch.tensor([h - 1 for h, n in zip(self._highs, self.sizes) for _ in range(n)],
                                        dtype=torch.long, device=dev).expand(B, A)  # [B, A] highest action
        self._cells_cache: torch.Tensor | None = None

        # Communication: for each receiver, the senders in sorted ``other_<class>_<k>`` order.
        if self.comm_size:
            self._senders = torch.tensor(self._sender_order(), dtype=torch.long, device=dev)
            M, Md = self.comm_size, config.message_dim()
            self._message_lut = torch.eye(M, dtype=torch.float32, device=dev)[:, :Md].contiguous()
        self._reset_buffer: TensorDict | None = None
        self._make_specs()
        self.set_seed(self._default_seed() if seed is None else seed)

    def to(self, device) -> GridEnv:
        """TorchRL's ``EnvBase.to``, for this env's own device only: its simulation state (agent cells,
        targets, counters, random streams, lookup tables) lives in plain tensors built on ``device`` at
        construction, which ``EnvBase.to`` would leave behind while moving the specs. Build the env there."""
        if _make_ordinal_device(torch.device(device)) == self.device:  # as EnvBase.to does
            return self
        raise InputError(f"{type(self).__name__}.to({str(device)!r}): the env keeps its state on "
                         f"{self.device}; build it on the new device instead: make(..., "
                         f"device={str(device)!r})")

    # ------------------------------------------------------------------ specs
    def _sender_order(self) -> list[list[int]]:
        order = []
        for r in range(self.n_agents):
            names = []
            for g in self.groups:
                lo, hi = self.slices[g]
                k = 0
                for s in range(lo, hi):
                    if s == r:
                        continue
                    names.append((f"other_{g}_{k}", s))
                    k += 1
            order.append([s for _, s in sorted(names)])
        return order

    def _make_specs(self) -> None:
        B, cfg, dev = self.num_envs, self.config, self.device
        obs, act, rew, done = {}, {}, {}, {}
        flags = ("done", "terminated", "truncated")
        for g, n in zip(self.groups, self.sizes):
            low, high = self.observation_bounds(g)
            obs[g] = Composite(observation=Bounded(low.expand(B, n, -1), high.expand(B, n, -1),
                                                   (B, n, cfg.obs_dim(g)), device=dev),
                               **self._group_extra_specs(g), shape=(B, n))
            a = {"action": Categorical(cfg.n_actions(g), shape=(B, n), device=dev)}
            if self.comm_size:
                a["message"] = Categorical(self.comm_size, shape=(B, n), device=dev)
            act[g] = Composite(a, shape=(B, n))
            rew[g] = Composite(reward=Unbounded((B, n, 1), device=dev), shape=(B, n))
            done[g] = Composite(
                {k: Categorical(2, shape=(B, n, 1), dtype=torch.bool, device=dev) for k in flags},
                shape=(B, n),
            )
        extra = {
            "state": Bounded(0.0, self.state_high().expand(B, -1, -1, -1),
                             (B, len(self.groups) + 1, self.N, self.N), device=dev),
            "episode_len": Unbounded((B, 1), dtype=torch.long, device=dev),
            "won": Categorical(2, shape=(B, 1), dtype=torch.bool, device=dev),
        }
        extra.update(self._extra_specs())
        self._info_keys = tuple(k for k in extra if k != "state")
        self.observation_spec = Composite(obs, **extra, shape=(B,))
        self.action_spec = Composite(act, shape=(B,))
        self.reward_spec = Composite(rew, shape=(B,))
        root = {k: Categorical(2, shape=(B, 1), dtype=torch.bool, device=dev) for k in flags}
        self.done_spec = Composite(root, **done, shape=(B,))

    def _extra_specs(self) -> dict:
        """Extra per-env metrics (name -> spec of shape ``[B, 1]``)."""
        return {}

    def _group_extra_specs(self, group: str) -> dict:
        """Extra per-agent outputs of ``group`` besides its observation (name -> spec ``[B, n_g, ...]``),
        e.g. a training label the policy does not read; written by :meth:`_group_extra_obs`."""
        return {}

    def observation_bounds(self, group: str) -> tuple[torch.Tensor, torch.Tensor]:
        """Elementwise bounds ``(low, high)`` of one agent's ``(group, "observation")``, each
        ``[obs_dim]`` float32: incoming messages (one-hot) and vision (occupancy) in ``[0, 1]``, ``pos`` in
        ``[-1, 1]``. The native spec (``Bounded``) and the PettingZoo ``Box`` both use them."""
        dim = self.config.obs_dim(group)
        n_msg = (self.n_agents - 1) * self.config.message_dim()
        low = torch.zeros(dim, dtype=torch.float32)
        low[n_msg : n_msg + 2] = -1.0
        return low, torch.ones(dim, dtype=torch.float32)

    def state_high(self) -> torch.Tensor:
        """Upper bound of ``"state"`` (lower bound 0), ``[n_groups + 1, N, N]`` float32: a group plane counts
        that group's agents on a cell (agents may share cells), the last plane is 0/1."""
        high = torch.tensor([*map(float, self.sizes), 1.0], dtype=torch.float32)
        return high.view(-1, 1, 1).expand(-1, self.N, self.N).contiguous()

    @property
    def info_keys(self) -> tuple[str, ...]:
        """Per-env metrics (root entries of shape ``[B, 1]``) written at reset and at every step:
        ``episode_len``, ``won`` and the family's extras; the PettingZoo view returns them as infos."""
        return self._info_keys

    # ------------------------------------------------------------------ state
    #: Names of the tensors that make up the simulation state (subclasses extend it).
    state_names: tuple[str, ...] = ("x", "y", "t", "won", "target", "messages")

    def get_env_state(self) -> dict[str, torch.Tensor]:
        """A copy of the whole simulation state (agents, targets, messages, RNG streams), for checkpoints.

        ``set_env_state`` of this dict makes the env continue exactly where it was."""
        state = {n: getattr(self, n).clone() for n in self.state_names}
        state["rng"] = self.rng.state_dict()
        return state

    def set_env_state(self, state: dict) -> None:
        for n in self.state_names:
            if n not in state:
                raise KeyError(f"env state lacks {n!r} (saved from another env type?)")
            getattr(self, n).copy_(state[n])
        self.rng.load_state_dict(state["rng"])

    # ------------------------------------------------------------------ seeding
    @staticmethod
    def _default_seed() -> int:
        return int(torch.randint(0, 2**31 - 1, (), dtype=torch.long))

    @staticmethod
    def _check_seed(seed) -> int:
        """A seed: an integer in ``[0, 2**62)`` (``stream_seed``'s range; env ``i`` adds ``i``)."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**62:
            raise InputError(f"seed must be an integer in [0, 2**62); got {seed!r}")
        return int(seed)

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = self._default_seed()
        base = torch.as_tensor(self._check_seed(seed), dtype=torch.long)
        self.rng.seed(base + torch.arange(self.num_envs, dtype=torch.long))

    def set_block_seeds(self, seeds) -> None:
        """Seed the envs in ``len(seeds)`` equal blocks: env ``i`` of block ``k`` uses the stream
        ``seeds[k] + i``, so block ``k`` runs exactly the episodes of a ``num_envs / len(seeds)``-env env
        seeded ``seeds[k]`` (a group of seeds trained together, mixture.training.ensemble). Takes effect at
        the next reset, like ``set_seed``."""
        seeds = [self._check_seed(s) for s in seeds]
        if not seeds or self.num_envs % len(seeds):
            raise InputError(f"set_block_seeds: num_envs={self.num_envs} is not divisible into "
                             f"{len(seeds)} blocks")
        block = self.num_envs // len(seeds)
        base = torch.as_tensor(seeds, dtype=torch.long).repeat_interleave(block)
        self.rng.seed(base + torch.arange(block, dtype=torch.long).repeat(len(seeds)))

    # ------------------------------------------------------------------ helpers
    def cells(self) -> torch.Tensor:
        """Flat cell index ``y*N + x`` of every agent, ``[B, A]``."""
        return self.y * self.N + self.x

    def _place(self, idx: torch.Tensor, k_extra: int) -> torch.Tensor:
        """Distinct uniform cells for every agent plus ``k_extra`` targets in envs ``idx``.

        Sets ``x``/``y`` of those envs and returns the target cells ``[len(idx), k_extra]``.
        """
        NN = self.N * self.N
        k = self.n_agents + k_extra
        cells = self.rng.uniform(idx, NN).argsort(dim=-1)[:, :k]
        self.x[idx] = cells[:, : self.n_agents] % self.N
        self.y[idx] = cells[:, : self.n_agents] // self.N
        return cells[:, self.n_agents :]

    def _move_cells(self, cells: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Cell after each action (``[B, k]`` flat cells and actions); a move off the grid stays."""
        return self._move.take(torch.add(actions, cells, alpha=6))

    def _set_cells(self, cells: torch.Tensor) -> None:
        """Write ``[B, A]`` flat cells of all agents to ``x`` / ``y``."""
        flat = cells.reshape(-1)
        torch.index_select(self._cell_x, 0, flat, out=self.x.view(-1))
        torch.index_select(self._cell_y, 0, flat, out=self.y.view(-1))

    def _read_actions(self, td: TensorDictBase, key: str = "action") -> torch.Tensor:
        """All groups' ``key`` actions, validated and concatenated to ``[B, A]`` int64."""
        parts = []
        for g, n, n_act in zip(self.groups, self.sizes, self._highs):
            high = n_act if key == "action" else self.comm_size
            a = td.get((g, key), None)
            if a is None:
                raise KeyError(f"missing action {(g, key)!r}; expected int64 of shape "
                               f"[{self.num_envs}, {n}] in [0, {high - 1}] for group {g!r} "
                               f"(groups: {', '.join(self.groups)})")
            if a.shape != (self.num_envs, n):
                if a.shape == (self.num_envs, n, high) and not a.dtype.is_floating_point:
                    a = self._from_one_hot(a, (g, key), high)
                else:
                    raise InputError(f"{(g, key)!r} has shape {list(a.shape)}; expected "
                                     f"[{self.num_envs}, {n}] (num_envs, n_agents) of ints in "
                                     f"[0, {high - 1}]")
            if a.dtype.is_floating_point or a.dtype == torch.bool:
                raise InputError(f"{(g, key)!r} has dtype {a.dtype}; expected an integer dtype (int64) "
                                 f"with values in [0, {high - 1}]")
            parts.append(a.long())
        actions = torch.cat(parts, dim=1) if len(parts) > 1 else parts[0]
        # One range check for all groups: ``a | (high - 1 - a)`` is negative iff ``a < 0`` or ``a >= high``.
        top = self._action_top if key == "action" else self.comm_size - 1
        if torch.bitwise_or(actions, torch.sub(top, actions)).min().item() < 0:
            self._range_error(parts, key)
        return actions

    @staticmethod
    def _from_one_hot(a: torch.Tensor, key: tuple, high: int) -> torch.Tensor:
        """``[B, n, high]`` one-hot actions (bool or int, as TorchRL's ``OneHot`` spec draws them) ->
        ``[B, n]`` indices; anything but exactly one 1 per agent is refused."""
        a = a.long()
        if a.numel() and (a.min() < 0 or a.max() > 1 or (a.sum(-1) != 1).any()):
            raise InputError(f"{key!r} of shape {list(a.shape)} is not one-hot (exactly one 1 per agent over "
                             f"the {high} values); expected ints in [0, {high - 1}] of shape "
                             f"{list(a.shape[:-1])} (num_envs, n_agents), or their one-hot encoding")
        return a.argmax(-1)

    def _range_error(self, parts: list[torch.Tensor], key: str) -> None:
        for g, a, n_act in zip(self.groups, parts, self._highs):
            high = n_act if key == "action" else self.comm_size
            bad = (a < 0) | (a >= high)
            if bad.any():
                meaning = ""
                if key == "action":
                    meaning = " (0 up, 1 right, 2 down, 3 left, 4 stay" + (
                        ", 5 capture/extinguish)" if high == 6 else ")")
                raise InputError(f"{(g, key)!r} holds {a[bad][0].item()}, out of range; allowed values for "
                                 f"group {g!r} are 0..{high - 1}{meaning}")
        raise AssertionError("range check failed but no group holds an out-of-range value")

    # ------------------------------------------------------------------ observations
    # Every observation function takes ``rows``: ``None`` for all envs, or a 1-D index of envs (a partial
    # reset computes only the envs it resets). ``R`` below is the number of rows.
    @staticmethod
    def _sel(t: torch.Tensor, rows: torch.Tensor | None) -> torch.Tensor:
        return t if rows is None else t[rows]

    def _head(self, t: torch.Tensor, R: int) -> torch.Tensor:
        """The first ``R`` rows of a per-env buffer (the buffer itself for all envs: no slice op)."""
        return t if R == self.num_envs else t[:R]

    def _cells_of(self, rows: torch.Tensor | None) -> torch.Tensor:
        """Flat cells ``[R, A]`` (the step's cached cells when it has just computed them)."""
        if rows is None and self._cells_cache is not None:
            return self._cells_cache
        return torch.add(self._sel(self.x, rows), self._sel(self.y, rows), alpha=self.N)

    def _vision(self, state: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """Flat FOV crops of every sensing agent, ``[R, A_s, C*(2v+1)^2]`` (channel-major).

        ``state`` holds the ``[R, G+1, N, N]`` planes of :meth:`global_state`; a channel is "present" where
        its plane is > 0, and the last channel is the boundary. See ``__init__`` for the row-mask scheme.
        """
        if not self._lut_vision:
            assert self.n_channels <= 8, "vision channels are packed as bits of a uint8"
            return self._vision_bits(state, rows)
        R = state.shape[0]
        N, v, G = self.N, self.v, len(self.groups)
        head = self._head
        rows_buf = head(self._rows, R)
        # Agent channels.
        cells = self._cells_of(rows)
        gcell = torch.add(cells, head(self._group_plane, R))
        ids = head(self._agent_ids, R)
        winner = head(self._winner, R)
        winner.scatter_(1, gcell, ids)
        first = winner.gather(1, gcell) == ids
        bit = self._cell_bit.take(cells)
        bit.mul_(first)
        rows_buf[:, :G].zero_()
        row = torch.add(self._cell_row.take(cells), head(self._agent_row_off, R))
        rows_buf.view(R, -1).scatter_add_(1, row, bit)
        # Target channel.
        rows_buf[:, G, v : v + N] = self._target_rows(rows)
        # Crops: K-bit codes per (agent, channel, dy), then the lookup table.
        sx = self._sel(self.x, rows)[:, self._sens_index]
        sy = self._sel(self.y, rows)[:, self._sens_index]
        As = sx.shape[1]
        idx = torch.add(sy.unsqueeze(-1), self._row_off).view(R, -1)  # [R, As*C*K]: (agent, channel, dy)
        codes = rows_buf.view(R, -1).gather(1, idx).view(R, As, -1)
        codes >>= sx.to(self._row_dtype).unsqueeze(-1)
        codes &= self._row_mask
        return torch.nn.functional.embedding(codes, self._code_lut).view(R, As, -1)

    def _derived(self, name: str, sources: tuple[torch.Tensor, ...], compute):
        """``compute()``, cached under ``name`` until one of ``sources`` is replaced or written to in place
        (every in-place write bumps a tensor's ``_version``, so direct writes, as the tests make, are seen).
        The cached value is shared: callers must not write to it."""
        versions = tuple(t._version for t in sources)
        hit = self.__dict__.get(name)
        if hit is not None and hit[1] == versions and all(a is b for a, b in zip(hit[0], sources)):
            return hit[2]
        value = compute()
        self.__dict__[name] = (sources, versions, value)
        return value

    def _target_rows(self, rows: torch.Tensor | None) -> torch.Tensor:
        """Row masks of the target cells (bit ``X + v`` of row ``Y``), ``[R, N]``; kept for all envs until
        ``target`` changes."""
        if rows is not None:
            return self._row_masks(self.target[rows])
        return self._derived("_target_rows_cache", (self.target,), lambda: self._row_masks(self.target))

    def _row_masks(self, target: torch.Tensor) -> torch.Tensor:
        w = self._row_weights
        return torch.mv(target.view(torch.uint8).view(-1, self.N).to(w.dtype), w).view(-1, self.N).to(
            self._row_dtype)

    def _vision_bits(self, state: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """:meth:`_vision` for wide FOVs: a bit-packed uint8 padded grid, one gather, shift-and-mask."""
        R = state.shape[0]
        N, v, P = self.N, self.v, self.P
        code = (state[:, 0] > 0).to(torch.uint8)
        for c in range(1, state.shape[1]):
            code += (state[:, c] > 0).to(torch.uint8) << c
        grid = self._grid[:R]
        grid.view(R, P, P)[:, v : v + N, v : v + N] = code
        x, y = self._sel(self.x, rows), self._sel(self.y, rows)
        top = torch.cat([y[:, s:e] * P + x[:, s:e] for s, e in self._sensing_rows], dim=1)
        As = top.shape[1]
        cells = grid.gather(1, (top.unsqueeze(-1) + self._offsets).view(R, As * self._offsets.numel()))
        bits = (cells.view(R, As, 1, -1) >> self._shifts) & 1  # [R, A_s, C, W]
        return bits.view(R, As, -1).to(torch.float32)

    def _incoming(self, rows: torch.Tensor | None = None) -> torch.Tensor:
        """Other agents' previous messages, ``[R, A, (A-1)*message_dim]``."""
        messages = self._sel(self.messages, rows)
        sent = messages[:, self._senders]  # [R, A, A-1]
        onehot = torch.nn.functional.embedding(sent, self._message_lut)
        return onehot.view(messages.shape[0], self.n_agents, -1)

    def _observations(self, state: torch.Tensor, rows: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """``{group: [R, n_g, obs_dim_g]}``: incoming messages (comm), ``pos``, vision (sensing groups)."""
        cells = self._cells_of(rows)
        vision = self._vision(state, rows) if self.sensing else None
        incoming = self._incoming(rows) if self.comm_size else None
        emb = torch.nn.functional.embedding
        out, k = {}, 0
        for g in self.groups:
            s, e = self.slices[g]
            pos = emb(cells[:, s:e], self._pos_lut)
            parts = [pos]
            if g in SENSING_GROUPS:
                n = e - s
                parts.append(vision[:, k : k + n])
                k += n
            if incoming is not None:
                parts.insert(0, incoming[:, s:e])
            out[g] = torch.cat(parts, dim=-1) if len(parts) > 1 else pos
        return out

    def global_state(self, rows: torch.Tensor | None = None) -> torch.Tensor:
        """Occupancy planes ``[R, n_groups + 1, N, N]``: agents per class (counts), then the targets."""
        N, G = self.N, len(self.groups)
        cells = self._cells_of(rows)
        R = cells.shape[0]
        planes = torch.empty(R, G + 1, N * N, device=self.device)
        planes[:, :G].zero_()  # the agent planes; the target plane is written whole below
        planes[:, G].copy_(self._sel(self.target, rows).view(torch.uint8))  # uint8 -> float is fast
        planes.view(R, -1).scatter_add_(1, torch.add(cells, self._head(self._group_plane, R)),
                                        self._head(self._ones_agents, R))
        return planes.view(R, G + 1, N, N)

    def _extra_obs(self, rows: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Extra per-env outputs ``{name: [R, 1]}`` declared by :meth:`_extra_specs`."""
        return {}

    def _group_extra_obs(self, rows: torch.Tensor | None = None) -> dict[str, dict[str, torch.Tensor]]:
        """``{group: {name: [R, n_g, ...]}}`` declared by :meth:`_group_extra_specs` (new tensors)."""
        return {}

    def _output(self, rewards: torch.Tensor | None, terminated=None, truncated=None,
                rows: torch.Tensor | None = None) -> TensorDict:
        """The step / reset TensorDict (no rewards at reset) for all envs or for ``rows``.

        Every tensor in it is new (or a view of a new one): the env never writes to it again."""
        state = self.global_state(rows)
        R = state.shape[0]
        obs = self._observations(state, rows)
        if terminated is None:
            terminated = torch.zeros(R, 1, dtype=torch.bool, device=self.device)
            truncated = terminated
        done = terminated | truncated
        out = {}
        dev = self.device
        extras = self._group_extra_obs(rows)
        for g, n in zip(self.groups, self.sizes):
            shape, stride = (R, n, 1), (1, 0, 1)  # the team flag repeated for every agent
            sub = {"observation": obs[g],
                   "done": done.as_strided(shape, stride),
                   "terminated": terminated.as_strided(shape, stride),
                   "truncated": truncated.as_strided(shape, stride)}
            if rewards is not None:
                s, e = self.slices[g]
                sub["reward"] = rewards[:, s:e].unsqueeze(-1)
            sub.update(extras.get(g, {}))
            out[g] = _tensordict(sub, torch.Size((R, n)), dev)
        out.update(done=done, terminated=terminated, truncated=truncated, state=state,
                   episode_len=self._sel(self.t, rows).unsqueeze(-1).clone(),
                   won=self._sel(self.won, rows).unsqueeze(-1).clone())
        out.update(self._extra_obs(rows))
        return _tensordict(out, torch.Size((R,)), dev)

    # ------------------------------------------------------------------ reset / step
    @_float32
    def _reset(self, tensordict: TensorDictBase | None = None, seed: int | None = None,
               **kwargs) -> TensorDict:
        """Reset the envs ``tensordict["_reset"]`` marks (all without it). ``seed`` (Gymnasium's
        ``reset(seed=...)``, which TorchRL passes on): reseed every env as ``set_seed(seed)`` does, then
        reset them all."""
        kwargs.pop("set_state", None)  # TorchRL's deterministic-reset flag: these envs never set a state
        if kwargs:
            raise InputError(f"reset() got unknown arguments {sorted(kwargs)}; allowed: seed")
        if seed is not None:
            if tensordict is not None and "_reset" in tensordict.keys() and not bool(
                    tensordict.get("_reset").all()):
                raise InputError("reset(seed=...) reseeds every env: it cannot reset only the envs of a "
                                 "partial '_reset' mask")
            self.set_seed(seed)
            tensordict = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.num_envs)
            idx = mask.nonzero().squeeze(-1)
            if idx.numel() == 0:  # nothing to reset: TorchRL keeps every row of the current state
                return self._output(None)
        else:
            idx = None
        if idx is None:
            idx = torch.arange(self.num_envs, device=self.device)
        self.t[idx] = 0
        self.won[idx] = False
        if self.comm_size:
            self.messages[idx] = self.comm_size - 1 if self.null_message else 0
        self._reset_envs(idx)
        if idx.numel() == self.num_envs:
            return self._output(None)
        # Partial reset: TorchRL keeps only the reset rows (``where(~_reset, ...)``), so compute just those
        # and write them into a persistent buffer, handed out as a shallow copy (~8 us): a transform's
        # ``_reset`` replaces entries of what it gets (CatFrames, FlattenObservation, DTypeCastTransform,
        # UnsqueezeTransform), which must never reach the buffer.
        if self._reset_buffer is None:
            self._reset_buffer = self._output(None).clone().zero_()
        self._reset_buffer[idx] = self._output(None, rows=idx)
        return self._reset_buffer.copy()

    def _reset_envs(self, idx: torch.Tensor) -> None:
        """Place agents and targets in envs ``idx`` (1-D int64) and clear their episode state."""
        raise NotImplementedError

    @_float32
    def _step(self, tensordict: TensorDictBase) -> TensorDict:
        actions = self._read_actions(tensordict)
        messages = self._read_actions(tensordict, "message") if self.comm_size else None
        self.t += 1
        self._cells_cache = None
        rewards = self._apply(actions)
        success = self._success()
        self.won |= success
        if messages is not None:
            self.messages.copy_(messages)  # never alias the caller's tensor
        terminated = success.unsqueeze(-1)
        truncated = ((self.t >= self.config.max_steps) & ~success).unsqueeze(-1)
        try:
            return self._output(rewards, terminated, truncated)
        finally:
            self._cells_cache = None

    def _step_proc_data(self, next_tensordict_out: TensorDictBase) -> TensorDictBase:
        # ``_output`` already writes every reward and done key at its spec's shape, so TorchRL's generic
        # completion (reshape the rewards, fill in missing done keys: ~0.1 ms of Python a step, a seventh of
        # a B=1 step) has nothing to do; ``tests/envs/test_specs.py`` checks that it would change nothing.
        if self.run_type_checks:
            return super()._step_proc_data(next_tensordict_out)
        return next_tensordict_out

    def _apply(self, actions: torch.Tensor) -> torch.Tensor:
        """Apply ``[B, A]`` actions; return env rewards ``[B, A]``."""
        raise NotImplementedError

    def _success(self) -> torch.Tensor:
        """``[B]`` bool: the team's task is complete."""
        raise NotImplementedError

    # ------------------------------------------------------------------ rendering
    glyphs = {"predator": "D", "capture": "C", "perception": "S", "action": "A"}
    target_glyph = "@"
    colors = {"predator": (40, 90, 220), "capture": (230, 140, 20), "perception": (60, 160, 230),
              "action": (120, 70, 30)}
    target_color = (40, 180, 60)

    def render(self, index: int = 0, mode: str = "ansi"):
        """Render env ``index``: ``mode="ansi"`` returns a string, ``"rgb_array"`` an RGB ``uint8`` array
        of shape ``[16N, 16N, 3]``."""
        if not 0 <= index < self.num_envs:
            raise InputError(f"index must be in [0, {self.num_envs - 1}], got {index}")
        N = self.N
        x, y = self.x[index].tolist(), self.y[index].tolist()
        target = self.target[index].view(N, N).cpu().numpy()
        if mode == "ansi":
            rows = [["." for _ in range(N)] for _ in range(N)]
            for cy in range(N):
                for cx in range(N):
                    if target[cy, cx]:
                        rows[cy][cx] = self.target_glyph
            for g in self.groups:
                s, e = self.slices[g]
                for a in range(s, e):
                    rows[y[a]][x[a]] = self.glyphs[g]
            legend = " ".join(f"{self.glyphs[g]}={g}" for g in self.groups)
            head = (f"t={int(self.t[index])} won={bool(self.won[index])}  {legend} "
                    f"{self.target_glyph}={self.target_name}")
            return "\n".join([head, *("".join(r) for r in rows)])
        if mode == "rgb_array":
            cs = 16
            img = np.full((N * cs, N * cs, 3), 255, dtype=np.uint8)
            img[::cs, :, :] = 200
            img[:, ::cs, :] = 200
            ys, xs = np.nonzero(target)
            for cy, cx in zip(ys, xs):
                img[cy * cs + 1 : (cy + 1) * cs, cx * cs + 1 : (cx + 1) * cs] = self.target_color
            for g in self.groups:
                s, e = self.slices[g]
                for a in range(s, e):
                    r0, c0 = y[a] * cs, x[a] * cs
                    img[r0 + 4 : r0 + cs - 3, c0 + 4 : c0 + cs - 3] = self.colors[g]
            return img
        raise InputError(f"unknown render mode {mode!r}; allowed: 'ansi', 'rgb_array'")

    def __repr__(self) -> str:
        teams = ", ".join(f"{g}={n}" for g, n in zip(self.groups, self.sizes))
        return (f"{type(self).__name__}(N={self.N}, {teams}, vision={self.v}, max_steps="
                f"{self.config.max_steps}, comm_size={self.comm_size}, num_envs={self.num_envs})")
