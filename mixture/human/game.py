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

from mixture.errors import InputError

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
from .levels import CONDITIONS, Level, get_level
from .recording import FORMAT, FORMAT_VERSION, RecordingWriter, recording_name
from .score import Score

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
        spread_period_s: override the level's spread period of ``condition`` (seconds between fire spreads).
        instructions: start on the instructions screen (a key starts the round); else start at once.
        player: who plays, written to the recording's header as ``"player"``: a synthetic participant's
            settings (:func:`mixture.human.autopilot.simulate`), or ``None`` for a person (``"human"``).

    Phases: ``"instructions"`` → (``"menu"`` →) ``"move"`` per turn → ``"over"``; :attr:`closed` becomes
    True when the player leaves the end screen (or quits).
    """

    def __init__(self, level: str | Level = "easy", condition: str = "nocomm", *, seed: int | None = None,
                 participant: str = "anon", out_dir: str | os.PathLike | None = None, clock=time.monotonic,
                 spread_period_s: float | None = None, instructions: bool = True, player: dict | None = None):
        if condition not in CONDITIONS:
            raise InputError(f"unknown condition {condition!r}; allowed: {', '.join(CONDITIONS)}")
        self.level = get_level(level).for_condition(condition).with_period(spread_period_s)
        self.condition = condition
        self.with_comm = condition == "withcomm"
        self.seed = new_seed() if seed is None else int(seed)
        self.participant = str(participant)
        self.player = dict(player) if player is not None else {"kind": "human"}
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
        """The current team round, 0-based (complete rounds so far)."""
        return self.turn // self.A

    @property
    def rounds_played(self) -> int:
        """Rounds begun: complete rounds plus a partial last one. The screen, the end record's ``n_rounds``
        and a converted won or lost game (its partial last round padded with stays) all count this."""
        return -(-self.turn // self.A)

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
            "player": self.player,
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

    def _end(self, outcome: str, now: float, error: str | None = None) -> None:
        self.outcome = outcome
        self.t_end = now
        self.final_score = self.score.value(now)
        self.phase = "over"
        record = {
            "type": "end", "outcome": outcome, "t_end": now - self.t0, "final_score": self.final_score,
            "n_turns": self.turn, "n_rounds": self.rounds_played, "n_complete_rounds": self.round,
            "n_spreads": self.n_spreads, "score_terms": self.score.as_dict(now), "ended_at": _now_iso(),
            "final_state": self._state(),
        }
        if error is not None:
            record["error"] = error
        self._write(record)
        if self.writer is not None:
            self.writer.close()

    def abort(self, error: str, now: float | None = None) -> None:
        """End a game that is still being played because the program failed (``error`` says how): the
        recording gets its end record (outcome ``quit``, with ``error``), so nothing played is lost."""
        if self.playing:
            self._end("quit", self._now(now), error=str(error))
        self.closed = True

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
    "found firespot, +0.5 per firespot put out, -0.1 per use of the extinguisher. It turns red below 60: "
    "close to 50, where the game ends.",
    "- Once all firespots are out the game ends. If your score drops below 50 the game ends automatically.",
    "",
    "Controls: the current robot has a downward arrow on top (and a yellow frame); after its move the arrow "
    "passes to the next robot. Arrow keys move it, Enter makes it stay, left or right Ctrl puts out a fire.",
]
INSTRUCTIONS_COMM = [
    "withComm: before each move a message menu pops up. Choose a message for the current robot with the "
    "number keys (options 1-6 then ask for a quadrant 1-4, the numbers on the map). Any other key selects 8 "
    "(Null). Choose the message based on what the robot sees (shown beside the menu). The fire keeps "
    "spreading meanwhile.",
]
#: The controls the side panel lists while a game is played (the replay lists :data:`REPLAY_KEYS`).
CONTROLS = ["Arrow keys: move the current robot · Enter: stay · Esc: quit",
            "Left/Right Ctrl: put out a fire (a ground robot on a found fire)"]
CONTROLS_COMM = ["Keys 1-8: the message (options 1-6: then 1-4, the quadrant)"]

COLORS = {
    "bg": (238, 235, 226), "field": (206, 224, 178), "line": (170, 186, 150), "fov": (70, 130, 230),
    "fire": (232, 72, 28), "fire_core": (255, 200, 40), "fire_old": (176, 70, 40), "hidden": (255, 160, 160),
    "quad": (40, 96, 200), "robot": (128, 80, 40), "arrow": (250, 210, 20), "text": (30, 30, 30),
    "muted": (110, 110, 110), "panel": (250, 248, 242), "bad": (200, 40, 30), "good": (30, 140, 60),
    "outside": (90, 90, 90), "quadrant": (90, 110, 70), "outline": (20, 20, 20), "rule": (215, 208, 192),
}


def robot_label(info: dict) -> str:
    """The short name drawn on a robot: ``Q1…`` quadcopters, ``R1…`` ground robots (quadrants are numbers)."""
    return ("Q" if info["group"] == "perception" else "R") + str(info["index"] + 1)


class GameView:
    """Draws a :class:`FireCommanderGame` with pygame.

    Everything is drawn on an off-screen canvas of a fixed size (:attr:`surface`); :meth:`present` shows it
    in the window scaled to the window's size, so a window that a window manager resized (whatever its size
    hints said) gets a scaled picture instead of a stale display surface. ``reveal_all`` also draws hidden
    fires (the replay's "truth" view); ``controls`` replaces the key list of the side panel and ``end_hint``
    the last line of the end overlay (the replay's keys). After each :meth:`draw`, :attr:`texts` holds
    ``(text, rect)`` of every text drawn, :attr:`arrow` the turn arrow's polygon and :attr:`fire_badges` the
    fire badges drawn over robots (for tests).
    """

    PANEL_W = 460
    MARGIN = 16
    TOP = 40
    MIN_HEIGHT = 700
    #: The map's size budget: cells of ``GRID_PX // N`` pixels, within [MIN_CELL, MAX_CELL].
    GRID_PX, MIN_CELL, MAX_CELL = 600, 34, 72

    def __init__(self, game: FireCommanderGame, *, display: bool = True, reveal_all: bool = False,
                 caption: str = "FireCommander", controls: list[str] | None = None,
                 end_hint: str = "Press Enter to exit"):
        self.pg = pg = require_pygame()
        pg.display.init()  # no audio: the game is silent
        pg.font.init()
        self.game = game
        self.reveal_all = reveal_all
        self.controls = controls
        self.end_hint = end_hint
        N = game.N
        self.cs = max(self.MIN_CELL, min(self.MAX_CELL, self.GRID_PX // N))
        self.grid_w = N * self.cs
        self.width = self.MARGIN * 2 + self.grid_w + 24 + self.PANEL_W
        self.height = max(self.TOP + self.grid_w + self.MARGIN + 24, self.MIN_HEIGHT)
        self.surface = pg.Surface((self.width, self.height), 0, 32)  # the canvas
        self.window = None
        self.resizes = 0
        if display:
            self.window = pg.display.set_mode((self.width, self.height), pg.RESIZABLE)
            pg.display.set_caption(caption)
        self.fonts = {k: pg.font.Font(None, s) for k, s in
                      {"small": 20, "body": 24, "label": 22, "big": 56, "title": 36, "head": 28}.items()}
        self._label_fonts: dict[int, object] = {}
        self.texts: list[tuple[str, object]] = []
        self.arrow: list[tuple[float, float]] | None = None
        self.fire_badges: list[tuple[tuple[int, int], object]] = []  # (cell, rect) of fires under robots
        self.panel_rect = pg.Rect(self.MARGIN + self.grid_w + 16, 8, self.PANEL_W, self.height - 16)

    # -------------------------------------------------------------- events and the window
    def poll(self) -> list[str]:
        """Key names of the pending pygame events (``"quit"`` for a closed window); a resized window is
        handled here (:meth:`resize`)."""
        pg = self.pg
        out = []
        resized = (pg.VIDEORESIZE, getattr(pg, "WINDOWSIZECHANGED", pg.VIDEORESIZE))
        for ev in pg.event.get():
            if ev.type == pg.QUIT:
                out.append("quit")
            elif ev.type == pg.KEYDOWN:
                out.append(key_name(pg, ev.key))
            elif ev.type in resized:
                size = getattr(ev, "size", None) or (getattr(ev, "x", 0), getattr(ev, "y", 0))
                self.resize(size)
        return out

    def resize(self, size) -> None:
        """The window now has ``size``: take a display surface of that size (the old one is no longer valid).
        The canvas keeps its size; :meth:`present` scales it to the window."""
        if self.window is None:
            return
        w, h = max(160, int(size[0])), max(120, int(size[1]))
        current = self.pg.display.get_surface()
        if current is not None and current.get_size() == (w, h) and self.resizes:
            return  # the echo of a resize already handled
        self.window = self.pg.display.set_mode((w, h), self.pg.RESIZABLE)
        self.resizes += 1

    def present(self) -> None:
        """Show the canvas in the window: as is at its own size, else scaled to fit (aspect kept)."""
        pg = self.pg
        if self.window is None:
            return
        try:
            win = pg.display.get_surface()
            if win is None:
                return
            ww, wh = win.get_size()
            if (ww, wh) == (self.width, self.height):
                win.blit(self.surface, (0, 0))
            else:
                k = min(ww / self.width, wh / self.height)
                size = (max(1, int(self.width * k)), max(1, int(self.height * k)))
                win.fill(COLORS["bg"])
                scaled = pg.transform.smoothscale(self.surface, size)
                win.blit(scaled, ((ww - size[0]) // 2, (wh - size[1]) // 2))
            pg.display.flip()
        except pg.error:
            # The window's surface went stale under us (a resize without an event): take a fresh one; the
            # next frame is shown in it.
            get = getattr(pg.display, "get_window_size", None)
            self.resize(get() if get else (self.width, self.height))

    # -------------------------------------------------------------- drawing helpers
    def _text(self, text, pos, font="body", color=None, center=False):
        img = self.fonts[font].render(str(text), True, color or COLORS["text"])
        rect = img.get_rect()
        if center:
            rect.center = pos
        else:
            rect.topleft = pos
        self.surface.blit(img, rect)
        self.texts.append((str(text), rect))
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

    def _label(self, text, center, size):
        """A robot's name: white with a dark outline, readable on any background and on the 20x20 map."""
        if not text:
            return
        px = max(16, min(26, int(size * 0.6)))
        font = self._label_fonts.get(px)
        if font is None:
            font = self._label_fonts[px] = self.pg.font.Font(None, px)
        dark = font.render(text, True, COLORS["outline"])
        rect = dark.get_rect(center=center)
        for dx, dy in ((-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)):
            self.surface.blit(dark, rect.move(dx, dy))
        self.surface.blit(font.render(text, True, (255, 255, 255)), rect)
        self.texts.append((text, rect))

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
        self._label(label, (cx, cy), size)

    def _robot(self, center, size, label):
        pg, s = self.pg, self.surface
        cx, cy = center
        w, h = int(size * 0.8), int(size * 0.55)
        body = pg.Rect(0, 0, w, h)
        body.center = (cx, cy)
        for wx in (body.left + w * 0.22, body.right - w * 0.22):
            pg.draw.circle(s, (40, 40, 40), (int(wx), body.bottom), max(3, size // 9))
        pg.draw.rect(s, COLORS["robot"], body, border_radius=max(2, size // 10))
        self._label(label, (cx, cy), size)

    def _arrow(self, slot):
        """The turn arrow, inside the current robot's own cell (or its share of a shared cell), above it."""
        w, h = slot.width, slot.height
        tip = (slot.centerx, slot.top + h * 0.30)
        pts = [(slot.centerx - w * 0.15, slot.top + h * 0.05), (slot.centerx + w * 0.15, slot.top + h * 0.05),
               tip]
        self.pg.draw.polygon(self.surface, COLORS["arrow"], pts)
        self.pg.draw.polygon(self.surface, (60, 50, 0), pts, 2)
        self.arrow = pts

    @staticmethod
    def grid_side(k: int) -> int:
        """Sub-cells per side when ``k`` robots share a cell: ceil(sqrt(k))."""
        m = 1
        while m * m < k:
            m += 1
        return m

    def slots(self, agents: list[int], rect) -> list:
        """The share of cell ``rect`` of each robot in it: the whole cell for one robot, else a ceil(sqrt(k))
        grid of sub-cells."""
        k = len(agents)
        m = self.grid_side(k)
        side = rect.width // m
        return [self.pg.Rect(rect.left + (i % m) * side, rect.top + (i // m) * side, side, side)
                for i in range(k)]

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
        # Quadrants, numbered 1-4 as in the messages (robots are Q1.. and R1..; quadrants are "quadrant q").
        # On an odd map the middle column / row belongs to the right / bottom half (messages.quadrant_of).
        mid = (N // 2) * cs
        for k in range(0, self.grid_w, 10):
            pg.draw.line(s, COLORS["quadrant"], (self.MARGIN + mid, self.TOP + k),
                         (self.MARGIN + mid, self.TOP + min(k + 5, self.grid_w)), 2)
            pg.draw.line(s, COLORS["quadrant"], (self.MARGIN + k, self.TOP + mid),
                         (self.MARGIN + min(k + 5, self.grid_w), self.TOP + mid), 2)
        for q, (qx, qy) in {1: (0, 0), 2: (1, 0), 3: (0, 1), 4: (1, 1)}.items():
            self._text(f"quadrant {q}", (self.MARGIN + qx * mid + 4, self.TOP + qy * mid + 3), "small",
                       COLORS["quadrant"])
        # Fires: found ones (bright in view, darker out of view); hidden ones only in the truth view.
        visible = g.visible_cells()
        burning = g.burning()
        drawn: dict[int, tuple] = {}
        for c in sorted(burning | g.known):
            x, y = c % N, c // N
            r = self.cell_rect(x, y).inflate(-cs * 0.2, -cs * 0.2)
            if c in g.known:
                drawn[c] = (COLORS["fire"] if c in visible else COLORS["fire_old"], c in visible)
            elif self.reveal_all:
                drawn[c] = (COLORS["hidden"], False)
            if c in drawn:
                self._fire(r, *drawn[c])
        # Robots (several in one cell share it); the current one is framed, with the arrow above it.
        self.arrow = None
        self.fire_badges = []
        by_cell: dict[tuple, list[int]] = {}
        for a in range(g.A):
            by_cell.setdefault(g.agent_cell(a), []).append(a)
        current = g.current if g.playing else None
        for (x, y), group in by_cell.items():
            rect = self.cell_rect(x, y)
            slots = self.slots(group, rect)
            for a, slot in zip(group, slots):
                info = g.agents[a]
                if a == current:
                    pg.draw.rect(s, COLORS["arrow"], slot.inflate(-2, -2), 3, border_radius=4)
                    size, center = int(slot.width * 0.68), (slot.centerx, slot.top + int(slot.height * 0.62))
                else:
                    size, center = int(slot.width * 0.9), slot.center
                draw = self._quadcopter if info["group"] == "perception" else self._robot
                draw(center, size, robot_label(info))
                if a == current:
                    self._arrow(slot)
            # A fire under robots stays visible: a badge in a free share of the cell (or the top-right
            # corner under one robot), or a fire-coloured frame when every share is taken.
            c = y * N + x
            if c in drawn:
                color, core = drawn[c]
                m = self.grid_side(len(group))
                if len(group) == 1:
                    side = int(cs * 0.36)
                    badge = pg.Rect(rect.right - side, rect.top, side, side)
                elif m * m > len(group):
                    side = rect.width // m
                    badge = pg.Rect(rect.left + (m - 1) * side, rect.top + (m - 1) * side, side, side)
                else:
                    badge = None
                if badge is not None:
                    pg.draw.rect(s, COLORS["field"], badge)
                    pg.draw.rect(s, COLORS["outline"], badge, 1)
                    self._fire(badge, color, core=core)
                    self.fire_badges.append(((x, y), badge))
                else:
                    pg.draw.rect(s, color, rect, 3)
        pg.draw.rect(s, (60, 70, 50), field, 2)

    # -------------------------------------------------------------- panel
    def draw_panel(self, now):
        g, pg = self.game, self.pg
        x0 = self.MARGIN + self.grid_w + 24
        w = self.PANEL_W - 16
        panel = self.panel_rect
        pg.draw.rect(self.surface, COLORS["panel"], panel, border_radius=8)
        bottom = panel.bottom - 8
        y = 16
        self._text("FireCommander", (x0, y), "title")
        y += 36
        cond = "withComm" if g.with_comm else "noComm"
        self._text(f"Level: {g.level.name.capitalize()}    Condition: {cond}", (x0, y), "body",
                   COLORS["muted"])
        y += 30
        y = self.draw_score(x0, y, now)
        self._text(f"time {g.elapsed(now):5.1f} s   round {self.round_shown()}   fire spreads every "
                   f"{g.level.spread_period_s:g} s", (x0, y), "small", COLORS["muted"])
        y += 24
        pg.draw.line(self.surface, COLORS["rule"], (x0, y), (x0 + w, y))
        y += 8
        if g.playing:
            self._text(f"Turn: {g.current_agent['name']} ({robot_label(g.current_agent)})", (x0, y), "head")
            y += 28
        if g.phase == "menu":
            y = self.draw_menu(x0, y, w)
        elif g.hint:
            y = self._wrapped(g.hint, x0, y, w, "small", COLORS["muted"])
        if g.with_comm:
            y = self.draw_comm(x0, y + 6, w, bottom - self.controls_height(w))
        y = self.draw_controls(x0, y + 8, w)
        if y + self.LEGEND_H <= bottom:
            self._legend(x0, y + 6)

    def round_shown(self) -> int:
        """The round the panel shows: the current one while playing, the rounds played once it is over."""
        g = self.game
        return g.rounds_played if g.phase == "over" else g.round + 1

    def draw_score(self, x0, y, now) -> int:
        """The live score with what it means beside it; red (with the reason) close to the floor of 50."""
        from .score import FLOOR, WARN, format_score

        score = self.game.score_value(now)
        near = score < WARN
        r = self._text(f"Score {format_score(score)}", (x0, y), "big",
                       COLORS["bad"] if near else COLORS["text"])
        if near:
            lines, color = [f"red: close to {FLOOR:g}!", f"the round is lost below {FLOOR:g}"], COLORS["bad"]
        else:
            lines, color = ["starts at 100, falls with time and", "with every burning cell at a spread;",
                            f"the round is lost below {FLOOR:g}"], COLORS["muted"]
        for i, line in enumerate(lines):
            self._text(line, (r.right + 12, y + 2 + 15 * i), "small", color)
        return y + 50

    def controls_lines(self) -> list[str]:
        if self.controls is not None:
            return list(self.controls)
        return CONTROLS + (CONTROLS_COMM if self.game.with_comm else [])

    def controls_height(self, w) -> int:
        f = self.fonts["small"]
        rows = sum(f.size(line)[0] // max(1, w) + 1 for line in self.controls_lines())
        return 8 + rows * (f.get_linesize() + 2)

    def draw_controls(self, x0, y, w) -> int:
        self.pg.draw.line(self.surface, COLORS["rule"], (x0, y - 4), (x0 + w, y - 4))
        for line in self.controls_lines():
            y = self._wrapped(line, x0, y, w, "small", gap=2)
        return y

    LEGEND_H = 92

    def _legend(self, x0, y):
        cs = 26
        self._quadcopter((x0 + cs // 2, y + cs // 2), cs, "")
        self._text("Quadcopter Q1.. (perception): sees its shaded area", (x0 + cs + 8, y + 5), "small")
        y += cs + 4
        self._robot((x0 + cs // 2, y + cs // 2), cs, "")
        self._text("Ground robot R1.. (action): puts out fires", (x0 + cs + 8, y + 5), "small")
        y += cs + 4
        self._fire(self.pg.Rect(x0, y, cs, cs), COLORS["fire"])
        self._text("fire in view", (x0 + cs + 8, y + 5), "small")
        self._fire(self.pg.Rect(x0 + 140, y, cs, cs), COLORS["fire_old"], core=False)
        self._text("found, out of view", (x0 + 140 + cs + 8, y + 5), "small")

    def draw_menu(self, x0, y, w) -> int:
        g = self.game
        if g.menu.stage == "option":
            self._text("Choose its message:", (x0, y), "body")
            y += 24
            for opt in msgs.MENU:
                text = opt.text.replace("{q}", "_")
                y = self._wrapped(f"{opt.key}. {text}", x0 + 8, y, w - 8, "small", gap=1)
            y = self._wrapped("Press 1-8 (any other key: 8, Null)", x0, y + 2, w, "small", COLORS["muted"])
        else:
            opt = msgs.MENU[g.menu.option - 1]
            self._wrapped(f"{opt.key}. {opt.text.replace('{q}', '_')}", x0, y, w, "body")
            y += 26
            self._text("Which quadrant? (the numbers on the map)", (x0, y), "body")
            y += 24
            for q, where in msgs.QUADRANT_NAMES.items():
                self._text(f"{q}. quadrant {q} ({where})", (x0 + 8, y), "small")
                y += 18
            y = self._wrapped("Press 1-4 (any other key: Null)", x0, y + 2, w, "small", COLORS["muted"])
        return y

    def draw_comm(self, x0, y, w, bottom) -> int:
        """withComm: the current robot's own view (left) and every robot's last message (right)."""
        g = self.game
        left = 160
        y_left = self.draw_partial(x0, y, left) if g.playing else y
        xr, wr = x0 + left + 8, w - left - 8
        self._text("Last messages:", (xr, y), "small", COLORS["muted"])
        f = self.fonts["small"]
        step = f.get_linesize() + 1
        yr = y + step + 2
        lines = [f"{robot_label(g.agents[a])}: {msgs.message_short(g.last_messages[a])}" for a in range(g.A)]
        for i, line in enumerate(lines):
            if yr + 2 * step > bottom and i < len(lines) - 1:  # no room: say how many are left out
                self._text(f"(+{len(lines) - i} more)", (xr, yr), "small", COLORS["muted"])
                yr += step
                break
            while f.size(line)[0] > wr and len(line) > 4:
                line = line[:-4] + "..."
            self._text(line, (xr, yr), "small")
            yr += step
        return max(y_left, yr)

    def draw_partial(self, x0, y, w) -> int:
        """The current robot's own partial observation (what *it* sees); returns the y below it."""
        pg, g = self.pg, self.game
        view = g.partial_view(g.current)
        px, py = view["pos"]
        self._text(f"{robot_label(g.current_agent)} sees (at {px},{py}):", (x0, y), "small")
        y += 20
        if view["crop"] is None:
            return self._wrapped("Nothing: ground robots have no sensors; it knows only its position.",
                                 x0, y, w, "small", COLORS["muted"])
        k = len(view["crop"])
        cs = min(30, w // k)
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
        return y + k * cs + 4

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
        from .score import FLOOR, format_score

        pg, g = self.pg, self.game
        box = pg.Rect(0, 0, min(self.grid_w, 560), 190)
        box.center = (self.MARGIN + self.grid_w // 2, self.TOP + self.grid_w // 2)
        overlay = pg.Surface(box.size, pg.SRCALPHA)
        overlay.fill((255, 255, 255, 225))
        self.surface.blit(overlay, box)
        pg.draw.rect(self.surface, (40, 40, 40), box, 2, border_radius=6)
        title = {"win": ("All fires are out: you win!", COLORS["good"]),
                 "loss": (f"Your score dropped below {FLOOR:g}: game over.", COLORS["bad"]),
                 "quit": ("Game ended.", COLORS["muted"])}[g.outcome]
        self._text(title[0], (box.centerx, box.top + 35), "head", title[1], center=True)
        self._text(f"Final score {format_score(g.final_score)}", (box.centerx, box.top + 85), "title",
                   center=True)
        self._text(f"{g.elapsed(now):.1f} s, {g.turn} moves in {g.rounds_played} rounds",
                   (box.centerx, box.top + 125), "body", COLORS["muted"], center=True)
        self._text(self.end_hint, (box.centerx, box.top + 160), "small", center=True)

    def draw(self, now: float | None = None):
        g = self.game
        now = g._now(now)
        self.texts = []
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


def run(game: FireCommanderGame, *, fps: int = 30, script=None, view: GameView | None = None,
        max_frames: int | None = None, on_frame=None) -> FireCommanderGame:
    """The interactive loop: poll keys (and ``script``), advance the clock, draw, until the game closes.

    ``script`` is anything with ``next() -> list of key names`` called once per frame (:class:`ScriptedKeys`,
    :class:`mixture.human.autopilot.AutopilotKeys`). ``on_frame(game, view)`` is called after every drawn
    frame; ``max_frames`` stops the loop (tests). If the loop fails (an exception, Ctrl-C) while the game is
    being played, the recording gets its end record (outcome ``quit`` with the ``error``) before the error
    propagates: every completed turn is on disk anyway, and the file says how it ended.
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
            view.present()
            if on_frame is not None:
                on_frame(game, view)
            frames += 1
            if max_frames is not None and frames >= max_frames:
                break
            ticker.tick(fps)
    except BaseException as err:
        game.abort(f"{type(err).__name__}: {err}")
        raise
    finally:
        game.close()
    return game
