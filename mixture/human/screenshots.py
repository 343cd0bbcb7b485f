"""Headless screenshots of the game for the docs: ``python -m mixture.human.screenshots [OUT_DIR]``.

Writes ``human_game_nocomm.png`` (a noComm round in play) and ``human_game_withcomm.png`` (the withComm
message menu with the current quadcopter's own partial observation) with SDL's dummy video driver.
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
    return paths


if __name__ == "__main__":
    for p in make_screenshots(sys.argv[1] if len(sys.argv) > 1 else "docs"):
        print(f"wrote {p}")
