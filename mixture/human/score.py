"""The game score of Section 3.5, applied over wall-clock time.

The score starts at 100 when the round starts (time ``t0``) and is, at any time ``t``::

    score(t) = 100 - rate * (t - t0)              # falls with wall-clock time at the level's propagation rate
                 - 0.2 * sum over spread ticks of (number of existing firespots right after that tick)
                 + 0.2 * (number of firespots found so far)
                 + 0.5 * (number of firespots killed so far)
                 - 0.1 * (number of uses of the extinguisher so far)

How the "per firespot" terms are applied over time:

* ``rate`` (points per second) is the level's fire propagation rate ``f_p^s`` = spread ticks per second =
  ``1 / spread_period_s``: the score loses one point per fire-spread period, continuously.
* **existing firespots** are charged at every spread tick (the wall-clock moment the fire moves): after the
  fire has spread, ``0.2`` per burning cell, found or still hidden (a fire exists whether you have seen it or
  not). A fire left burning keeps costing at every tick; none are charged at ``t0``.
* **found**: ``+0.2`` once, the moment a burning cell first comes into a quadcopter's field of view (at the
  start, after a move, or after a spread). A cell put out and later re-ignited is a new firespot.
* **killed**: ``+0.5`` per burning cell put out by a ground robot.
* **extinguisher**: ``-0.1`` per accepted use (Ctrl on a found fire; Ctrl elsewhere does nothing and is not
  charged).

The round is lost as soon as the score is below 50 (checked at every event and every frame: the final score of
a lost round is just below 50) and won when no firespot is left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

START = 100.0
FLOOR = 50.0
EXISTING = 0.2
FOUND = 0.2
KILLED = 0.5
EXTINGUISHER = 0.1
#: Below this the live score is drawn in red: the round is close to being lost (at :data:`FLOOR`).
WARN = 60.0


def format_score(value: float, digits: int = 1) -> str:
    """The score as the game shows it: rounded *down* to ``digits`` decimals.

    Rounding to the nearest would show a lost round's 49.99 as "50.0" next to "dropped below 50"; rounded
    down it reads 49.9, and a score shown as 50.0 or more is never below 50. (The ``round(.., 6)`` keeps a
    float such as 98.69999999 at 98.7.)
    """
    k = 10 ** digits
    return f"{math.floor(round(value * k, 6)) / k:.{digits}f}"


@dataclass
class Score:
    """Score of one round. ``rate`` is in points per second; times are in the game clock's seconds."""

    rate: float
    t0: float = 0.0
    start: float = START
    floor: float = FLOOR
    n_existing_charged: int = 0  # sum over ticks of the burning cells charged
    n_found: int = 0
    n_killed: int = 0
    n_extinguisher: int = 0
    log: list = field(default_factory=list)  # (time, event, count)

    @property
    def events(self) -> float:
        """The event terms: everything but the time term."""
        return (-EXISTING * self.n_existing_charged + FOUND * self.n_found + KILLED * self.n_killed
                - EXTINGUISHER * self.n_extinguisher)

    def value(self, now: float) -> float:
        """The score at time ``now``."""
        return self.start - self.rate * max(0.0, now - self.t0) + self.events

    def lost(self, now: float) -> bool:
        """Below the floor, to 6 decimals: float noise (``100 - 300 / 6`` = 49.999…) is not a loss, and a
        lost score never shows as 50.0 (:func:`format_score`)."""
        return round(self.value(now), 6) < self.floor

    def spread_tick(self, now: float, n_existing: int) -> None:
        self.n_existing_charged += int(n_existing)
        self.log.append((now, "existing", int(n_existing)))

    def found(self, now: float, n: int = 1) -> None:
        if n:
            self.n_found += int(n)
            self.log.append((now, "found", int(n)))

    def killed(self, now: float, n: int = 1) -> None:
        if n:
            self.n_killed += int(n)
            self.log.append((now, "killed", int(n)))

    def extinguisher(self, now: float) -> None:
        self.n_extinguisher += 1
        self.log.append((now, "extinguisher", 1))

    def as_dict(self, now: float) -> dict:
        return {"score": self.value(now), "rate": self.rate, "existing_charged": self.n_existing_charged,
                "found": self.n_found, "killed": self.n_killed, "extinguisher": self.n_extinguisher}
