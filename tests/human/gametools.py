"""Shared helpers of the game tests. Headless: SDL's dummy video driver, no audio."""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

from mixture.human import FireCommanderGame, ManualClock  # noqa: E402
from mixture.human.autopilot import autopilot_keys  # noqa: E402


def play_auto(level="easy", condition="nocomm", seed=0, out_dir=None, dt=0.4, message="8",
              max_keys=5000, **kw):
    """Play a whole game with the autopilot, one key every ``dt`` seconds of a manual clock.

    Returns ``(game, keys)``: the keys, in order, form a scripted key sequence that plays the same game."""
    clock = ManualClock()
    game = FireCommanderGame(level, condition, seed=seed, clock=clock, out_dir=out_dir, instructions=False,
                             **kw)
    keys = []
    while game.playing and len(keys) < max_keys:
        for k in autopilot_keys(game, message):
            clock.advance(dt)
            keys.append(k)
            game.handle_key(k)
    return game, keys


def play_keys(keys, level="easy", condition="nocomm", seed=0, out_dir=None, dt=0.4, **kw):
    """Play a fixed key sequence, one key every ``dt`` seconds of a manual clock (no pygame)."""
    clock = ManualClock()
    game = FireCommanderGame(level, condition, seed=seed, clock=clock, out_dir=out_dir, instructions=False,
                             **kw)
    for k in keys:
        clock.advance(dt)
        game.handle_key(k)
    return game, clock
