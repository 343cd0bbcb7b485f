"""FireCommander (docs/original.md#firecommander): perception agents find a spreading wildfire, action agents
douse it.

The fire is the simplified FARSITE front model of the original: each initial fire is a continuous
*front* particle that drifts every step by ``C(R, U) * (sin Θ, cos Θ)`` and sets the cell it lands in on
fire (truncation to cells, clipping to the grid). Burning cells never burn out. Dousing a cell removes it
from the burning set and deletes every front in it. Wind (mean speed ``U(0,1)*N/5``, mean direction
``U(0, 2π)``, then ``N`` speeds ``~Normal(mean, 2)`` and ``N`` directions ``~Normal(mean, 2)``) and the
per-cell spread rates ``U[1e-15, 7)`` are drawn at reset from the env's own seeded stream (the original
drew the wind means from numpy's global RNG, docs/original.md#seeding — fixed here so that ``seed``
reproduces FC).
"""

from __future__ import annotations

import math

import torch
from torchrl.data import Bounded, Unbounded

from .grid import SPECIAL, GridEnv

FIRE_REWARD = -0.1
SOURCE_BONUS = 10.0
MAX_FUEL = 7.0


def _count(target: torch.Tensor) -> torch.Tensor:
    """``[R, N*N]`` bool -> ``[R, 1]`` int64 count of the true cells."""
    return target.view(torch.uint8).sum(-1, keepdim=True, dtype=torch.int32).long()


