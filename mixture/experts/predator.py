"""Predator-Prey and Predator-Capture-Prey experts (docs/original.md#predator-prey-expert), batched over envs.

Team memory (per env, cleared on reset): ``prey[N, N]`` (known prey cells) and ``observed[N, N]`` (ever
seen), both built only from the agents' observations:

* every predator marks the in-grid cells of its FOV observed and the prey cells it sees as prey;
* (PCP) every capture agent gives movement feedback: if its position did not change since the previous
  step its cell holds a prey (capture agents are frozen only on prey, and the expert never asks them to
  stay or to leave the grid while exploring); if it moved, its previous cell is marked observed.

Actions: if a prey cell is known, every predator steps ``direction_to`` its Manhattan-nearest known prey
(ties: first in row-major order; on the prey: 4 = stay) and every capture agent does the same but issues
5 (capture) when on it. Otherwise the predators explore (``explore.explore_actions`` with their vision),
the observed map is extended by the windows they will see after their moves, and the capture agents
explore on that map with vision 0.
"""

from __future__ import annotations

import numpy as np

from ._grid import ACT, CARDINALS, STAY, direction_to, mark_windows, nearest_cell
from .explore import explore_actions


class PredatorExpert:
    """Numpy core of the PP / PCP expert for a batch of ``B`` envs.

    ``act(positions, vision, reset)`` takes the decoded positions ``{group: [B, n, 2] (x, y)}``, the
    predators' vision crops ``[B, n_predator, C, 2v+1, 2v+1]`` and a ``[B]`` bool mask of envs whose episode
    just started; it returns ``{group: [B, n] int64}`` env actions.
    """

    def __init__(self, map_size: int, vision: int, n_predator: int, n_capture: int = 0,
                 rng: np.random.Generator | None = None):
        self.N, self.v = int(map_size), int(vision)
        self.n_predator, self.n_capture = int(n_predator), int(n_capture)
        # vision channels: one per group, then the prey, then the boundary
        self.prey_channel = 2 if self.n_capture else 1
        self.rng = rng if rng is not None else np.random.default_rng()
        self.B = 0

    def allocate(self, batch: int) -> None:
        N = self.N
        self.B = batch
        self.prey = np.zeros((batch, N, N), dtype=bool)
        self.observed = np.zeros((batch, N, N), dtype=bool)
        self.last_capture = np.zeros((batch, self.n_capture, 2), dtype=np.int64)
        self.has_last = np.zeros(batch, dtype=bool)

    def reset(self, mask: np.ndarray) -> None:
        self.prey[mask] = False
        self.observed[mask] = False
        self.has_last[mask] = False

    def update_memory(self, pred_pos: np.ndarray, vision: np.ndarray, cap_pos: np.ndarray | None) -> None:
        B = pred_pos.shape[0]
        if self.n_capture:
            moved = (self.last_capture != cap_pos).any(-1)  # [B, n_cap]
            b = np.broadcast_to(np.arange(B)[:, None], moved.shape)
            stayed = ~moved & self.has_last[:, None]
            self.prey[b[stayed], cap_pos[..., 1][stayed], cap_pos[..., 0][stayed]] = True
            left = moved & self.has_last[:, None]
            last = self.last_capture
            self.observed[b[left], last[..., 1][left], last[..., 0][left]] = True
        mark_windows(self.observed, pred_pos, self.v)
        seen = np.zeros_like(self.prey)
        mark_windows(seen, pred_pos, self.v, values=vision[:, :, self.prey_channel] > 0.5)
        self.prey |= seen

    def act(self, positions: dict[str, np.ndarray], vision: np.ndarray, reset: np.ndarray) -> dict:
        pred_pos = positions["predator"]
        cap_pos = positions.get("capture") if self.n_capture else None
        B = pred_pos.shape[0]
        if B != self.B:
            self.allocate(B)
            reset = np.ones(B, dtype=bool)
        self.reset(np.asarray(reset, dtype=bool))
        self.update_memory(pred_pos, vision, cap_pos)

        pred_act = np.full((B, self.n_predator), STAY, dtype=np.int64)
        cap_act = np.full((B, self.n_capture), STAY, dtype=np.int64)
        known = self.prey.any(axis=(1, 2))
        k = np.flatnonzero(known)
        if len(k):
            prey = self.prey[k]
            pred_act[k] = direction_to(pred_pos[k], nearest_cell(pred_pos[k], prey))
            if self.n_capture:
                a = direction_to(cap_pos[k], nearest_cell(cap_pos[k], prey))
                cap_act[k] = np.where(a == STAY, ACT, a)
        e = np.flatnonzero(~known)
        if len(e):
            moves = explore_actions(self.observed[e], pred_pos[e], self.v, self.rng)
            pred_act[e] = moves
            if self.n_capture:
                after = self.observed[e].copy()
                mark_windows(after, pred_pos[e] + CARDINALS[moves], self.v)
                cap_act[e] = explore_actions(after, cap_pos[e], 0, self.rng)
        out = {"predator": pred_act}
        if self.n_capture:
            out["capture"] = cap_act
            self.last_capture = cap_pos.copy()
            self.has_last[:] = True
        return out
