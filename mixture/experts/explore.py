"""Batched greedy exploration (``get_explore_actions``, step 3 of docs/original.md#predator-prey-expert),
shared by the PP and PCP experts.

Values are kept in integer tenths so every comparison is exact: ``V = 10 * (# unobserved cells within
Chebyshev v) - (# unobserved 4-neighbours)`` is ten times the original's ``count - 0.1 * neighbours``.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from ._grid import CARDINALS, box_count, in_bounds, manhattan, neighbour_count, window_offsets

#: Low-level move orderings tried per call (the original's ``iters=10``).
N_ORDERINGS = 10


def target_values(observed: np.ndarray, vision: int) -> np.ndarray:
    """High-level value map ``V`` (integer tenths) of docs/original.md#predator-prey-expert: unobserved cells
    an agent at ``c`` would see, minus 0.1 per unobserved 4-neighbour of ``c``."""
    unobs = ~observed
    return 10 * box_count(unobs, vision) - neighbour_count(unobs)


def cell_values(observed: np.ndarray) -> np.ndarray:
    """Low-level per-cell value ``V2`` (integer tenths): ``1[unobserved] - 0.1 * unobserved neighbours``,
    clipped at 0."""
    unobs = ~observed
    return np.maximum(10 * unobs.astype(np.int64) - neighbour_count(unobs), 0)


def greedy_targets(observed: np.ndarray, n_units: int, vision: int, rng: np.random.Generator) -> np.ndarray:
    """One high-level target per unit: repeatedly the max of ``V`` (ties uniformly at random), then ``V -= 1``
    over the ``(2v+1)^2`` window around it. Returns ``[B, n_units, 2]`` ``(x, y)``."""
    B, N, _ = observed.shape
    v = target_values(observed, vision)
    ys, xs = np.divmod(np.arange(N * N), N)
    out = np.empty((B, n_units, 2), dtype=np.int64)
    flat_v = v.reshape(B, N * N)
    for k in range(n_units):
        best = flat_v.max(axis=1, keepdims=True)
        r = np.where(flat_v == best, rng.random(flat_v.shape), -1.0)
        idx = r.argmax(axis=1)
        tx, ty = xs[idx], ys[idx]
        out[:, k, 0], out[:, k, 1] = tx, ty
        win = (np.abs(xs[None] - tx[:, None]) <= vision) & (np.abs(ys[None] - ty[:, None]) <= vision)
        flat_v = flat_v - 10 * win
    return out


def assign_targets(unit_pos: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Hungarian assignment (``scipy.optimize.linear_sum_assignment``) of targets to units with Manhattan
    cost; returns each unit's target ``[B, n, 2]``."""
    cost = manhattan(unit_pos[:, :, None, :], targets[:, None, :, :])  # [B, n_units, n_targets]
    out = np.empty_like(unit_pos)
    for b in range(unit_pos.shape[0]):
        _, col = linear_sum_assignment(cost[b])
        out[b] = targets[b, col]
    return out


def explore_actions(
    observed: np.ndarray,
    unit_pos: np.ndarray,
    vision: int,
    rng: np.random.Generator,
    iters: int = N_ORDERINGS,
) -> np.ndarray:
    """Moves (0..3, never stay) of ``unit_pos [B, n, 2]`` given the team's ``observed [B, N, N]``.

    High level: greedy targets + Hungarian assignment. Low level: ``iters`` random orderings of the units;
    in each ordering every unit in turn takes the move maximising the key ``(end cell in bounds, sum of V2
    over the not-yet-claimed cells of its end window, -Manhattan(end, target), uniform random)`` and claims
    that window; the ordering whose element-wise key sum is lexicographically largest wins (first on ties).
    """
    B, N, _ = observed.shape
    n = unit_pos.shape[1]
    targets = assign_targets(unit_pos, greedy_targets(observed, n, vision, rng))

    pad = vision + 1  # end cells are at most one step outside the grid
    Np = N + 2 * pad
    v2 = np.pad(cell_values(observed), ((0, 0), (pad, pad), (pad, pad))).reshape(B, 1, Np * Np)
    off = window_offsets(vision)  # [W2, 2]
    claimed = np.zeros((B, iters, Np * Np), dtype=bool)

    order = np.argsort(rng.random((B, iters, n)), axis=-1)  # a uniform random permutation per ordering
    bi = np.arange(B)[:, None]
    max_rev = 10 * len(off) + 1
    max_d = 2 * N + 3
    tot_rev = np.zeros((B, iters), dtype=np.int64)
    tot_close = np.zeros((B, iters), dtype=np.int64)
    tot_rand = np.zeros((B, iters))
    moves = np.empty((B, iters, n), dtype=np.int64)
    for s in range(n):
        a = order[:, :, s]  # [B, I]
        pos = unit_pos[bi, a]  # [B, I, 2]
        tgt = targets[bi, a]
        ends = pos[:, :, None, :] + CARDINALS  # [B, I, 4, 2]
        inb = in_bounds(ends, N)
        cells = ends[:, :, :, None, :] + off + pad  # padded coords [B, I, 4, W2, 2]
        flat = (cells[..., 1] * Np + cells[..., 0]).reshape(B, iters, -1)
        vals = np.take_along_axis(np.broadcast_to(v2, (B, iters, Np * Np)), flat, axis=2)
        free = ~np.take_along_axis(claimed, flat, axis=2)
        rev = (vals * free).reshape(B, iters, 4, -1).sum(-1)  # [B, I, 4]
        close = max_d - manhattan(ends, tgt[:, :, None, :])  # >= 0
        rand = rng.random((B, iters, 4))
        key = (inb * max_rev + rev) * (max_d + 1) + close + 0.999 * rand
        choice = key.argmax(-1)  # [B, I]
        moves[bi, np.arange(iters)[None], a] = choice
        pick = choice[..., None]
        tot_rev += np.take_along_axis(rev, pick, -1)[..., 0]
        tot_close += np.take_along_axis(close, pick, -1)[..., 0]
        tot_rand += np.take_along_axis(rand, pick, -1)[..., 0]
        won = np.take_along_axis(flat.reshape(B, iters, 4, -1), pick[..., None], 2)[:, :, 0]  # [B, I, W2]
        np.put_along_axis(claimed, won, True, axis=2)
    # (the in-bounds component of the summed key is n for every ordering: some move is always in bounds)
    total = (tot_rev * (n * (max_d + 1) + 1) + tot_close) + tot_rand / (n + 1)
    best = total.argmax(-1)
    return moves[np.arange(B), best]