class FireCommanderEnv(GridEnv):
    """Batched FireCommander.

    Groups ``perception`` (observation ``[pos(2), vision(4*(2v+1)^2)]``, channels: perception agents,
    action agents, burning cells, boundary; actions 0-3 move, 4 stay) and ``action`` (observation ``pos``;
    actions 0-3 move, 4 stay, 5 extinguish; with the diagnostic ``own_cell_fire`` override
    ``[pos(2), burning(1)]``, whether its own cell burns). Step order: perception agents move, action
    agents move or douse the cell they stand on (a cell set on fire by this step's spread can be doused only
    next step), then the fire spreads. Success: no burning cell is left after the spread.

    Env reward (MARL baseline): every agent ``-0.1 * |burning cells before the step|``; an action agent that
    deletes a front gets +10, and every perception agent gets +10 when any front is deleted.
    Extra outputs: ``"num_extinguished"`` ``[B, 1]`` (cells doused this episode) and ``"num_burning"``.
    """

    target_name = "fire"
    state_names = (*GridEnv.state_names, "fx", "fy", "alive", "spread_rate", "wind_speed", "wind_dir",
                   "num_extinguished")
    target_glyph = "*"
    target_color = (230, 50, 30)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        B, F, N, dev = self.num_envs, self.config.n_targets, self.N, self.device
        # Front positions: ``fx`` / ``fy`` ``[B, F]`` are views of one ``[B, 2, F]`` tensor so that the
        # spread moves both coordinates with one op each.
        self._fxy = torch.zeros(B, 2, F, device=dev)
        self.fx, self.fy = self._fxy[:, 0], self._fxy[:, 1]
        self.alive = torch.zeros(B, F, dtype=torch.bool, device=dev)
        self.spread_rate = torch.zeros(B, N * N, device=dev)
        self.wind_speed = torch.zeros(B, N, device=dev)
        self.wind_dir = torch.zeros(B, N, device=dev)
        self.num_extinguished = torch.zeros(B, dtype=torch.long, device=dev)
        s, e = self.slices["action"]
        n = e - s
        self._earlier = torch.ones(n, n, dtype=torch.bool, device=dev).tril(-1)  # [j, k]: k < j

    def _extra_specs(self) -> dict:
        B, dev = self.num_envs, self.device
        return {"num_extinguished": Unbounded((B, 1), dtype=torch.long, device=dev),
                "num_burning": Unbounded((B, 1), dtype=torch.long, device=dev)}

    def _extra_obs(self, rows=None) -> dict:
        return {"num_extinguished": self._sel(self.num_extinguished, rows).unsqueeze(-1).clone(),
                "num_burning": self._burning(rows) if rows is not None else self._burning().clone()}

    def _own_cell_burning(self, rows: torch.Tensor | None) -> torch.Tensor:
        """``[R, n_action, 1]`` float32: 1 where the action agent's cell burns."""
        s, e = self.slices["action"]
        burning = self._sel(self.target, rows).gather(1, self._cells_of(rows)[:, s:e])
        return burning.unsqueeze(-1).to(torch.float32)

    def _observations(self, state: torch.Tensor, rows: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        out = super()._observations(state, rows)
        if self.config.own_cell_fire:  # the oracle diagnostic: [R, n_action, 3] = [pos(2), burning(1)]
            out["action"] = torch.cat([out["action"], self._own_cell_burning(rows)], dim=-1)
        return out

    def _group_extra_specs(self, group: str) -> dict:
        if group != "action" or not self.config.own_cell_fire_label:
            return {}
        n = self.config.teams["action"]
        return {"own_cell_fire": Bounded(0.0, 1.0, (self.num_envs, n, 1), device=self.device)}

    def _group_extra_obs(self, rows: torch.Tensor | None = None) -> dict:
        if not self.config.own_cell_fire_label:  # the label of the --own-fire-coef auxiliary loss
            return {}
        return {"action": {"own_cell_fire": self._own_cell_burning(rows)}}

    # ------------------------------------------------------------------ reset
    def _reset_envs(self, idx: torch.Tensor) -> None:
        fires = self._place(idx, self.config.n_targets)
        self.target[idx] = False
        self.target[idx.unsqueeze(-1), fires] = True
        self.fx[idx] = (fires % self.N).float()
        self.fy[idx] = (fires // self.N).float()
        self.alive[idx] = True
        self.num_extinguished[idx] = 0
        self._reset_fire_model(idx)

    def _reset_fire_model(self, idx: torch.Tensor) -> None:
        N = self.N
        self.spread_rate[idx] = 1e-15 + self.rng.uniform(idx, N * N) * (MAX_FUEL - 1e-15)
        means = self.rng.uniform(idx, 2)
        self.wind_speed[idx] = means[:, :1] * (N / 5) + 2.0 * self.rng.normal(idx, N)
        self.wind_dir[idx] = means[:, 1:] * (2 * math.pi) + 2.0 * self.rng.normal(idx, N)

    # ------------------------------------------------------------------ step
    def front_cells(self) -> torch.Tensor:
        """Cell ``int(y)*N + int(x)`` of every front, ``[B, F]``."""
        return self.fy.long() * self.N + self.fx.long()

    def _apply(self, actions: torch.Tensor) -> torch.Tensor:
        N = self.N
        burning_before = self._burning()
        ps, pe = self.slices["perception"]
        s, e = self.slices["action"]
        # Action agents douse the cell they stand on (action 5: they stay) or move; perception agents move.
        cells = torch.add(self.x, self.y, alpha=N)
        cell, a = cells[:, s:e], actions[:, s:e]
        douse = (a == SPECIAL) & self.target.gather(1, cell)
        new = self._move_cells(cells, actions)
        self._set_cells(new)
        self._cells_cache = new
        # ``+ 0.0`` as the bonus sum always did (it turns -0.0 into 0.0 when nothing burns).
        per_env = burning_before.to(torch.float32) * FIRE_REWARD
        rewards = torch.add(per_env.expand(self.num_envs, self.n_agents), 0.0)
        if douse.any():
            fcell = self.front_cells()
            was = self.target.gather(1, fcell)
            # A cell is doused when any agent on it douses: min over "keeps" (0 = doused) of those agents.
            self.target.view(torch.uint8).scatter_reduce_(1, cell, (~douse).view(torch.uint8), "amin")
            killed = self.alive & was & ~self.target.gather(1, fcell)  # fronts in doused cells
            self.alive &= ~killed
            self.num_extinguished += (burning_before - self._burning()).squeeze(-1)
            hit = killed.any(-1).nonzero().squeeze(-1)
            if hit.numel():
                self._source_bonus(rewards, hit, cell[hit], douse[hit], fcell[hit], killed[hit], s, e, ps, pe)
        self._propagate(None)
        return rewards

    def _source_bonus(self, rewards, rows, cell, douse, fcell, killed, s, e, ps, pe) -> None:
        """Add the +10 source bonus in envs ``rows`` where a front was deleted: to the action agent that
        deleted it (the first one dousing that cell) and to every perception agent."""
        same = cell.unsqueeze(-1) == cell.unsqueeze(-2)  # [R, j, k]
        first = douse & ~(same & douse.unsqueeze(1) & self._earlier).any(-1)  # no earlier agent doused it
        deleted = first & ((fcell.unsqueeze(1) == cell.unsqueeze(-1)) & killed.unsqueeze(1)).any(-1)
        rewards[rows, s:e] += deleted.to(torch.float32) * SOURCE_BONUS
        rewards[rows, ps:pe] += SOURCE_BONUS  # a front was deleted in each of these envs

    def _propagate(self, idx: torch.Tensor | None) -> None:
        """Move every live front of envs ``idx`` (all when ``None``) one step and ignite its cell.

        Per front (``[R, F]``): ``rate`` of the cell it rounds to, a wind draw ``k`` (speed) and ``k'``
        (direction), ``C = 0.5 (rate - rate / HB(speed_k))``, then ``(x, y) += C (sin θ_k', cos θ_k')``
        clipped to the grid; ``(x, y)`` move together as the rows of ``_fxy`` ``[R, 2, F]``."""
        N = self.N
        sel = self._sel
        fxy, alive = sel(self._fxy, idx), sel(self.alive, idx)
        F = fxy.shape[2]
        r = torch.round(fxy).long()
        rate = sel(self.spread_rate, idx).gather(1, torch.add(r[:, 0], r[:, 1], alpha=N))
        k = self.rng.randint(idx, 2 * F, N)
        hb, trig = self._wind_terms()
        c = 0.5 * (rate - rate / sel(hb, idx).gather(1, k[:, :F]))
        sincos = sel(trig, idx).gather(2, k[:, F:].unsqueeze(1).expand(-1, 2, -1))  # [R, 2, F]
        moved = torch.where(alive.unsqueeze(1), (fxy + c.unsqueeze(1) * sincos).clamp_(0, N - 1), fxy)
        if idx is None:
            self._fxy.copy_(moved)
        else:
            self._fxy[idx] = moved
        cell = moved.long()
        self._ignite(idx, torch.add(cell[:, 0], cell[:, 1], alpha=N), alive)

    def _wind_terms(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-wind-draw terms of the spread: the length-to-breadth ratio ``HB(speed)`` ``[B, N]`` and
        ``(sin, cos)`` of the direction ``[B, 2, N]``. They only change with the wind (drawn at reset), so
        they are computed once per change of ``wind_speed`` / ``wind_dir`` instead of for every front at
        every step; elementwise, so the values are bit-identical."""
        return self._derived("_wind_cache", (self.wind_speed, self.wind_dir), self._compute_wind_terms)

    def _compute_wind_terms(self) -> tuple[torch.Tensor, torch.Tensor]:
        speed = self.wind_speed
        lb = 0.936 * torch.exp(0.2566 * speed) + 0.461 * torch.exp(-0.1548 * speed) - 0.397
        root = torch.sqrt(torch.abs(lb * lb - 1.0))
        return (lb + root) / (lb - root), torch.stack((torch.sin(self.wind_dir), torch.cos(self.wind_dir)), 1)

    def _ignite(self, idx: torch.Tensor | None, cells: torch.Tensor, alive: torch.Tensor) -> None:
        """Set the cells ``[R, F]`` of the live fronts of envs ``idx`` (all when ``None``) on fire."""
        if idx is None:
            self.target.view(torch.uint8).scatter_reduce_(1, cells, alive.view(torch.uint8), "amax")
            return
        target = self.target[idx]
        target.view(torch.uint8).scatter_reduce_(1, cells, alive.view(torch.uint8), "amax")
        self.target[idx] = target

    def _burning(self, rows: torch.Tensor | None = None) -> torch.Tensor:
        """Burning cells per env, ``[R, 1]`` int64, as a uint8 row sum in int32 (a bool ``sum``/``any``
        over ``N*N`` cells is 2-5x slower at B=4096). For all envs it is kept until ``target`` changes: the
        step counts once after the spread for both the success test and the ``num_burning`` output."""
        if rows is not None:
            return _count(self.target[rows])
        return self._derived("_burning_cache", (self.target,), lambda: _count(self.target))

    def _success(self) -> torch.Tensor:
        return self._burning().squeeze(-1) == 0
