"""Scripted players: synthetic participants for pipeline tests, scale tests and the game's pace.

Two players:

* :class:`FairPlayer` — a **fair** synthetic participant. It decides on a :class:`Screen`, which holds exactly
  what the game's screen shows a person (robot positions, the found fires, the shaded fields of view, the
  phase of the turn, the time, the score and the spread period from the side panel), plus what it remembers
  of earlier screens (where and when it last saw each cell). It never sees a hidden fire. Quadcopters search
  the cells that have gone unseen longest, most of all next to known fires (where the fire spreads), and
  spread out over the map; ground robots are assigned to the nearest found fires and put them out; with
  withComm each robot first sends a message about what it sees or does (Null when it would repeat its last
  message). ``noise`` is the probability that a key press is a random key instead (a slip).
* :func:`autopilot_keys` — a *peeking* player that flies to hidden fires: for smoke tests and screenshots,
  never a demonstrator.

:func:`simulate` plays one game through the game's own code (:class:`~.game.FireCommanderGame`) on a simulated
clock, one key every ``key_interval_s`` seconds, and writes an ordinary recording; :class:`AutopilotKeys`
feeds the same player to the interactive loop in real time (``mixture play --autopilot``).
"""

from __future__ import annotations

import random
from dataclasses import dataclass

import numpy as np

from mixture.errors import InputError

from .game import FireCommanderGame, ManualClock
from .messages import quadrant_of

MOVES = ("up", "right", "down", "left")
_STEP = {"up": (0, -1), "right": (1, 0), "down": (0, 1), "left": (-1, 0)}


# ============================================================================ what the screen shows
@dataclass(frozen=True)
class Screen:
    """What the game's screen shows at one moment, and nothing else.

    ``known`` are the found fires drawn on the map (in view or not), ``visible`` the shaded cells (some
    quadcopter's field of view); ``phase`` is ``"menu"`` or ``"move"`` (``menu_stage`` ``"option"`` /
    ``"quadrant"`` in the menu); ``t`` the game time and ``spread_period_s`` the period the panel shows.
    """

    N: int
    v: int
    phase: str
    menu_stage: str | None
    current: int
    groups: tuple[str, ...]
    positions: tuple[tuple[int, int], ...]
    known: frozenset[int]
    visible: frozenset[int]
    t: float
    score: float
    spread_period_s: float


def screen_of(game: FireCommanderGame) -> Screen:
    """The :class:`Screen` of a game: built from what the view draws (never from ``game.burning()``)."""
    return Screen(N=game.N, v=game.v, phase=game.phase,
                  menu_stage=game.menu.stage if game.phase == "menu" and game.menu is not None else None,
                  current=game.current, groups=tuple(a["group"] for a in game.agents),
                  positions=tuple(game.agent_cell(a) for a in range(game.A)), known=frozenset(game.known),
                  visible=frozenset(game.visible_cells()), t=game.elapsed(), score=game.score_value(),
                  spread_period_s=game.level.spread_period_s)


# ============================================================================ the fair player
def _toward(x: int, y: int, tx: int, ty: int) -> str:
    """The move toward ``(tx, ty)`` along the axis with the larger gap (``"enter"`` when there)."""
    dx, dy = tx - x, ty - y
    if dx == 0 and dy == 0:
        return "enter"
    if abs(dx) >= abs(dy):
        return "right" if dx > 0 else "left"
    return "down" if dy > 0 else "up"


