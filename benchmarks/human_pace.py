"""The game's pace, measured: win rates of the fair synthetic player per level, condition, spread period and
key interval.

Each game is played by :class:`mixture.human.autopilot.FairPlayer` (it sees only what the screen shows a
person) through the game's own code on a simulated clock (:func:`mixture.human.autopilot.simulate`), one key
every ``--intervals`` seconds. Game ``i`` of a setting uses env seed ``--seed + i`` and player seed ``i``, so
every setting plays the same placements. Win rates come with a 95 % Wilson interval. ``--periods`` takes
``LEVEL:CONDITION=P1,P2,...`` items (default: the game's defaults only).

Reproduce the table of docs/human_game.md::

    python benchmarks/human_pace.py --games 40 --intervals 0.6 0.8 1.0                # the defaults
    python benchmarks/human_pace.py --games 30 --intervals 0.6 0.8 \\
        --periods moderate:nocomm=6,8,10,12 moderate:withcomm=15,20,25,30            # a period grid

Prints a table, the command, and a last JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time

from mixture.errors import InputError


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion ``k / n``."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def parse_periods(items: list[str]) -> dict[tuple[str, str], list[float]]:
    """``["moderate:nocomm=6,8"]`` -> ``{("moderate", "nocomm"): [6.0, 8.0]}`` (errors name the item)."""
    from mixture.human.game import CONDITIONS
    from mixture.human.levels import LEVELS

    out = {}
    for item in items:
        try:
            where, values = item.split("=")
            level, cond = where.split(":")
            periods = [float(v) for v in values.split(",")]
        except ValueError:
            raise InputError(f"--periods item {item!r}: expected LEVEL:CONDITION=P1,P2,...") from None
        if level not in LEVELS or cond not in CONDITIONS:
            raise InputError(f"--periods item {item!r}: level must be one of {', '.join(LEVELS)} and "
                             f"condition one of {', '.join(CONDITIONS)}")
        out[(level, cond)] = periods
    return out


def measure(level: str, condition: str, period: float, interval: float, games: int, seed: int,
            noise: float) -> dict:
    from mixture.human.autopilot import simulate

    wins, times, rounds, scores = 0, [], [], []
    for i in range(games):
        g = simulate(level, condition, key_interval_s=interval, noise=noise, seed=seed + i, player_seed=i,
                     spread_period_s=period)
        wins += g.outcome == "win"
        times.append(g.elapsed())
        rounds.append(g.rounds_played)
        scores.append(g.final_score)
    lo, hi = wilson(wins, games)
    return {"level": level, "condition": condition, "spread_period_s": period, "key_interval_s": interval,
            "noise": noise, "games": games, "wins": wins, "win_rate": wins / games, "ci95": [lo, hi],
            "median_time_s": statistics.median(times), "mean_rounds": statistics.fmean(rounds),
            "mean_final_score": statistics.fmean(scores),
            "rounds_per_spread": statistics.fmean(rounds) / max(1e-9, statistics.fmean(times) / period)}


def main(argv=None) -> int:
    from mixture.human.game import CONDITIONS
    from mixture.human.levels import LEVELS, get_level

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--levels", nargs="*", default=list(LEVELS), choices=list(LEVELS))
    p.add_argument("--modes", nargs="*", default=list(CONDITIONS), choices=list(CONDITIONS))
    p.add_argument("--intervals", nargs="*", type=float, default=[0.6, 0.8, 1.0], help="seconds per key")
    p.add_argument("--periods", nargs="*", default=[], help="LEVEL:CONDITION=P1,P2,... (default: the game's)")
    p.add_argument("--games", type=int, default=40, help="games per setting")
    p.add_argument("--noise", type=float, default=0.0, help="probability of a random key (a slip)")
    p.add_argument("--seed", type=int, default=1000, help="env seed of the first game of every setting")
    args = p.parse_args(argv)
    grid = parse_periods(args.periods)
    rows = []
    hdr = (f"{'level':<9} {'condition':<9} {'period s':>8} {'s/key':>5} {'games':>5} {'wins':>5} "
           f"{'win rate':>8} {'95% CI':>13} {'median s':>8} {'rounds':>6} {'rounds/spread':>13} "
           f"{'wall s':>6}")
    print(hdr)
    print("-" * len(hdr))
    for level in args.levels:
        for cond in args.modes:
            periods = grid.get((level, cond)) or [get_level(level).for_condition(cond).spread_period_s]
            for period in periods:
                for interval in args.intervals:
                    t0 = time.perf_counter()
                    r = measure(level, cond, period, interval, args.games, args.seed, args.noise)
                    r["wall_s"] = time.perf_counter() - t0
                    rows.append(r)
                    print(f"{level:<9} {cond:<9} {period:>8g} {interval:>5g} {r['games']:>5} {r['wins']:>5} "
                          f"{r['win_rate']:>8.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}] "
                          f"{r['median_time_s']:>8.0f} {r['mean_rounds']:>6.1f} "
                          f"{r['rounds_per_spread']:>13.2f} {r['wall_s']:>6.1f}", flush=True)
    print("command: python benchmarks/human_pace.py " + " ".join(sys.argv[1:] if argv is None else argv))
    print(json.dumps({"benchmark": "human_pace", "noise": args.noise, "rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
