"""The game's levels: Table 2 of the supplement (maps, teams, initial fires) plus a practice round.

Every level plays an ``fc-human-*`` preset of :mod:`mixture.envs` with the fire spreading on wall-clock
time: one random-walk step of every fire front (``env.spread()``) every ``spread_period_s`` seconds. The
paper gives no numbers for the propagation rates; these defaults make every level playable at a human
pace (a round of turns takes one key press per robot) and are recorded in every recording's header.
The score's time term falls at the same rate: ``1 / spread_period_s`` points per second (Section 3.5).
"""

from __future__ import annotations

from dataclasses import dataclass

from mixture.envs.presets import resolve


@dataclass(frozen=True)
class Level:
    name: str
    preset: str
    spread_period_s: float
    description: str

    @property
    def config(self):
        return resolve(self.preset)

    @property
    def rate(self) -> float:
        """The fire propagation rate ``f_p^s`` (spread ticks, and score points, per second)."""
        return 1.0 / self.spread_period_s

    def with_period(self, period_s: float | None) -> Level:
        if period_s is None:
            return self
        if not period_s > 0:
            raise ValueError(f"spread period must be > 0 seconds, got {period_s!r}")
        return Level(self.name, self.preset, float(period_s), self.description)

    def summary(self) -> str:
        c = self.config
        fov = 2 * c.vision + 1
        return (f"{self.name}: {c.map_size}x{c.map_size} map, FOV {fov}x{fov}, {c.teams['perception']} "
                f"quadcopters, {c.teams['action']} ground robots, {c.n_targets} initial fire(s), fire "
                f"spreads every {self.spread_period_s:g} s")


LEVELS: dict[str, Level] = {
    "practice": Level("practice", "fc-human-easy", 8.0, "practice round on the Easy map, slower fire"),
    "easy": Level("easy", "fc-human-easy", 5.0, "Table 2 row 1"),
    "moderate": Level("moderate", "fc-human-moderate", 6.0, "Table 2 row 2"),
    "hard": Level("hard", "fc-human-hard", 10.0, "Table 2 row 3"),
}


def get_level(level: str | Level) -> Level:
    if isinstance(level, Level):
        return level
    if level not in LEVELS:
        raise ValueError(f"unknown level {level!r}; allowed: {', '.join(LEVELS)}")
    return LEVELS[level]