class FairPlayer:
    """A synthetic participant that plays from the :class:`Screen` alone (see the module docstring).

    Args:
        noise: probability that a key press is a random key of the current stage instead of the chosen one.
        seed: seed of its own random stream (slips and ties).
        messages: send informative messages in withComm (else always option 8, Null).
        near_fire: how much more a cell next to a known fire (Chebyshev distance <= 2) is worth searching.
        never_seen_s: how stale a cell that was never seen counts, in seconds.
    """

    def __init__(self, noise: float = 0.0, seed: int = 0, *, messages: bool = True, near_fire: float = 4.0,
                 never_seen_s: float = 300.0):
        if not 0.0 <= noise <= 1.0:
            raise InputError(f"noise must be a probability in [0, 1]; got {noise!r}")
        self.noise = float(noise)
        self.rng = random.Random(seed)
        self.messages = messages
        self.near_fire = float(near_fire)
        self.never_seen_s = float(never_seen_s)
        self.last_seen: np.ndarray | None = None  # [N, N] game time each cell was last in view (-inf: never)
        self.targets: dict[int, tuple[int, int]] = {}  # each quadcopter's current search target
        self.quadrant: str | None = None  # the quadrant key of the message being chosen
        self.said: dict[int, tuple[str, str]] = {}  # each robot's last informative message (option, quadrant)

    # ------------------------------------------------------------------ memory
    def _remember(self, s: Screen) -> None:
        if self.last_seen is None or self.last_seen.shape[0] != s.N:
            self.last_seen = np.full((s.N, s.N), -np.inf)
        for c in s.visible:
            self.last_seen[c // s.N, c % s.N] = s.t

    # ------------------------------------------------------------------ decisions
    def key(self, s: Screen) -> str:
        """The next key to press on screen ``s`` (one key; a message takes one or two calls)."""
        self._remember(s)
        if s.phase == "menu":
            key = self._message_key(s)
            if self.noise and self.rng.random() < self.noise:
                digits = "12345678" if s.menu_stage == "option" else "1234"
                key = self.rng.choice(digits)
            return key
        if s.phase != "move":
            return "enter"
        key = self._move_key(s)
        if self.noise and self.rng.random() < self.noise:
            keys = list(MOVES) + ["enter"] + (["ctrl"] if s.groups[s.current] == "action" else [])
            key = self.rng.choice(keys)
        return key

    def _move_key(self, s: Screen) -> str:
        a = s.current
        x, y = s.positions[a]
        if s.groups[a] == "action":
            if y * s.N + x in s.known:
                return "ctrl"
            target = self._robot_target(s)
        else:
            target = self._search_target(s)
        return "enter" if target is None else _toward(x, y, *target)

    def _robot_target(self, s: Screen) -> tuple[int, int] | None:
        """Ground robots take the found fires nearest to them, one robot per fire where there are enough."""
        N = s.N
        robots = [a for a, g in enumerate(s.groups) if g == "action"]
        fires = sorted(s.known)
        if not fires:
            # nothing found yet: wait near the closest quadcopter (where fires will be found)
            x, y = s.positions[s.current]
            quads = [s.positions[a] for a, g in enumerate(s.groups) if g == "perception"]
            qx, qy = min(quads, key=lambda p: (abs(p[0] - x) + abs(p[1] - y), p))
            return None if abs(qx - x) + abs(qy - y) <= 1 else (qx, qy)
        pairs = sorted((abs(c % N - s.positions[r][0]) + abs(c // N - s.positions[r][1]), r, c)
                       for r in robots for c in fires)
        taken_r, taken_c, mine = set(), set(), None
        for _, r, c in pairs:
            if r in taken_r or c in taken_c:
                continue
            taken_r.add(r)
            taken_c.add(c)
            if r == s.current:
                mine = c
                break
        if mine is None:  # more robots than fires: help at the nearest one
            x, y = s.positions[s.current]
            mine = min(fires, key=lambda c: (abs(c % N - x) + abs(c // N - y), c))
        return mine % N, mine // N

    def _search_target(self, s: Screen) -> tuple[int, int] | None:
        """Where the current quadcopter goes: the position whose field of view covers the most staleness
        (cells unseen longest, more next to known fires), per step of the way, away from the other
        quadcopters' views and targets."""
        N, v, a = s.N, s.v, s.current
        stale = s.t - self.last_seen
        stale = np.where(np.isfinite(stale), np.minimum(stale, self.never_seen_s), self.never_seen_s)
        weight = stale.copy()
        if s.known:
            near = np.zeros((N, N), dtype=bool)
            for c in s.known:
                cx, cy = c % N, c // N
                near[max(0, cy - 2):cy + 3, max(0, cx - 2):cx + 3] = True
            weight = weight * np.where(near, 1.0 + self.near_fire, 1.0)
        for b, g in enumerate(s.groups):  # leave what the other quadcopters watch or head for to them
            if g != "perception" or b == a:
                continue
            for px, py in (s.positions[b], self.targets.get(b, s.positions[b])):
                weight[max(0, py - v):py + v + 1, max(0, px - v):px + v + 1] = 0.0
        # coverage of a field of view at every position (box sum through an integral image)
        pad = np.pad(weight, v)
        ii = np.pad(pad.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
        k = 2 * v + 1
        cover = ii[k:, k:] - ii[:-k, k:] - ii[k:, :-k] + ii[:-k, :-k]
        x, y = s.positions[a]
        ys, xs = np.mgrid[0:N, 0:N]
        dist = np.abs(xs - x) + np.abs(ys - y)
        value = cover / (1.0 + dist)
        if value.max() <= 0:
            self.targets.pop(a, None)
            return None
        best = np.unravel_index(int(np.argmax(value)), value.shape)
        target = (int(best[1]), int(best[0]))
        old = self.targets.get(a)
        if old is not None and old != (x, y) and value[old[1], old[0]] * 1.5 >= value[best]:
            target = old  # keep going unless the new target is clearly better (no dithering)
        self.targets[a] = target
        return target

    def _message_key(self, s: Screen) -> str:
        """withComm: option and quadrant keys of a message about what the robot sees or does."""
        if s.menu_stage == "quadrant":
            key, self.quadrant = self.quadrant or "1", None
            return key
        if not self.messages:
            return "8"
        N, v, a = s.N, s.v, s.current
        x, y = s.positions[a]
        if s.groups[a] == "perception":
            seen = [c for c in s.known if abs(c % N - x) <= v and abs(c // N - y) <= v]
            if seen:
                c = min(seen, key=lambda c: (abs(c % N - x) + abs(c // N - y), c))
                option, q = "1", quadrant_of(c % N, c // N, N)  # I see fire in quadrant q
            else:
                option, q = "2", quadrant_of(x, y, N)  # no fire in quadrant q: searched
        else:
            if y * N + x in s.known:
                option, q = "4", quadrant_of(x, y, N)  # I put out a fire in quadrant q
            elif s.known:
                tx, ty = self._robot_target(s)
                option, q = "3", quadrant_of(tx, ty, N)  # I am heading to quadrant q
            else:
                return "8"
        if self.said.get(a) == (option, str(q)):
            return "8"  # nothing new to say: Null (one key instead of two)
        self.said[a] = (option, str(q))
        self.quadrant = str(q)
        return option


# ============================================================================ playing a whole game
def simulate(level: str = "easy", condition: str = "nocomm", *, key_interval_s: float = 0.6,
             noise: float = 0.0, seed: int | None = None, player_seed: int = 0, participant: str = "sim",
             out_dir=None,
             spread_period_s: float | None = None, max_time_s: float = 3600.0,
             player: FairPlayer | None = None) -> FireCommanderGame:
    """Play one game with a :class:`FairPlayer` through the game's code on a simulated clock.

    One key every ``key_interval_s`` seconds of game time (the fire spreads meanwhile, as for a person);
    the player looks at the screen just before each press. The recording (with ``out_dir``) is an ordinary
    one whose header also says who played (``"player"``). A game still running after ``max_time_s`` is quit.
    Returns the finished game (``outcome``, ``final_score``, ``elapsed()``, ``rounds_played``, ``path``).
    """
    if not key_interval_s > 0:
        raise InputError(f"key_interval_s must be > 0 seconds; got {key_interval_s!r}")
    player = player or FairPlayer(noise, player_seed)
    clock = ManualClock()
    info = {"kind": "autopilot", "policy": "fair", "key_interval_s": float(key_interval_s),
            "noise": player.noise, "seed": int(player_seed)}
    game = FireCommanderGame(level, condition, seed=seed, participant=participant, out_dir=out_dir,
                             clock=clock, spread_period_s=spread_period_s, instructions=False, player=info)
    try:
        while game.playing:
            clock.advance(key_interval_s)
            game.update()
            if not game.playing:
                break
            if game.elapsed() > max_time_s:
                game.quit()
                break
            game.handle_key(player.key(screen_of(game)))
    finally:
        game.close()
    return game


class AutopilotKeys:
    """Feeds a :class:`FairPlayer` to the interactive loop (:func:`~.game.run`): one key every
    ``key_interval_s`` seconds of the game's clock, decided on the screen of that moment."""

    def __init__(self, game: FireCommanderGame, player: FairPlayer, key_interval_s: float = 0.6):
        if not key_interval_s > 0:
            raise InputError(f"key_interval_s must be > 0 seconds; got {key_interval_s!r}")
        self.game, self.player, self.interval = game, player, float(key_interval_s)
        self.next_at: float | None = None

    def next(self) -> list[str]:
        g = self.game
        if g.phase == "instructions":
            return ["enter"]
        now = g.clock()
        if g.phase == "over":  # leave the end screen after a few key intervals
            if self.next_at is None or now >= self.next_at + 4 * self.interval:
                return ["enter"]
            return []
        if not g.playing:
            return []
        if self.next_at is None:
            self.next_at = now + self.interval
        if now < self.next_at:
            return []
        self.next_at += self.interval
        return [self.player.key(screen_of(g))]


def participant_ids(n: int, prefix: str = "sim") -> list[str]:
    """``sim01``, ``sim02``, … (as many digits as ``n`` needs, at least two)."""
    width = max(2, len(str(n)))
    return [f"{prefix}{i + 1:0{width}d}" for i in range(n)]


# ============================================================================ the peeking player
def _nearest(x, y, cells, n):
    if not cells:
        return None
    c = min(cells, key=lambda c: (abs(c % n - x) + abs(c // n - y), c))
    return c % n, c // n


def autopilot_keys(game: FireCommanderGame, message: str = "8") -> list[str]:
    """Keys for the current turn of a player that **peeks at hidden fires** (tests and screenshots only).

    Quadcopters fly to the nearest fire not yet found, ground robots drive to the nearest found fire and put
    it out; with withComm the ``message`` keys come first (e.g. ``"8"`` or ``"31"``).
    """
    keys = list(message) if game.phase == "menu" else []
    a = game.current
    x, y = game.agent_cell(a)
    n = game.N
    if game.agents[a]["group"] == "perception":
        target = _nearest(x, y, game.burning() - game.known, n)
        keys.append("enter" if target is None else _toward_peek(x, y, *target))
    else:
        if y * n + x in game.known:
            keys.append("ctrl")
        else:
            target = _nearest(x, y, game.known, n)
            keys.append("enter" if target is None else _toward_peek(x, y, *target))
    return keys


def _toward_peek(x, y, tx, ty) -> str:
    """The peeking player's move: x first, then y (as it always moved; tests depend on its key sequences)."""
    if tx > x:
        return "right"
    if tx < x:
        return "left"
    if ty > y:
        return "down"
    if ty < y:
        return "up"
    return "enter"

