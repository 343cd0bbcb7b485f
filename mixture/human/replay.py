"""``mixture replay FILE``: step through a recorded game (pygame window, text, or PNG frames).

The frames are the recorded states: the start, every wall-clock spread, every turn and the end. By default
the recording is first replayed through the env (:func:`mixture.human.convert.replay_recording`) and
refused if the env does not reproduce it.

Keys in the window (:data:`REPLAY_KEYS`, listed in the side panel): Right / Space / Enter next frame, Left
previous, Home / End first / last, F shows the hidden fires too (truth view), Esc or Q closes the replay, and
so does Enter on the last frame (as its end overlay says). ``--delay S`` plays the frames automatically.
"""

from __future__ import annotations

import copy
from pathlib import Path

from mixture.errors import InputError

from ._state import load_state
from .game import ACTION_NAMES, FireCommanderGame, GameView, require_pygame
from .messages import NULL_MESSAGE, message_text
from .recording import Recording, read_recording


def frames_of(rec: Recording) -> list[dict]:
    """The replay frames: ``{"state", "current", "turns_done", "t", "score", "caption", "last_messages"}``."""
    h = rec.header
    A = rec.n_agents
    names = [a["name"] for a in h["agents"]]
    state = copy.deepcopy(h["initial_state"])
    msgs = [NULL_MESSAGE] * A
    frames = [{"state": state, "current": 0, "turns_done": 0, "t": 0.0, "score": h["initial_score"],
               "caption": f"start: {h['initial_found']} fire(s) in view", "last_messages": list(msgs)}]
    spreads = iter(rec.spreads)
    pending = next(spreads, None)

    def add_spreads(upto: int, current: int, done: int):
        nonlocal pending, state
        while pending is not None and pending["n_spreads"] <= upto:
            state = dict(copy.deepcopy(state), burning=pending["burning"], known=pending["known"])
            frames.append({"state": state, "current": current, "turns_done": done, "t": pending["t"],
                           "score": pending["score"], "last_messages": list(msgs),
                           "caption": f"the fire spreads ({pending['n_burning']} burning cells)"})
            pending = next(spreads, None)

    for turn in rec.turns:
        k = int(turn["turn"])
        add_spreads(int(turn["n_spreads"]), k % A, k)
        state = turn["state"]
        caption = f"turn {k + 1} (round {turn['round'] + 1}): {names[turn['agent']]} " \
                  f"{ACTION_NAMES[turn['action']]}"
        if "message" in turn:
            msgs[turn["agent"]] = turn["message"]
            caption += f"; says: {message_text(turn['message'])}"
        ev = turn["events"]
        if ev["found"] or ev["killed"]:
            caption += f" (found {ev['found']}, put out {ev['killed']})"
        frames.append({"state": state, "current": (k + 1) % A, "turns_done": k + 1, "t": turn["t_action"],
                       "score": turn["score"], "caption": caption, "last_messages": list(msgs)})
    if rec.end is not None:
        add_spreads(int(rec.end["n_spreads"]), len(rec.turns) % A, len(rec.turns))
        frames.append({"state": rec.end["final_state"], "current": len(rec.turns) % A,
                       "turns_done": len(rec.turns), "t": rec.end["t_end"], "score": rec.end["final_score"],
                       "caption": f"end: {rec.end['outcome']}, final score {rec.end['final_score']:.1f}",
                       "last_messages": list(msgs), "outcome": rec.end["outcome"]})
    else:  # a killed game: the spreads after its last turn are on disk too
        add_spreads(len(rec.spreads) + 10 ** 9, len(rec.turns) % A, len(rec.turns))
        frames[-1]["caption"] += "  [recording ends here: the game did not finish]"
    return frames


#: The replay window's keys, shown in its side panel instead of the game's controls.
REPLAY_KEYS = ["Right / Space / Enter: next frame · Left: previous", "Home / End: first / last frame",
               "F: truth view (also the fires nobody found)", "Esc or Q (or Enter on the last frame): close"]
#: The last line of the end overlay in the replay.
REPLAY_END_HINT = "Enter, Esc or Q: close the replay · Left: back"


def replay_view(game: ReplayGame, *, display: bool = True, reveal_all: bool = False,
                caption: str = "FireCommander replay") -> GameView:
    """The replay's view: the game's drawing with the replay's keys in the side panel and the end overlay."""
    return GameView(game, display=display, reveal_all=reveal_all, caption=caption, controls=REPLAY_KEYS,
                    end_hint=REPLAY_END_HINT)


