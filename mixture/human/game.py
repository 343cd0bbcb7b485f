"""The FireCommander game of the user study (Section 3): a person plays the robot team, turn by turn.

:class:`FireCommanderGame` is the game itself, free of pygame: an env of the level's ``fc-human-*`` preset
(no in-step spread), a wall-clock fire spread driven by an injectable clock, the score of Section 3.5, the
withComm message menu and the recording. It takes key *names* (``"up"``, ``"down"``, ``"left"``,
``"right"``, ``"enter"``, ``"ctrl"``, ``"escape"``, ``"1"``..``"9"``, anything else) and times from its
clock, so a scripted key sequence with a :class:`ManualClock` plays a deterministic game.

:class:`GameView` draws it with pygame (imported lazily: the ``ui`` extra) and :func:`run` is the
interactive loop (``mixture play``).

Turns rotate through the team in env order (quadcopters, then ground robots). A turn applies one env
step in which the current robot takes its action and every other robot stays (no collisions in the env, so
a round of turns ends in the state one env step with all the round's actions would give, the wall-clock
spreads aside). The fire spreads every ``level.spread_period_s`` seconds with ``env.spread()``, whatever the
player is doing (also in the menu).
"""

from __future__ import annotations

import datetime as _dt
import os
import time
from pathlib import Path

from . import messages as msgs
from ._state import (
    EXTINGUISH,
    STAY,
    agent_table,
    burning_cells,
    make_game_env,
    snapshot,
    spread_fire,
    step_one,
)
from .levels import Level, get_level
from .recording import FORMAT, FORMAT_VERSION, RecordingWriter, recording_name
from .score import Score

CONDITIONS = ("nocomm", "withcomm")
MOVE_KEYS = {"up": 0, "right": 1, "down": 2, "left": 3}
ACTION_NAMES = {0: "up", 1: "right", 2: "down", 3: "left", 4: "stay", 5: "extinguish"}


class ManualClock:
    """A clock for tests and scripted games: returns ``t``; :meth:`advance` moves it on."""

    def __init__(self, t: float = 0.0):
        self.t = float(t)

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> float:
        self.t += float(dt)
        return self.t


def _now_iso() -> str:
    return _dt.datetime.now().astimezone().isoformat(timespec="seconds")


def new_seed() -> int:
    return int.from_bytes(os.urandom(4), "little") & 0x7FFFFFFF


