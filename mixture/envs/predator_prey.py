"""Predator-Prey (SPEC §2.2): predators with limited vision find a stationary prey and move onto it."""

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

    def _on_prey(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return self.target.gather(1, y * self.N + x)

    def _move_predators(self, actions: torch.Tensor, s: int, e: int) -> torch.Tensor:
        """Move predators ``s:e`` (frozen on prey); return whether each ends on a prey cell."""
        x, y = self.x[:, s:e], self.y[:, s:e]
        frozen = self._on_prey(x, y)
        nx, ny, inside = self._moved(actions[:, s:e], x, y)
        go = inside & ~frozen
        self.x[:, s:e] = torch.where(go, nx, x)
        self.y[:, s:e] = torch.where(go, ny, y)
        return self._on_prey(self.x[:, s:e], self.y[:, s:e])

    def _apply(self, actions: torch.Tensor) -> torch.Tensor:
        s, e = self.slices["predator"]
        self._pred_on_prey = self._move_predators(actions, s, e)
        return torch.where(self._pred_on_prey, 0.0, TIME_REWARD)

    def _success(self) -> torch.Tensor:
        return self._pred_on_prey.all(-1)