class ReplayKeys:
    """What the replay window does with a key: :meth:`handle` returns ``False`` when the replay closes."""

    def __init__(self, game: ReplayGame, view=None):
        self.game, self.view = game, view

    def handle(self, key: str) -> bool:
        g = self.game
        last = len(g.frames) - 1
        if key in ("quit", "escape", "other:q"):
            return False
        if key in ("right", "space", "enter"):
            if key == "enter" and g.index == last:
                return False
            g.show(g.index + 1)
        elif key == "left":
            g.show(g.index - 1)
        elif key == "other:home":
            g.show(0)
        elif key == "other:end":
            g.show(last)
        elif key == "other:f" and self.view is not None:
            self.view.reveal_all = not self.view.reveal_all
        return True


class ReplayGame(FireCommanderGame):
    """A :class:`FireCommanderGame` whose state is set from a recording's frames (nothing is written)."""

    def __init__(self, rec: Recording):
        h = rec.header
        super().__init__(h["level"], h["condition"], seed=h["seed"], participant=h["participant"],
                         spread_period_s=h["spread_period_s"], clock=lambda: 0.0, instructions=False)
        self.rec = rec
        self.frames = frames_of(rec)
        self.index = 0
        self.show(0)

    def show(self, index: int) -> None:
        index = max(0, min(index, len(self.frames) - 1))
        self.index = index
        f = self.frames[index]
        load_state(self.env, f["state"])
        self.known = set(f["state"]["known"])
        self.current = f["current"]
        self.turn = f["turns_done"]
        self.t0, self.t_end = 0.0, f["t"]
        self.final_score = f["score"]
        self.last_messages = f["last_messages"]
        self.hint = f"[{index + 1}/{len(self.frames)}] {f['caption']}"
        self.outcome = f.get("outcome")
        self.phase = "over" if self.outcome else "move"


def ascii_frame(game: ReplayGame) -> str:
    N = game.N
    rows = [["." for _ in range(N)] for _ in range(N)]
    burning = game.burning()
    for c in burning | game.known:
        rows[c // N][c % N] = "*" if c in game.known else "+"
    for a in range(game.A):
        x, y = game.agent_cell(a)
        rows[y][x] = ("Q" if game.agents[a]["group"] == "perception" else "R") if rows[y][x] in ".*+" else "#"
    head = f"t={game.elapsed():6.1f}s score={game.final_score:6.1f}  {game.hint}"
    return "\n".join([head, *("".join(r) for r in rows)])


def replay(path, *, verify: bool = True, mode: str = "window", delay: float | None = None,
           frames_dir=None, reveal_all: bool = False, script=None, max_frames: int | None = None) -> int:
    """Show a recording: ``mode`` ``"window"`` (pygame), ``"ascii"`` (print every frame) or ``"png"``
    (write every frame to ``frames_dir``). Returns the number of frames.

    ``script`` (window mode) adds key names once per drawn frame, like the game's loop
    (:class:`~.game.ScriptedKeys`); ``max_frames`` stops the window after that many drawn frames (tests)."""
    rec = read_recording(path)
    if verify:
        from .convert import replay_recording

        replay_recording(rec, check=True)
    game = ReplayGame(rec)
    n = len(game.frames)
    if mode == "ascii":
        legend = "Q quadcopter, R ground robot, # several robots, * found fire, + hidden fire"
        print(f"{Path(path).name}: {rec.header['participant']} {rec.level} {rec.condition} seed "
              f"{rec.header['seed']}, {len(rec.turns)} turns, outcome {rec.outcome}\n{legend}")
        for i in range(n):
            game.show(i)
            print(ascii_frame(game) + "\n")
        return n
    if mode == "png":
        out = Path(frames_dir)
        out.mkdir(parents=True, exist_ok=True)
        view = replay_view(game, display=False, reveal_all=reveal_all)
        for i in range(n):
            game.show(i)
            view.save(out / f"frame_{i:04d}.png")
        return n
    if mode != "window":
        raise InputError(f"unknown replay mode {mode!r}; allowed: window, ascii, png")
    pg = require_pygame()
    view = replay_view(game, reveal_all=reveal_all, caption=f"FireCommander replay: {Path(path).name}")
    keys = ReplayKeys(game, view)
    ticker = pg.time.Clock()
    last = pg.time.get_ticks()
    running, drawn = True, 0
    while running:
        for k in view.poll() + (script.next() if script is not None else []):
            if not keys.handle(k):
                running = False
                break
        if not running:
            break
        if delay is not None and pg.time.get_ticks() - last >= delay * 1000:
            last = pg.time.get_ticks()
            if game.index < n - 1:
                game.show(game.index + 1)
        view.draw()
        view.present()
        drawn += 1
        if max_frames is not None and drawn >= max_frames:
            break
        ticker.tick(30)
    pg.quit()
    return n
