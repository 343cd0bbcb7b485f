"""Rebuild a study archive's run records from a report's ``runs.csv`` and ``curves.csv``, for runs whose
directories were lost with the machine they ran on (as runs/study5 was between 2026-12-18 and 2026-12-22).

    python scripts/restore_study_records.py docs/results --to docs/results/study5 \\
        --studies fig6-easy fig7 fig8 fig9 --profile fast

Each run listed in ``runs.csv`` gets ``seed_<k>/summary.json`` (its final ``episode_len_mean``,
``success_rate`` and ``train_time_s`` as reported, the budget's ``iterations``, and ``"restored_from"``) and
``seed_<k>/metrics.csv`` (its evaluations from ``curves.csv``: ``frames``, ``episode_len_mean``). There is no
``config.json``: the configuration is not in the report, so ``mixture study`` cannot check it (it trusts the
study's). Seeds of an arm that share one ``train_time_s`` trained as a group; the arm gets a group
``summary.json`` naming them, so a report counts their time once. Existing records are never overwritten.
Copy the result into a study directory with ``mixture study archive DEST --to runs/DIR``.
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import defaultdict
from pathlib import Path

from mixture.studies import get_study, select
from mixture.studies.runner import record_study, total_iterations, trial_config
from mixture.training.checkpoint import atomic_write_text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("report", help="a report directory holding runs.csv and curves.csv")
    ap.add_argument("--to", required=True, help="the archive to write")
    ap.add_argument("--studies", nargs="+", required=True, help="the studies those runs belong to")
    ap.add_argument("--profile", choices=["paper", "fast"], default=None)
    args = ap.parse_args(argv)
    src, dest = Path(args.report), Path(args.to)
    studies = [select(get_study(s), profile=args.profile) for s in args.studies]
    arms = {a.name: (s, a) for s in studies for a in s.arms}
    curves = defaultdict(list)
    with open(src / "curves.csv", newline="") as f:
        for r in csv.DictReader(f):
            curves[(r["preset"], r["arm"], int(r["seed"]))].append((int(r["frames"]), r["episode_len_mean"]))
    rows = list(csv.DictReader(open(src / "runs.csv", newline="")))
    times = defaultdict(lambda: defaultdict(list))
    written = 0
    for r in rows:
        preset, arm, seed = r["preset"], r["arm"], int(r["seed"])
        if arm not in arms:
            raise SystemExit(f"arm {arm!r} of runs.csv is in none of the studies {args.studies}")
        study, a = arms[arm]
        d = dest / preset / arm / f"seed_{seed}"
        if (d / "summary.json").exists():
            print(f"kept {d} (it exists)")
            continue
        cfg = trial_config(study, preset, a, seed, d)
        curve = curves[(preset, arm, seed)]  # in the order of the evaluations (offline methods: all at 0)
        d.mkdir(parents=True, exist_ok=True)
        atomic_write_text("frames,episode_len_mean\n" + "".join(f"{fr},{v}\n" for fr, v in curve),
                          d / "metrics.csv")
        summary = {"env": preset, "algo": cfg.algo, "seed": seed, "iterations": total_iterations(cfg),
                   "frames": curve[-1][0] if curve else None,
                   "episode_len_mean": float(r["episode_len_mean"]),
                   "success_rate": float(r["success_rate"]), "train_time_s": float(r["train_time_s"]),
                   "restored_from": f"{src / 'runs.csv'} and {src / 'curves.csv'}"}
        atomic_write_text(json.dumps(summary, indent=2), d / "summary.json")
        times[(preset, arm)][r["train_time_s"]].append(seed)
        written += 1
    for (preset, arm), by_time in times.items():
        for seeds in by_time.values():
            group = dest / preset / arm / "summary.json"
            if len(seeds) > 1 and not group.exists():
                atomic_write_text(json.dumps({"seeds": sorted(seeds), "restored_from": str(src / "runs.csv")},
                                             indent=2), group)
    for study in studies:
        record_study(study, dest)
    print(f"restored {written} runs into {dest}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
