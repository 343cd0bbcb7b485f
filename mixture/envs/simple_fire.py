"""SimpleFireCommander (docs/original.md#simplefirecommander): the human-study variant with a random-walk
fire.

Same spaces, observations and step order as FireCommander. With ``fire_propagation_period = p`` the
fronts (initially the initial fire cells) move every ``p`` steps by ``(dx, dy)`` each uniform in
``{-1, 0, 1}`` (a move off the grid is rejected), and the burning set is unioned with the front cells every
step. With ``p = None`` the fire never spreads. Changes from the original, on purpose: dousing a cell
removes *every* front in it (the original removed one, so a cell shared by two fronts re-ignited), the
source bonus of the env reward fires as in FireCommander (it never did in the original), and the random
walk uses the env's seeded stream (the original used numpy's global RNG).

:meth:`spread` moves the fire outside ``step`` (the human game spreads it on wall-clock time).
"""

from __future__ import annotations

import torch

from .fire_commander import FireCommanderEnv


class SimpleFireCommanderEnv(FireCommanderEnv):
    """Batched SimpleFireCommander; see the module docstring."""

    def _reset_fire_model(self, idx: torch.Tensor) -> None:
        pass

    def _propagate(self, idx: torch.Tensor | None) -> None:
        period = self.config.fire_propagation_period
        if period is None:
            return
        sel = slice(None) if idx is None else idx
        due = (self.t[sel] % period == 0).unsqueeze(-1)
        self._walk(idx, due)

    def _walk(self, idx: torch.Tensor | None, due: torch.Tensor) -> None:
        N = self.N
        sel = slice(None) if idx is None else idx
        fx, fy, alive = self.fx[sel], self.fy[sel], self.alive[sel]
        F = fx.shape[1]
        d = self.rng.randint(idx, 2 * F, 3).float() - 1.0
        nx, ny = fx + d[:, :F], fy + d[:, F:]
        ok = due & alive & (nx >= 0) & (nx <= N - 1) & (ny >= 0) & (ny <= N - 1)
        fx, fy = torch.where(ok, nx, fx), torch.where(ok, ny, fy)
        self.fx[sel], self.fy[sel] = fx, fy
        self._ignite(idx, fy.long() * N + fx.long(), alive)

    def spread(self, idx: torch.Tensor | None = None) -> None:
        """Move the fire of envs ``idx`` (1-D int64; all when ``None``) one random-walk step now."""
        n = self.num_envs if idx is None else idx.numel()
        self._walk(idx, torch.ones(n, 1, dtype=torch.bool, device=self.device))
