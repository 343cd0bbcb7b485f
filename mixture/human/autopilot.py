"""A scripted player for smoke tests, demos and screenshots (it peeks at hidden fires: not a demonstrator).

:func:`autopilot_keys` returns the keys a simple player would press for the current turn: quadcopters fly
to the nearest fire not yet found, ground robots drive to the nearest found fire and put it out.
"""

from __future__ import annotations

from .game import FireCommanderGame


def _toward(x, y, tx, ty) -> str:
    if tx > x:
        return "right"
    if tx < x:
        return "left"
    if ty > y:
        return "down"
    if ty < y:
        return "up"
    return "enter"


def _nearest(x, y, cells, n):
    if not cells:
        return None
    c = min(cells, key=lambda c: (abs(c % n - x) + abs(c // n - y), c))
    return c % n, c // n


def autopilot_keys(game: FireCommanderGame, message: str = "8") -> list[str]:
    """Keys for the current turn (with withComm: ``message`` keys first, e.g. ``"8"`` or ``"31"``)."""
    keys = list(message) if game.phase == "menu" else []
    a = game.current
    x, y = game.agent_cell(a)
    n = game.N
    if game.agents[a]["group"] == "perception":
        target = _nearest(x, y, game.burning() - game.known, n)
        keys.append("enter" if target is None else _toward(x, y, *target))
    else:
        if y * n + x in game.known:
            keys.append("ctrl")
        else:
            target = _nearest(x, y, game.known, n)
            keys.append("enter" if target is None else _toward(x, y, *target))
    return keys
