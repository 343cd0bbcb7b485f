"""Headless screenshots of the game for the docs: ``python -m mixture.human.screenshots [OUT_DIR]``.

Writes, with SDL's dummy video driver:

* ``human_game_nocomm.png`` — a noComm round in play (Easy);
* ``human_game_withcomm.png`` — the withComm message menu with the current quadcopter's own view (Easy);
* ``human_game_hard_withcomm.png`` — the Hard level in withComm, played by the fair synthetic participant
  (:class:`~.autopilot.FairPlayer`) until a quadcopter that sees a fire chooses its message;
* ``human_replay.png`` — ``mixture replay`` of a recorded withComm game, with the replay's keys.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

#: The designed start of the screenshots (Easy map): a fire of three cells in quadrant 2 under quadcopter 1,
#: one more hidden in quadrant 3; the robots elsewhere.
START = {"x": [6, 1, 0, 4, 3], "y": [2, 1, 4, 3, 7], "burning": [2 * 8 + 5, 2 * 8 + 6, 3 * 8 + 6, 6 * 8 + 2],
         "fronts": [[6, 3, True]], "num_extinguished": 0, "known": []}


def _game(condition: str, seed: int):
    from ._state import load_state
    from .game import FireCommanderGame, ManualClock

    clock = ManualClock()
    game = FireCommanderGame("easy", condition, seed=seed, clock=clock)
    load_state(game.env, START)
    game.handle_key("enter", 0.0)  # leave the instructions
    return game, clock


def _press(game, clock, keys, dt=1.3):
    for k in keys:
        clock.advance(dt)
        game.handle_key(k)


def make_screenshots(out_dir="docs", seed: int = 11) -> list[Path]:
    """Play the designed start with real key presses and save the two screenshots; returns their paths."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    from .game import GameView

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # noComm: quadcopter 1 flies up (the lower fire cell leaves its view but stays marked), the others stay;
    # the arrow is now on ground robot 1.
    game, clock = _game("nocomm", seed)
    _press(game, clock, ["up", "enter", "enter"])
    paths = [GameView(game, display=False).save(out / "human_game_nocomm.png")]
    # withComm: one round with messages, then the menu of quadcopter 1, which sees the fire.
    game, clock = _game("withcomm", seed)
    _press(game, clock, ["1", "2", "up", "5", "3", "enter", "3", "3", "right", "3", "2", "right",
                         "8", "up"])
    paths.append(GameView(game, display=False).save(out / "human_game_withcomm.png"))
    paths.append(_hard_withcomm(out / "human_game_hard_withcomm.png"))
    paths.append(_replay(out / "human_replay.png"))
    return paths


def _hard_withcomm(path: Path, seed: int = 5, interval: float = 0.6) -> Path:
    """Hard withComm: the fair player plays (one key every ``interval`` s) until a quadcopter that sees a
    found fire is about to choose its message while a ground robot stands on a found fire."""
    from .autopilot import FairPlayer, screen_of
    from .game import FireCommanderGame, GameView, ManualClock

    clock = ManualClock()
    game = FireCommanderGame("hard", "withcomm", seed=seed, clock=clock, instructions=False)
    player = FairPlayer(seed=seed)
    for _ in range(5000):
        clock.advance(interval)
        game.update()
        a = game.current
        x, y = game.agent_cell(a)
        sees_fire = any(abs(c % game.N - x) <= game.v and abs(c // game.N - y) <= game.v for c in game.known)
        on_fire = any(game.agents[b]["group"] == "action"
                      and game.agent_cell(b)[1] * game.N + game.agent_cell(b)[0] in game.known
                      for b in range(game.A))
        if (game.phase == "menu" and game.menu.stage == "option" and game.round >= 1 and sees_fire
                and on_fire and game.agents[a]["group"] == "perception"):
            break
        game.handle_key(player.key(screen_of(game)))
    return GameView(game, display=False).save(path)


def _replay(path: Path, seed: int = 3) -> Path:
    """The replay window of a recorded Easy withComm game (the fair player's), at its first frame with a
    found fire and at least two messages other than Null."""
    import tempfile

    from .autopilot import simulate
    from .recording import read_recording
    from .replay import ReplayGame, replay_view

    with tempfile.TemporaryDirectory() as tmp:
        game = simulate("easy", "withcomm", seed=seed, player_seed=seed, participant="P01", out_dir=tmp)
        rec = read_recording(game.path)
    replay = ReplayGame(rec)
    frame = next((i for i, f in enumerate(replay.frames) if f["state"]["known"]
                  and sum(m != 25 for m in f["last_messages"]) >= 2), len(replay.frames) // 2)
    replay.show(frame)
    return replay_view(replay, display=False).save(path)


if __name__ == "__main__":
    for p in make_screenshots(sys.argv[1] if len(sys.argv) > 1 else "docs"):
        print(f"wrote {p}")
