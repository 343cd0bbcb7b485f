"""Predator-Capture-Prey (docs/original.md#predator-capture-prey): predators find the prey; capture
agents, blind, must capture it."""

from __future__ import annotations

import torch
from torchrl.data import Unbounded

from .grid import SPECIAL
from .predator_prey import TIME_REWARD, PredatorPreyEnv


class PredatorCaptureEnv(PredatorPreyEnv):
    """Batched Predator-Capture-Prey.

    Groups ``predator`` (as in Predator-Prey, vision channels: predators, capture agents, prey,
    boundary) and ``capture`` (observation ``pos`` only; actions 0-3 move, 4 stay, 5 capture). A capture
    agent on a prey cell cannot move; action 5 there captures (so it must stand on the prey *before* the
    step in which it captures). Success: every capture agent has captured and every predator is on a prey
    cell. Env reward: -0.05 per step for each agent not yet done (predator off the prey, capture agent not
    yet captured). Extra output ``"num_captured"`` ``[B, 1]``.
    """

    state_names = (*PredatorPreyEnv.state_names, "captured")

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        s, e = self.slices["capture"]
        self.captured = torch.zeros(self.num_envs, e - s, dtype=torch.bool, device=self.device)

    def _extra_specs(self) -> dict:
        return {"num_captured": Unbounded((self.num_envs, 1), dtype=torch.long, device=self.device)}

    def _extra_obs(self, rows=None) -> dict:
        return {"num_captured": self._sel(self.captured, rows).sum(-1, keepdim=True)}

    def _reset_envs(self, idx: torch.Tensor) -> None:
        super()._reset_envs(idx)
        self.captured[idx] = False

    def _apply(self, actions: torch.Tensor) -> torch.Tensor:
        # Predators on the prey are frozen and capture agents on the prey cannot move: one rule for all.
        ps, pe = self.slices["predator"]
        cs, ce = self.slices["capture"]
        on = self._move_all(actions)
        self.captured |= on[:, cs:ce] & (actions[:, cs:ce] == SPECIAL)
        self._pred_on_prey = self.target.gather(1, self._cells_cache[:, ps:pe])
        done = torch.cat([self._pred_on_prey, self.captured], dim=1)
        return torch.where(done, 0.0, TIME_REWARD)

    def _success(self) -> torch.Tensor:
        return self._pred_on_prey.all(-1) & self.captured.all(-1)