class FireCommanderGame:
    """One round of the game.

    Args:
        level: ``"practice"``, ``"easy"``, ``"moderate"``, ``"hard"`` or a :class:`~.levels.Level`.
        condition: ``"nocomm"`` (environment actions only) or ``"withcomm"`` (a message before each move).
        seed: env seed (initial placement and the fire's random walk); random when ``None``.
        participant: participant id written to the recording.
        out_dir: directory of the recording (none is written when ``None``).
        clock: a callable returning seconds (default ``time.monotonic``); every method taking ``now``
            defaults to ``clock()``.
        spread_period_s: override the level's spread period (seconds between fire spreads).
        instructions: start on the instructions screen (a key starts the round); else start at once.

    Phases: ``"instructions"`` → (``"menu"`` →) ``"move"`` per turn → ``"over"``; :attr:`closed` becomes
    True when the player leaves the end screen (or quits).
    """

    def __init__(self, level: str | Level = "easy", condition: str = "nocomm", *, seed: int | None = None,
                 participant: str = "anon", out_dir: str | os.PathLike | None = None, clock=time.monotonic,
                 spread_period_s: float | None = None, instructions: bool = True):
        if condition not in CONDITIONS:
            raise ValueError(f"unknown condition {condition!r}; allowed: {', '.join(CONDITIONS)}")
        self.level = get_level(level).with_period(spread_period_s)
        self.condition = condition
        self.with_comm = condition == "withcomm"
        self.seed = new_seed() if seed is None else int(seed)
        self.participant = str(participant)
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.clock = clock
        self.env = make_game_env(self.level.preset, self.seed)
        self.env.reset()
        self.N, self.v = self.env.N, self.env.v
        self.agents = agent_table(self.env)
        self.A = len(self.agents)
        self.known: set[int] = set()
        self.phase = "instructions"
        self.closed = False
        self.current = 0
        self.turn = 0
        self.t0: float | None = None
        self.score: Score | None = None
        self.n_spreads = 0
        self.next_tick = float("inf")
        self.outcome: str | None = None
        self.t_end: float | None = None
        self.final_score: float | None = None
        self.menu: msgs.MessageMenu | None = None
        self.message: int | None = None
        self.last_messages = [msgs.NULL_MESSAGE] * self.A
        self.t_prompt = 0.0
        self.t_message: float | None = None
        self.hint = ""
        self.writer: RecordingWriter | None = None
        self.path: Path | None = None
        self.history: list[dict] = []  # the turn records, as written
        if not instructions:
            self.start()

    # ------------------------------------------------------------------ time and state
    def _now(self, now):
        return self.clock() if now is None else float(now)

    def elapsed(self, now: float | None = None) -> float:
        if self.t0 is None:
            return 0.0
        end = self.t_end if self.t_end is not None else self._now(now)
        return max(0.0, end - self.t0)

    def score_value(self, now: float | None = None) -> float:
        if self.score is None:
            return self.score_start
        if self.final_score is not None:
            return self.final_score
        return self.score.value(self._now(now))

    score_start = 100.0

    @property
    def playing(self) -> bool:
        return self.phase in ("menu", "move")

    @property
    def round(self) -> int:
        return self.turn // self.A

    @property
    def current_agent(self) -> dict:
        return self.agents[self.current]

    def burning(self) -> set[int]:
        return set(burning_cells(self.env))

    def visible_cells(self) -> set[int]:
        """Cells inside some quadcopter's field of view."""
        N, v = self.N, self.v
        s, e = self.env.slices["perception"]
        out = set()
        for a in range(s, e):
            ax, ay = int(self.env.x[0, a]), int(self.env.y[0, a])
            for y in range(max(0, ay - v), min(N, ay + v + 1)):
                for x in range(max(0, ax - v), min(N, ax + v + 1)):
                    out.add(y * N + x)
        return out

    def agent_cell(self, agent: int) -> tuple[int, int]:
        return int(self.env.x[0, agent]), int(self.env.y[0, agent])

    def partial_view(self, agent: int) -> dict:
        """What robot ``agent`` itself observes (the env's observation, decoded for drawing).

        Quadcopters: ``{"pos": (x, y), "crop": [[set of "quadcopter"/"robot"/"fire"/"outside"]]}`` of its
        ``(2v+1)^2`` field of view; ground robots: ``{"pos": (x, y), "crop": None}`` (no sensors).
        """
        x, y = self.agent_cell(agent)
        if self.agents[agent]["group"] != "perception":
            return {"pos": (x, y), "crop": None}
        N, v = self.N, self.v
        burning = self.burning()
        cells = {}
        for b in range(self.A):
            cells.setdefault(self.agent_cell(b), set()).add(
                "quadcopter" if self.agents[b]["group"] == "perception" else "robot")
        crop = []
        for dy in range(-v, v + 1):
            row = []
            for dx in range(-v, v + 1):
                cx, cy = x + dx, y + dy
                if not (0 <= cx < N and 0 <= cy < N):
                    row.append({"outside"})
                    continue
                here = set(cells.get((cx, cy), ()))
                if cy * N + cx in burning:
                    here.add("fire")
                row.append(here)
            crop.append(row)
        return {"pos": (x, y), "crop": crop}

    def _state(self) -> dict:
        return snapshot(self.env, self.known)

    def _reveal(self, now: float) -> int:
        """Mark the burning cells in view as found (score +0.2 each new one); forget put-out cells."""
        burning = self.burning()
        self.known &= burning
        new = (burning & self.visible_cells()) - self.known
        self.known |= new
        self.score.found(now, len(new))
        return len(new)

    def _write(self, record: dict) -> None:
        if self.writer is not None:
            self.writer.write(record)

    # ------------------------------------------------------------------ lifecycle
    def start(self, now: float | None = None) -> None:
        """Leave the instructions: the clock starts, the recording opens with its header."""
        if self.phase != "instructions":
            return
        now = self._now(now)
        self.t0 = now
        self.score = Score(rate=self.level.rate, t0=now)
        self.next_tick = now + self.level.spread_period_s
        found = self._reveal(now)
        started = _now_iso()
        if self.out_dir is not None:
            stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S-%f")
            name = recording_name(self.participant, self.level.name, self.condition, self.seed, stamp)
            self.writer = RecordingWriter(self.out_dir / name)
            self.path = self.writer.path
        cfg = self.env.config
        self._write({
            "type": "header", "format": FORMAT, "format_version": FORMAT_VERSION,
            "package_version": _package_version(), "participant": self.participant,
            "level": self.level.name, "condition": self.condition, "seed": self.seed,
            "preset": self.level.preset, "map_size": cfg.map_size, "vision": cfg.vision,
            "teams": dict(cfg.teams), "n_fires": cfg.n_targets, "spread_period_s": self.level.spread_period_s,
            "score_rate": self.level.rate, "agents": self.agents, "started_at": started,
            "clock": getattr(self.clock, "__name__", type(self.clock).__name__),
            "initial_found": found, "initial_score": self.score.value(now), "initial_state": self._state(),
        })
        self._prompt(now)

    def _prompt(self, now: float) -> None:
        self.t_prompt = now - self.t0
        self.t_message = None
        self.message = None
        if self.with_comm:
            self.menu = msgs.MessageMenu()
            self.phase = "menu"
        else:
            self.phase = "move"

    def _end(self, outcome: str, now: float) -> None:
        self.outcome = outcome
        self.t_end = now
        self.final_score = self.score.value(now)
        self.phase = "over"
        self._write({
            "type": "end", "outcome": outcome, "t_end": now - self.t0, "final_score": self.final_score,
            "n_turns": self.turn, "n_rounds": self.round, "n_spreads": self.n_spreads,
            "score_terms": self.score.as_dict(now), "ended_at": _now_iso(), "final_state": self._state(),
        })
        if self.writer is not None:
            self.writer.close()

    def quit(self, now: float | None = None) -> None:
        """Leave the game (Esc / window closed): recorded as outcome ``quit`` if the round had started."""
        now = self._now(now)
        if self.playing:
            self.update(now)
        if self.playing:
            self._end("quit", now)
        self.closed = True

    def close(self) -> None:
        """Release the recording file (what was written stays; no end record is added)."""
        if self.writer is not None:
            self.writer.close()

    # ------------------------------------------------------------------ clock
    def update(self, now: float | None = None) -> None:
        """Advance the wall clock to ``now``: every due fire spread in order, then the loss test."""
        if not self.playing:
            return
        now = self._now(now)
        while self.next_tick <= now:
            tau = self.next_tick
            if self.score.lost(tau):
                self._end("loss", tau)
                return
            spread_fire(self.env)
            self.n_spreads += 1
            self._reveal(tau)
            n = len(self.burning())
            self.score.spread_tick(tau, n)
            self._write({"type": "spread", "t": tau - self.t0, "n_spreads": self.n_spreads,
                         "n_burning": n, "burning": burning_cells(self.env),
                         "known": sorted(self.known), "score": self.score.value(tau)})
            self.next_tick = tau + self.level.spread_period_s
            if self.score.lost(tau):
                self._end("loss", tau)
                return
        if self.score.lost(now):
            self._end("loss", now)

    # ------------------------------------------------------------------ keys
    def handle_key(self, key: str, now: float | None = None) -> None:
        """Process one key press (a key name, see the module docstring) at time ``now``."""
        now = self._now(now)
        if self.phase == "instructions":
            if key == "escape":
                self.closed = True
            else:
                self.start(now)
            return
        if self.phase == "over":
            if key in ("enter", "escape", "space"):
                self.closed = True
            return
        self.update(now)
        if not self.playing:
            return
        if key == "escape":
            self.quit(now)
            return
        if self.phase == "menu":
            chosen = self.menu.press(key)
            if chosen is not None:
                self.message = chosen
                self.t_message = now - self.t0
                self.phase = "move"
                self.hint = f"message: {msgs.message_text(chosen)}"
            return
        agent = self.current_agent
        x, y = self.agent_cell(self.current)
        if key in MOVE_KEYS:
            action = MOVE_KEYS[key]
            nx, ny = x + (action == 1) - (action == 3), y + (action == 2) - (action == 0)
            if not (0 <= nx < self.N and 0 <= ny < self.N):
                self.hint = "That move would leave the map."
                return
        elif key == "enter":
            action = STAY
        elif key == "ctrl":
            if agent["group"] != "action":
                self.hint = "Only ground robots can put out fires."
                return
            if y * self.N + x not in self.known:
                self.hint = "Ctrl puts out a fire only on a found firespot."
                return
            action = EXTINGUISH
        else:
            self.hint = "Arrow keys move, Enter stays, Ctrl puts out a fire."
            return
        self._turn(action, key, now)

    def _turn(self, action: int, key: str, now: float) -> None:
        agent = self.current
        before = self.burning()
        step_one(self.env, agent, action)
        killed = len(before - self.burning())
        if action == EXTINGUISH:
            self.score.extinguisher(now)
            self.score.killed(now, killed)
        found = self._reveal(now)
        record = {
            "type": "turn", "turn": self.turn, "round": self.round, "agent": agent,
            "group": self.agents[agent]["group"], "action": int(action), "key": key,
            "t_prompt": self.t_prompt, "t_action": now - self.t0, "n_spreads": self.n_spreads,
            "events": {"found": found, "killed": killed, "extinguisher": int(action == EXTINGUISH)},
            "score": self.score.value(now), "state": self._state(),
        }
        if self.with_comm:
            record.update(message=int(self.message), message_keys=list(self.menu.keys),
                          t_message=self.t_message)
            self.last_messages[agent] = int(self.message)
        self._write(record)
        self.history.append(record)
        self.hint = f"{self.agents[agent]['name']}: {ACTION_NAMES[action]}"
        self.turn += 1
        self.current = self.turn % self.A
        if not self.burning():
            self._end("win", now)
        elif self.score.lost(now):
            self._end("loss", now)
        else:
            self._prompt(now)


