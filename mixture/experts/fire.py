"""FireCommander expert (docs/original.md#firecommander-expert), batched over envs; also drives
SimpleFireCommander (``fc-human-*``).

Team memory (per env, cleared on reset): the belief map ``P[N, N]`` (initially 0.1) and
``actively_observed[N, N]``. Each step:

1. every perception agent writes the burning channel of its FOV into ``P`` and marks those cells observed;
2. ``P <- max(P, gaussian_filter(P, sigma=0.5))`` (scipy defaults: reflect boundary, truncate 4);
3. entropies ``H = -p ln p - (1-p) ln(1-p)``; known fires are the cells with ``P == 1``; unobserved cells
   are then floored at 1e-4 and rounded to 5 decimals;
4. perception agents choose jointly: per agent the in-bounds moves that keep it within Manhattan ``v+2`` of
   the nearest action agent (else the moves minimising that distance); all joint candidates (or 100
   uniformly sampled ones when there are more than 100); the score of a joint move is the entropy of the
   union of the strips each agent would newly reveal, minus the cells within Chebyshev 1 of a perception
   agent, plus the tie-breaker ``1e-6 * sum_i sum_c H[c] / (10 + Manhattan(end_i, c'))``; first maximum wins;
5. action agents: minimum-weight full matching (Manhattan) of known fires and action agents (scipy's
   ``linear_sum_assignment``, which is what networkx's ``minimum_weight_full_matching`` calls); unmatched
   agents target their nearest perception agent. In index order, an agent whose cell has ``P == 1``
   extinguishes (5) and sets ``P`` there to 0; otherwise it heads for a known fire (see the variants).

Variants (``variant=``):

* ``"original"`` (default) reproduces the authors' code, bugs included, because that is what produced the
  paper's Table 3 and its demonstration sets: the tie-breaker uses the cell with x and y swapped
  (``c' = (y, x)``), and the "nearby fire" test is only ``Chebyshev(agent, fire) != 0``, so an action agent
  always heads for the free known fire (not occupied by an action agent) closest to its *target*.
* ``"corrected"``: the tie-breaker uses the cell itself, and a known fire counts as "nearby" only within
  Chebyshev distance 1 of the agent (our reading of the intent); without a nearby fire an agent within
  Manhattan 2 of its target heads for the free fire closest to the target within Manhattan 2 of it, else
  for its target (the branch that is dead code in the original).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter
from scipy.optimize import linear_sum_assignment
from scipy.special import entr

from mixture.errors import InputError

from ._grid import ACT, CARDINALS, direction_to, in_bounds, manhattan, mark_windows, nearest_cell

#: Joint perception candidates evaluated per step (the original samples 100 when the product is larger).
MAX_JOINT = 100
SIGMA = 0.5
PRIOR = 0.1
VARIANTS = ("original", "corrected")


def spread(p: np.ndarray) -> np.ndarray:
    """``max(P, gaussian_filter(P, 0.5))`` per env of ``p [B, N, N]`` (no smoothing across envs)."""
    return np.maximum(p, gaussian_filter(p, sigma=(0.0, SIGMA, SIGMA)))


def binary_entropy(p: np.ndarray) -> np.ndarray:
    """``scipy.stats.entropy([p, 1 - p])`` elementwise (nats; the pair is normalised as scipy does)."""
    q = 1.0 - p
    s = p + q
    return entr(p / s) + entr(q / s)


def _distance_kernel(n: int) -> np.ndarray:
    ys, xs = np.divmod(np.arange(n * n), n)
    d = np.abs(xs[:, None] - xs[None]) + np.abs(ys[:, None] - ys[None])
    return 1.0 / (10.0 + d)


class FireExpert:
    """Numpy core of the FireCommander expert for a batch of envs (see the module docstring).

    ``act(positions, vision, reset)``: ``positions = {"perception": [B, n_p, 2], "action": [B, n_a, 2]}``
    (x, y), ``vision`` the perception crops ``[B, n_p, C, 2v+1, 2v+1]``, ``reset`` a ``[B]`` bool mask of
    envs whose episode just started. Returns ``{"perception": [B, n_p], "action": [B, n_a]}`` int64.
    """

    fire_channel = 2  # channels: perception, action, burning, boundary

    def __init__(self, map_size: int, vision: int, n_perception: int, n_action: int,
                 variant: str = "original", rng: np.random.Generator | None = None):
        if variant not in VARIANTS:
            raise InputError(f"unknown FireCommander expert variant {variant!r}; "
                             f"allowed: {', '.join(VARIANTS)}")
        self.N, self.v = int(map_size), int(vision)
        if self.v < 1:
            # the strip a move reveals lies at distance v + 1 = 1, inside the Chebyshev-1 cells the score
            # leaves out: every joint move would score 0 and only the 1e-6 tie-breaker would steer
            # (measured: fc-5x5 3 % and fc-10x10 0 % of episodes finished at vision 0)
            raise InputError(f"the FireCommander expert needs vision >= 1, got vision={vision} (its "
                             "perception score leaves out the cells within Chebyshev 1 of a perception "
                             "agent, which at vision 0 is every cell a move reveals)")
        self.n_perception, self.n_action = int(n_perception), int(n_action)
        self.variant = variant
        self.rng = rng if rng is not None else np.random.default_rng()
        self.kernel = _distance_kernel(self.N)
        v = self.v
        # strip of 2v+1 cells at distance v+1 ahead of the agent's current cell, per move
        k = np.arange(-v, v + 1)
        fwd = CARDINALS[:, None, :]
        rot = np.stack([-CARDINALS[:, 1], CARDINALS[:, 0]], axis=-1)[:, None, :]
        self.strip = (v + 1) * fwd + k[None, :, None] * rot  # [4, 2v+1, 2]
        self.B = 0

    # ----------------------------------------------------------------------------------------- memory
    def allocate(self, batch: int) -> None:
        self.B = batch
        self.belief = np.full((batch, self.N, self.N), PRIOR)
        self.observed = np.zeros((batch, self.N, self.N), dtype=bool)

    def reset(self, mask: np.ndarray) -> None:
        self.belief[mask] = PRIOR
        self.observed[mask] = False

    def update_memory(self, p_pos: np.ndarray, vision: np.ndarray):
        """Steps 1-3; returns ``(H, known)`` and leaves the rounded belief in ``self.belief``."""
        mark_windows(self.belief, p_pos, self.v, values=vision[:, :, self.fire_channel].astype(np.float64))
        mark_windows(self.observed, p_pos, self.v)
        p = spread(self.belief)
        h = binary_entropy(p)
        known = p == 1.0
        self.belief = np.where(self.observed, p, np.round(np.maximum(p, 1e-4), 5))
        return h, known

    # ------------------------------------------------------------------------------------- perception
    def perception_actions(self, p_pos: np.ndarray, a_pos: np.ndarray, h: np.ndarray) -> np.ndarray:
        B, N, v = p_pos.shape[0], self.N, self.v
        n_p = self.n_perception
        ends = p_pos[:, :, None, :] + CARDINALS  # [B, n_p, 4, 2]
        inb = in_bounds(ends, N)
        dist = manhattan(ends[:, :, :, None, :], a_pos[:, None, None, :, :]).min(-1)  # [B, n_p, 4]
        within = inb & (dist <= v + 2)
        dmin = np.where(inb, dist, np.iinfo(np.int64).max).min(-1, keepdims=True)
        cand = np.where(within.any(-1, keepdims=True), within, inb & (dist == dmin))
        count = cand.sum(-1)  # [B, n_p] >= 1
        ordered = np.argsort(~cand, axis=-1, kind="stable")  # candidate moves first, in action order

        # joint candidates: the Cartesian product (last agent fastest, as itertools.product) or 100 samples
        J = MAX_JOINT
        j = np.arange(J)
        stride = np.ones_like(count)
        for i in range(n_p - 2, -1, -1):
            stride[:, i] = stride[:, i + 1] * count[:, i + 1]
        total = stride[:, 0] * count[:, 0]
        digits = (j[None, :, None] // stride[:, None, :]) % count[:, None, :]  # [B, J, n_p]
        sample = total > J
        if sample.any():
            u = self.rng.random((int(sample.sum()), J, n_p))
            digits[sample] = np.floor(u * count[sample][:, None, :]).astype(np.int64)
        valid = sample[:, None] | (j[None] < total[:, None])  # [B, J]
        moves = np.take_along_axis(np.broadcast_to(ordered[:, None], (B, J, n_p, 4)), digits[..., None],
                                   -1)[..., 0]  # [B, J, n_p]

        # newly revealed strips, minus the cells within Chebyshev 1 of any perception agent
        near = np.zeros((B, N, N), dtype=bool)
        mark_windows(near, p_pos, 1)
        cells = p_pos[:, :, None, None, :] + self.strip  # [B, n_p, 4, W, 2]
        ok = in_bounds(cells, N)
        flat = np.where(ok, np.clip(cells[..., 1], 0, N - 1) * N + np.clip(cells[..., 0], 0, N - 1), N * N)
        bidx = np.arange(B)[:, None, None, None]
        ok &= ~near.reshape(B, N * N)[bidx, np.minimum(flat, N * N - 1)]
        flat = np.where(ok, flat, N * N)
        chosen = np.take_along_axis(flat[:, None], moves[..., None, None], 3)[:, :, :, 0]  # [B, J, n_p, W]
        # union over agents: sort each joint candidate's cells and count every cell once
        chosen = np.sort(chosen.reshape(B, J, -1), axis=-1)
        first = np.ones(chosen.shape, dtype=bool)
        first[..., 1:] = chosen[..., 1:] != chosen[..., :-1]
        hf = np.concatenate([h.reshape(B, N * N), np.zeros((B, 1))], axis=1)  # slot N*N: no cell
        gained = np.take_along_axis(hf, chosen.reshape(B, -1), 1).reshape(chosen.shape)
        score = np.where(first, gained, 0.0).sum(-1)

        # tie-breaker sum_i sum_c H[c] / (10 + d(end_i, c')); the original swaps x and y of c
        src = h.transpose(0, 2, 1) if self.variant == "original" else h
        pull = src.reshape(B, N * N) @ self.kernel  # [B, N*N] indexed by end cell
        end = p_pos[:, None, :, :] + CARDINALS[moves]  # [B, J, n_p, 2]
        end_flat = end[..., 1] * N + end[..., 0]
        tie = np.take_along_axis(pull[:, None, :], end_flat.reshape(B, 1, -1), 2).reshape(B, J, n_p).sum(-1)
        score = np.where(valid, score + 1e-6 * tie, -np.inf)
        best = score.argmax(-1)
        return moves[np.arange(B), best]

    # ----------------------------------------------------------------------------------------- action
    def action_targets(self, p_pos: np.ndarray, a_pos: np.ndarray, known: np.ndarray) -> np.ndarray:
        B, n_a = a_pos.shape[:2]
        # default target: the nearest perception agent (first in index order on ties)
        d = manhattan(a_pos[:, :, None, :], p_pos[:, None, :, :])
        target = np.take_along_axis(p_pos, d.argmin(-1)[..., None].repeat(2, -1), 1)
        for b in np.flatnonzero(known.any(axis=(1, 2))):
            fy, fx = np.nonzero(known[b])  # row-major, as the original's list of known fires
            fires = np.stack([fx, fy], axis=-1)
            cost = manhattan(fires[:, None, :], a_pos[b][None, :, :])  # [n_fires, n_a]
            rows, cols = linear_sum_assignment(cost)
            target[b, cols] = fires[rows]
        return target

    def action_actions(self, a_pos: np.ndarray, target: np.ndarray, known: np.ndarray) -> np.ndarray:
        B, N = a_pos.shape[0], self.N
        n_a = self.n_action
        bi = np.arange(B)[:, None]
        on_fire = self.belief[bi, a_pos[..., 1], a_pos[..., 0]] == 1.0  # [B, n_a]
        same = (a_pos[:, :, None, :] == a_pos[:, None, :, :]).all(-1)
        first = ~np.tril(same, k=-1).any(-1)  # no lower-index action agent on the same cell
        douse = on_fire & first
        self.belief[np.broadcast_to(bi, douse.shape)[douse], a_pos[..., 1][douse], a_pos[..., 0][douse]] = 0.0

        occupied = np.zeros((B, N, N), dtype=bool)
        occupied[np.broadcast_to(bi, (B, n_a)), a_pos[..., 1], a_pos[..., 0]] = True
        free = known & ~occupied  # [B, N, N]
        act = direction_to(a_pos, target)
        ys, xs = np.divmod(np.arange(N * N), N)
        if self.variant == "original":
            # "nearby" = Chebyshev distance != 0, i.e. every free known fire
            has = free.any(axis=(1, 2))
            if has.any():
                best = nearest_cell(target[has], free[has])
                act[has] = direction_to(a_pos[has], best)
        else:
            for i in range(n_a):
                cheb = np.maximum(np.abs(xs - a_pos[:, i, 0:1]), np.abs(ys - a_pos[:, i, 1:2]))
                nearby = free.reshape(B, -1) & (cheb <= 1)
                close = (np.abs(xs - target[:, i, 0:1]) + np.abs(ys - target[:, i, 1:2])) <= 2
                by_target = free.reshape(B, -1) & close
                use_t = ~nearby.any(-1) & (manhattan(a_pos[:, i], target[:, i]) <= 2) & by_target.any(-1)
                pick = np.where(nearby.any(-1)[:, None], nearby, by_target)
                sel = nearby.any(-1) | use_t
                if sel.any():
                    best = nearest_cell(target[sel, i:i + 1], pick[sel].reshape(-1, N, N))[:, 0]
                    act[sel, i] = direction_to(a_pos[sel, i], best)
        return np.where(douse, ACT, act)

    def act(self, positions: dict[str, np.ndarray], vision: np.ndarray, reset: np.ndarray) -> dict:
        p_pos, a_pos = positions["perception"], positions["action"]
        B = p_pos.shape[0]
        if B != self.B:
            self.allocate(B)
            reset = np.ones(B, dtype=bool)
        self.reset(np.asarray(reset, dtype=bool))
        h, known = self.update_memory(p_pos, vision)
        p_act = self.perception_actions(p_pos, a_pos, h)
        target = self.action_targets(p_pos, a_pos, known)
        a_act = self.action_actions(a_pos, target, known)
        return {"perception": p_act, "action": a_act}
