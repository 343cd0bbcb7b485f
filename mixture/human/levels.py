"""The game's levels: Table 2 of the supplement (maps, teams, initial fires) plus a practice round.

Every level plays an ``fc-human-*`` preset of :mod:`mixture.envs` with the fire spreading on wall-clock
time: one random-walk step of every fire front (``env.spread()``) every ``spread_period_s`` seconds. The
score's time term falls at the same rate: ``1 / spread_period_s`` points per second (Section 3.5).

The paper gives no numbers for the propagation rates. The defaults are **measured**: the smallest period
of a grid at which the fair synthetic player (:class:`mixture.human.autopilot.FairPlayer`, which sees only
what the screen shows) wins more than 90 % of 30 games both at 0.6 s and at 0.8 s per key
(``benchmarks/human_pace.py``, docs/human_game.md); Easy noComm keeps its 5 s (it passes), the practice
round is 1.5 times Easy. A withComm turn takes two or three keys (a message, then
the move) instead of one, so withComm has its own, longer period (``withcomm_period_s``): about as many
rounds of turns per spread in both conditions. The period played is written to every recording's header.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from mixture.envs.presets import resolve
from mixture.errors import InputError

#: The study's two conditions: without and with the message channel.
CONDITIONS = ("nocomm", "withcomm")


@dataclass(frozen=True)
class Level:
    name: str
    preset: str
    spread_period_s: float  # noComm (and any condition without its own period)
    description: str
    withcomm_period_s: float | None = None  # withComm; None: spread_period_s

    @property
    def config(self):
        return resolve(self.preset)

    @property
    def rate(self) -> float:
        """The fire propagation rate ``f_p^s`` (spread ticks, and score points, per second)."""
        return 1.0 / self.spread_period_s

    def period(self, condition: str) -> float:
        """The default spread period of ``condition`` (``"nocomm"`` / ``"withcomm"``) in seconds."""
        if condition == "withcomm" and self.withcomm_period_s is not None:
            return self.withcomm_period_s
        return self.spread_period_s

    def for_condition(self, condition: str) -> Level:
        """This level as played in ``condition``: ``spread_period_s`` is that condition's period."""
        p = self.period(condition)
        return dataclasses.replace(self, spread_period_s=p, withcomm_period_s=p)

    def with_period(self, period_s: float | None) -> Level:
        """This level with the fire spreading every ``period_s`` seconds in either condition (``None``: as
        is)."""
        if period_s is None:
            return self
        if isinstance(period_s, bool) or not isinstance(period_s, (int, float)) or not (
                math.isfinite(period_s) and period_s > 0):
            raise InputError(f"spread period must be a finite number of seconds > 0, got {period_s!r}")
        return dataclasses.replace(self, spread_period_s=float(period_s), withcomm_period_s=float(period_s))

    def summary(self) -> str:
        c = self.config
        fov = 2 * c.vision + 1
        spread = f"{self.spread_period_s:g} s"
        if self.withcomm_period_s not in (None, self.spread_period_s):
            spread = f"{self.spread_period_s:g} s (noComm) / {self.withcomm_period_s:g} s (withComm)"
        return (f"{self.name}: {c.map_size}x{c.map_size} map, FOV {fov}x{fov}, {c.teams['perception']} "
                f"quadcopters, {c.teams['action']} ground robots, {c.n_targets} initial fire(s), fire "
                f"spreads every {spread}")


#: Spread periods in seconds, (noComm, withComm): measured, see the module docstring.
LEVELS: dict[str, Level] = {
    "practice": Level("practice", "fc-human-easy", 8.0, "practice round on the Easy map, slower fire", 15.0),
    "easy": Level("easy", "fc-human-easy", 5.0, "Table 2 row 1", 10.0),
    "moderate": Level("moderate", "fc-human-moderate", 12.0, "Table 2 row 2", 30.0),
    "hard": Level("hard", "fc-human-hard", 35.0, "Table 2 row 3", 90.0),
}


def get_level(level: str | Level) -> Level:
    if isinstance(level, Level):
        return level
    if level not in LEVELS:
        raise InputError(f"unknown level {level!r}; allowed: {', '.join(LEVELS)}")
    return LEVELS[level]