def _package_version() -> str:
    import mixture

    return getattr(mixture, "__version__", "unknown")


# ====================================================================================== drawing (pygame)
def require_pygame():
    """Import pygame (the ``ui`` extra) or fail with a clear message."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError:
        raise ImportError("the FireCommander game needs pygame: pip install 'mixture[ui]' (or pip install "
                          "pygame)") from None
    return pygame


INSTRUCTIONS = [
    "FireCommander",
    "",
    "Use a group of Quadcopter robots (the Perception agents) and a group of Ground robots (the Action "
    "agents) to put out a propagating wildfire as fast and as efficiently as possible.",
    "- Fire is initially hidden from you. Search around to find the firespots.",
    "- Only Quadcopters can see the fire, within the blue shaded area around them.",
    "- Only Ground robots can put out a firespot, by standing on top of it; they see nothing themselves.",
    "- A firespot keeps propagating in the background on wall-clock time, unless you put it out.",
    "- When you find a fire its location stays known, but if it spreads you will not see the new "
    "cells unless a Quadcopter is watching that area.",
    "- Your score starts at 100 and falls with time; -0.2 per existing firespot (at every spread), +0.2 per "
    "found firespot, +0.5 per firespot put out, -0.1 per use of the extinguisher.",
    "- Once all firespots are out the game ends. If your score drops below 50 the game ends automatically.",
    "",
    "Controls: the current robot has a downward arrow on top; after its move the arrow passes to the next "
    "robot. Arrow keys move it, Enter makes it stay, left or right Ctrl puts out a fire.",
]
INSTRUCTIONS_COMM = [
    "withComm: before each move a message menu pops up. Choose a message for the current robot with the "
    "number keys (options 1-6 then ask for a quadrant 1-4). Any other key selects 8 (Null). Choose the "
    "message based on what the robot sees (shown beside the menu). The fire keeps spreading meanwhile.",
]

COLORS = {
    "bg": (238, 235, 226), "field": (206, 224, 178), "line": (170, 186, 150), "fov": (70, 130, 230),
    "fire": (232, 72, 28), "fire_core": (255, 200, 40), "fire_old": (176, 70, 40), "hidden": (255, 160, 160),
    "quad": (40, 96, 200), "robot": (128, 80, 40), "arrow": (250, 210, 20), "text": (30, 30, 30),
    "muted": (110, 110, 110), "panel": (250, 248, 242), "bad": (200, 40, 30), "good": (30, 140, 60),
    "outside": (90, 90, 90), "quadrant": (120, 140, 100),
}


class GameView:
    """Draws a :class:`FireCommanderGame` on a pygame surface (the display, or an off-screen one).

    ``reveal_all`` also draws hidden fires (the replay's "truth" view).
    """

    PANEL_W = 420
    MARGIN = 16
    TOP = 40

    def __init__(self, game: FireCommanderGame, *, display: bool = True, reveal_all: bool = False,
                 caption: str = "FireCommander"):
        self.pg = pg = require_pygame()
        pg.display.init()  # no audio: the game is silent
        pg.font.init()
        self.game = game
        self.reveal_all = reveal_all
        N = game.N
        self.cs = max(28, min(72, 600 // N))
        self.grid_w = N * self.cs
        self.width = self.MARGIN * 2 + self.grid_w + 24 + self.PANEL_W
        self.height = max(self.TOP + self.grid_w + self.MARGIN + 24, 660)
        if display:
            self.surface = pg.display.set_mode((self.width, self.height))
            pg.display.set_caption(caption)
        else:
            self.surface = pg.Surface((self.width, self.height))
        self.fonts = {k: pg.font.Font(None, s) for k, s in
                      {"small": 20, "body": 24, "label": 22, "big": 56, "title": 36, "head": 28}.items()}

    # -------------------------------------------------------------- events
    def poll(self) -> list[str]:
        """Key names of the pending pygame events (``"quit"`` for a closed window)."""
        pg = self.pg
        out = []
        for ev in pg.event.get():
            if ev.type == pg.QUIT:
                out.append("quit")
            elif ev.type == pg.KEYDOWN:
                out.append(key_name(pg, ev.key))
        return out

    # -------------------------------------------------------------- drawing helpers
    def _text(self, text, pos, font="body", color=None, center=False):
        img = self.fonts[font].render(str(text), True, color or COLORS["text"])
        rect = img.get_rect()
        if center:
            rect.center = pos
        else:
            rect.topleft = pos
        self.surface.blit(img, rect)
        return rect

    def _wrapped(self, text, x, y, width, font="body", color=None, gap=3):
        f = self.fonts[font]
        words = text.split(" ")
        line = ""
        for w in words:
            trial = (line + " " + w).strip()
            if f.size(trial)[0] > width and line:
                self._text(line, (x, y), font, color)
                y += f.get_linesize() + gap
                line = w
            else:
                line = trial
        if line:
            self._text(line, (x, y), font, color)
            y += f.get_linesize() + gap
        return y

    def cell_rect(self, x, y):
        return self.pg.Rect(self.MARGIN + x * self.cs, self.TOP + y * self.cs, self.cs, self.cs)

    def _fire(self, rect, color, core=True):
        pg, s = self.pg, self.surface
        cx, w, h = rect.centerx, rect.width, rect.height
        pts = [(cx, rect.top + h * 0.12), (rect.left + w * 0.80, rect.top + h * 0.55),
               (rect.left + w * 0.70, rect.bottom - h * 0.12), (rect.left + w * 0.30, rect.bottom - h * 0.12),
               (rect.left + w * 0.20, rect.top + h * 0.55)]
        pg.draw.polygon(s, color, pts)
        if core:
            pg.draw.circle(s, COLORS["fire_core"], (cx, int(rect.top + h * 0.65)), max(2, int(w * 0.14)))

    def _quadcopter(self, center, size, label):
        pg, s = self.pg, self.surface
        cx, cy = center
        r = size // 2
        for dx, dy in ((-1, -1), (1, -1), (-1, 1), (1, 1)):
            end = (cx + dx * r * 0.75, cy + dy * r * 0.75)
            pg.draw.line(s, COLORS["quad"], (cx, cy), end, max(2, size // 12))
            pg.draw.circle(s, COLORS["quad"], (int(end[0]), int(end[1])), max(3, int(r * 0.35)), 2)
        pg.draw.circle(s, COLORS["quad"], (cx, cy), max(4, int(r * 0.45)))
        self._text(label, (cx, cy), "small" if size < 40 else "label", (255, 255, 255), center=True)

    def _robot(self, center, size, label):
        pg, s = self.pg, self.surface
        cx, cy = center
        w, h = int(size * 0.8), int(size * 0.55)
        body = pg.Rect(0, 0, w, h)
        body.center = (cx, cy)
        for wx in (body.left + w * 0.22, body.right - w * 0.22):
            pg.draw.circle(s, (40, 40, 40), (int(wx), body.bottom), max(3, size // 9))
        pg.draw.rect(s, COLORS["robot"], body, border_radius=max(2, size // 10))
        self._text(label, (cx, cy), "small" if size < 40 else "label", (255, 255, 255), center=True)

    def _arrow(self, rect):
        pg = self.pg
        w = rect.width
        tip = (rect.centerx, rect.top + 2)
        pts = [(tip[0] - w * 0.25, tip[1] - w * 0.42), (tip[0] + w * 0.25, tip[1] - w * 0.42), tip]
        pg.draw.polygon(self.surface, COLORS["arrow"], pts)
        pg.draw.polygon(self.surface, (60, 50, 0), pts, 2)

    # -------------------------------------------------------------- the map
    def draw_map(self):
        pg, s, g, N, cs = self.pg, self.surface, self.game, self.game.N, self.cs
        field = pg.Rect(self.MARGIN, self.TOP, self.grid_w, self.grid_w)
        pg.draw.rect(s, COLORS["field"], field)
        # Fields of view (shaded blue; overlaps darker).
        shade = pg.Surface((cs, cs), pg.SRCALPHA)
        shade.fill((*COLORS["fov"], 60))
        v = g.v
        for a in range(g.A):
            if g.agents[a]["group"] != "perception":
                continue
            ax, ay = g.agent_cell(a)
            for y in range(max(0, ay - v), min(N, ay + v + 1)):
                for x in range(max(0, ax - v), min(N, ax + v + 1)):
                    s.blit(shade, self.cell_rect(x, y))
        for i in range(N + 1):
            pg.draw.line(s, COLORS["line"], (self.MARGIN + i * cs, self.TOP),
                         (self.MARGIN + i * cs, self.TOP + self.grid_w))
            pg.draw.line(s, COLORS["line"], (self.MARGIN, self.TOP + i * cs),
                         (self.MARGIN + self.grid_w, self.TOP + i * cs))
        # Quadrants (the message menu refers to them).
        mid = self.grid_w // 2
        for k in range(0, self.grid_w, 10):
            pg.draw.line(s, COLORS["quadrant"], (self.MARGIN + mid, self.TOP + k),
                         (self.MARGIN + mid, self.TOP + min(k + 5, self.grid_w)), 2)
            pg.draw.line(s, COLORS["quadrant"], (self.MARGIN + k, self.TOP + mid),
                         (self.MARGIN + min(k + 5, self.grid_w), self.TOP + mid), 2)
        for q, (qx, qy) in {1: (0, 0), 2: (1, 0), 3: (0, 1), 4: (1, 1)}.items():
            self._text(f"Q{q}", (self.MARGIN + qx * mid + 4, self.TOP + qy * mid + 3), "small",
                       COLORS["quadrant"])
        # Fires: found ones (bright in view, darker out of view); hidden ones only in the truth view.
        visible = g.visible_cells()
        burning = g.burning()
        for c in sorted(burning | g.known):
            x, y = c % N, c // N
            r = self.cell_rect(x, y).inflate(-cs * 0.2, -cs * 0.2)
            if c in g.known:
                self._fire(r, COLORS["fire"] if c in visible else COLORS["fire_old"], core=c in visible)
            elif self.reveal_all:
                self._fire(r, COLORS["hidden"], core=False)
        # Robots (several in one cell share it).
        by_cell: dict[tuple, list[int]] = {}
        for a in range(g.A):
            by_cell.setdefault(g.agent_cell(a), []).append(a)
        for (x, y), group in by_cell.items():
            rect = self.cell_rect(x, y)
            k = len(group)
            size = cs if k == 1 else cs // 2
            for i, a in enumerate(group):
                if k == 1:
                    center = rect.center
                else:
                    center = (rect.left + (i % 2) * size + size // 2,
                              rect.top + ((i // 2) % 2) * size + size // 2)
                info = g.agents[a]
                label = ("Q" if info["group"] == "perception" else "R") + str(info["index"] + 1)
                if info["group"] == "perception":
                    self._quadcopter(center, int(size * 0.9), label)
                else:
                    self._robot(center, int(size * 0.9), label)
        if g.playing:
            x, y = g.agent_cell(g.current)
            self._arrow(self.cell_rect(x, y))
        pg.draw.rect(s, (60, 70, 50), field, 2)

    # -------------------------------------------------------------- panel
    def draw_panel(self, now):
        g, pg = self.game, self.pg
        x0 = self.MARGIN + self.grid_w + 24
        w = self.PANEL_W
        pg.draw.rect(self.surface, COLORS["panel"], pg.Rect(x0 - 8, 8, w, self.height - 16), border_radius=8)
        y = 16
        self._text("FireCommander", (x0, y), "title")
        y += 36
        cond = "withComm" if g.with_comm else "noComm"
        self._text(f"Level: {g.level.name.capitalize()}    Condition: {cond}", (x0, y), "body",
                   COLORS["muted"])
        y += 30
        score = g.score_value(now)
        color = COLORS["bad"] if score < 60 else COLORS["text"]
        self._text(f"Score {score:6.1f}", (x0, y), "big", color)
        y += 50
        rounds = -(-g.turn // g.A) if g.phase == "over" else g.round + 1
        self._text(f"time {g.elapsed(now):5.1f} s   round {rounds}   fire spreads every "
                   f"{g.level.spread_period_s:g} s", (x0, y), "small", COLORS["muted"])
        y += 26
        if g.phase == "menu":
            self.draw_menu(x0, y, w - 16)
            return
        if g.playing:
            self._text(f"Turn: {g.current_agent['name']}", (x0, y), "head")
            y += 30
        if g.hint:
            y = self._wrapped(g.hint, x0, y, w - 16, "small", COLORS["muted"])
        y += 10
        lines = ["Arrow keys: move the current robot", "Enter: stay", "Left/Right Ctrl: put out a fire",
                 "(ground robot on a found firespot)", "Esc: quit"]
        for line in lines:
            self._text(line, (x0, y), "small")
            y += 20
        y += 12
        self._legend(x0, y)
        if g.with_comm and g.last_messages and g.turn:
            y += 120
            self._text("Last messages:", (x0, y), "small", COLORS["muted"])
            y += 20
            for a in range(g.A):
                m = g.last_messages[a]
                if m != msgs.NULL_MESSAGE:
                    y = self._wrapped(f"{g.agents[a]['name']}: {msgs.message_text(m)}", x0, y, w - 16,
                                      "small")

    def _legend(self, x0, y):
        cs = 26
        self._quadcopter((x0 + cs // 2, y + cs // 2), cs, "")
        self._text("Quadcopter (perception): sees its shaded area", (x0 + cs + 8, y + 5), "small")
        y += cs + 4
        self._robot((x0 + cs // 2, y + cs // 2), cs, "")
        self._text("Ground robot (action): puts out fires", (x0 + cs + 8, y + 5), "small")
        y += cs + 4
        self._fire(self.pg.Rect(x0, y, cs, cs), COLORS["fire"])
        self._text("fire in view", (x0 + cs + 8, y + 5), "small")
        self._fire(self.pg.Rect(x0 + 140, y, cs, cs), COLORS["fire_old"], core=False)
        self._text("found, out of view", (x0 + 140 + cs + 8, y + 5), "small")

    def draw_menu(self, x0, y, w):
        g = self.game
        name = g.current_agent["name"]
        if g.menu.stage == "option":
            self._text(f"Message from {name}:", (x0, y), "head")
            y += 28
            for opt in msgs.MENU:
                text = opt.text.replace("{q}", "_")
                y = self._wrapped(f"{opt.key}. {text}", x0, y, w, "small", gap=1)
            y = self._wrapped("Press 1-8 (any other key: 8, Null)", x0, y + 2, w, "small", COLORS["muted"])
        else:
            opt = msgs.MENU[g.menu.option - 1]
            self._text(f"{name}: {opt.text.replace('{q}', '_')}", (x0, y), "body")
            y += 28
            self._text("Which quadrant?", (x0, y), "head")
            y += 28
            for q, where in msgs.QUADRANT_NAMES.items():
                self._text(f"{q}. quadrant {q} ({where})", (x0, y), "small")
                y += 20
            y = self._wrapped("Press 1-4 (any other key: Null)", x0, y + 2, w, "small", COLORS["muted"])
        y += 8
        self.draw_partial(x0, y, w)

    def draw_partial(self, x0, y, w):
        """The current robot's own partial observation."""
        pg, g = self.pg, self.game
        view = g.partial_view(g.current)
        px, py = view["pos"]
        self._text(f"What {g.current_agent['name']} sees (position x={px}, y={py}):", (x0, y), "small")
        y += 22
        if view["crop"] is None:
            self._wrapped("Nothing: ground robots have no sensors; the robot knows only its own position.",
                          x0, y, w, "small", COLORS["muted"])
            return
        k = len(view["crop"])
        cs = min(44, (w - 10) // k, 200 // k)
        for r, row in enumerate(view["crop"]):
            for c, items in enumerate(row):
                rect = pg.Rect(x0 + c * cs, y + r * cs, cs, cs)
                pg.draw.rect(self.surface, COLORS["outside"] if "outside" in items else COLORS["field"], rect)
                pg.draw.rect(self.surface, COLORS["line"], rect, 1)
                inner = rect.inflate(-cs * 0.2, -cs * 0.2)
                if "fire" in items:
                    self._fire(inner, COLORS["fire"])
                if "quadcopter" in items:
                    self._quadcopter((rect.centerx - cs // 6, rect.centery), cs // 2, "")
                if "robot" in items:
                    self._robot((rect.centerx + cs // 6, rect.centery + cs // 6), cs // 2, "")

    # -------------------------------------------------------------- screens
    def draw_instructions(self):
        s = self.surface
        s.fill(COLORS["bg"])
        y = 24
        self._text("FireCommander", (self.MARGIN + 8, y), "title")
        y += 44
        self._text(self.game.level.summary(), (self.MARGIN + 8, y), "small", COLORS["muted"])
        y += 28
        lines = INSTRUCTIONS[2:] + (INSTRUCTIONS_COMM if self.game.with_comm else [])
        for line in lines:
            y = self._wrapped(line, self.MARGIN + 8, y, self.width - 2 * self.MARGIN - 16, "body") + 6
        self._text("Press any key to start (Esc to leave).", (self.MARGIN + 8, y + 10), "head",
                   COLORS["good"])

    def draw_end(self, now):
        pg, g = self.pg, self.game
        box = pg.Rect(0, 0, min(self.grid_w, 560), 190)
        box.center = (self.MARGIN + self.grid_w // 2, self.TOP + self.grid_w // 2)
        overlay = pg.Surface(box.size, pg.SRCALPHA)
        overlay.fill((255, 255, 255, 225))
        self.surface.blit(overlay, box)
        pg.draw.rect(self.surface, (40, 40, 40), box, 2, border_radius=6)
        title = {"win": ("All fires are out: you win!", COLORS["good"]),
                 "loss": ("Your score dropped below 50: game over.", COLORS["bad"]),
                 "quit": ("Game ended.", COLORS["muted"])}[g.outcome]
        self._text(title[0], (box.centerx, box.top + 35), "head", title[1], center=True)
        self._text(f"Final score {g.final_score:.1f}", (box.centerx, box.top + 85), "title", center=True)
        self._text(f"{g.elapsed(now):.1f} s, {g.turn} moves in {-(-g.turn // g.A)} rounds",
                   (box.centerx, box.top + 125), "body", COLORS["muted"], center=True)
        self._text("Press Enter to exit", (box.centerx, box.top + 160), "small", center=True)

    def draw(self, now: float | None = None):
        g = self.game
        now = g._now(now)
        if g.phase == "instructions":
            self.draw_instructions()
            return self.surface
        self.surface.fill(COLORS["bg"])
        self.draw_map()
        self.draw_panel(now)
        if g.phase == "over":
            self.draw_end(now)
        return self.surface

    def save(self, path, now: float | None = None) -> Path:
        self.draw(now)
        self.pg.image.save(self.surface, str(path))
        return Path(path)


_DIGITS = {f"K_{d}": str(d) for d in range(10)} | {f"K_KP{d}": str(d) for d in range(10)}


def key_name(pg, key: int) -> str:
    """The game's name of a pygame key code."""
    table = {pg.K_UP: "up", pg.K_DOWN: "down", pg.K_LEFT: "left", pg.K_RIGHT: "right",
             pg.K_RETURN: "enter", pg.K_KP_ENTER: "enter", pg.K_LCTRL: "ctrl", pg.K_RCTRL: "ctrl",
             pg.K_ESCAPE: "escape", pg.K_SPACE: "space"}
    for attr, d in _DIGITS.items():
        table[getattr(pg, attr)] = d
    return table.get(key, f"other:{pg.key.name(key)}")


class ScriptedKeys:
    """Key names fed to the loop, one per frame (for automated runs and tests).

    ``keys``: key names; ``None`` entries are frames without a key.
    """

    def __init__(self, keys):
        self.keys = list(keys)
        self.pos = 0

    def next(self) -> list[str]:
        if self.pos >= len(self.keys):
            return []
        k = self.keys[self.pos]
        self.pos += 1
        return [] if k is None else [k]

    @property
    def exhausted(self) -> bool:
        return self.pos >= len(self.keys)


def run(game: FireCommanderGame, *, fps: int = 30, script: ScriptedKeys | None = None,
        view: GameView | None = None, max_frames: int | None = None, on_frame=None) -> FireCommanderGame:
    """The interactive loop: poll keys (and ``script``), advance the clock, draw, until the game closes.

    ``on_frame(game, view)`` is called after every drawn frame; ``max_frames`` stops the loop (tests).
    """
    pg = require_pygame()
    view = view or GameView(game)
    ticker = pg.time.Clock()
    frames = 0
    try:
        while not game.closed:
            keys = view.poll() + (script.next() if script is not None else [])
            for k in keys:
                if k == "quit":
                    game.quit()
                    break
                game.handle_key(k)
            game.update()
            if game.closed:
                break
            view.draw()
            if view.surface is pg.display.get_surface():
                pg.display.flip()
            if on_frame is not None:
                on_frame(game, view)
            frames += 1
            if max_frames is not None and frames >= max_frames:
                break
            ticker.tick(fps)
    finally:
        game.close()
    return game
