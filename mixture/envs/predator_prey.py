"""Predator-Prey (docs/original.md#predator-prey): predators with limited vision find a stationary prey and
move onto it."""

from __future__ import annotations

import torch

from .grid import GridEnv

TIME_REWARD = -0.05


class PredatorPreyEnv(GridEnv):
    """Batched Predator-Prey.

    Group ``predator`` ``[B, n]``: observation ``[pos(2), vision(3*(2v+1)^2)]`` (channels: predators,
    prey, boundary), actions 0-3 move, 4 stay. A predator on a prey cell is frozen. Success: every
    predator stands on a prey cell. Env reward: -0.05 per predator per step, 0 once on a prey cell.
    """

    target_name = "prey"

    def _reset_envs(self, idx: torch.Tensor) -> None:
        prey = self._place(idx, self.config.n_targets)
        self.target[idx] = False
        self.target[idx.unsqueeze(-1), prey] = True

    def _move_all(self, actions: torch.Tensor) -> torch.Tensor:
        """Move every agent (one on a prey cell stays); return whether each was on a prey cell before."""
        cells = torch.add(self.x, self.y, alpha=self.N)
        on = self.target.gather(1, cells)
        new = torch.where(on, cells, self._move_cells(cells, actions))
        self._set_cells(new)
        self._cells_cache = new
        return on

    def _apply(self, actions: torch.Tensor) -> torch.Tensor:
        self._move_all(actions)
        self._pred_on_prey = on = self.target.gather(1, self._cells_cache)
        return torch.where(on, 0.0, TIME_REWARD)

    def _success(self) -> torch.Tensor:
        return self._pred_on_prey.all(-1)
