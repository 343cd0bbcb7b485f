"""Does MixTURE learn? Final IQM episode length across seeds vs the expert (Table 3) and vs the
original's BC+DC, on the 5x5 presets.

    python benchmarks/learning.py [--envs pp-5x5 pcp-5x5 fc-5x5] [--seeds 0 1 2] [--frames 2048000] [--fast]
                                  [--out runs/learning] [--group]

Each (env, seed) is a full `mixture train` run into ``--out``; with ``--group`` each env's seeds are one
`mixture train --seeds ...` run (trained together, vectorised; ``<out>/<algo>_<env>_seeds/seed_<k>``).
Rerunning skips finished runs and resumes killed ones. Prints one row per env (IQM of the seeds' final
evaluation, 100 episodes each) and a last JSON line. Target (issue 5): better than BC+DC everywhere and
within 1.25x of the expert.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mixture.training.plot import BC_DC_REFERENCE, EXPERT_REFERENCE, plot_runs
from mixture.training.stats import iqm


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", nargs="+", default=["pp-5x5", "pcp-5x5", "fc-5x5"])
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--frames", type=int, default=2_048_000, help="per run (the paper's easy budget)")
    p.add_argument("--algo", default="mixture")
    p.add_argument("--fast", action="store_true", help="use the --fast training profile")
    p.add_argument("--out", default="runs/learning")
    p.add_argument("--group", action="store_true", help="train each env's seeds together (--seeds)")
    args = p.parse_args()

    from mixture.cli import main as cli

    rows, runs = [], []
    for env in args.envs:
        if args.group:
            group = Path(args.out) / f"{args.algo}_{env}_seeds"
            seed_runs = [group / f"seed_{seed}" for seed in args.seeds]
            todo = [(group, ["--seeds", *map(str, args.seeds)], group / "checkpoints" / "group.pt")]
        else:
            seed_runs = [Path(args.out) / f"{args.algo}_{env}_s{seed}" for seed in args.seeds]
            todo = [(run, ["--seed", str(seed)], run / "checkpoints" / "last.pt")
                    for run, seed in zip(seed_runs, args.seeds)]
        runs += seed_runs
        for out, seed_args, ckpt in todo:
            done = all((r / "summary.json").exists()
                       and json.loads((r / "summary.json").read_text())["frames"] >= args.frames
                       for r in (seed_runs if args.group else [out]))
            if not done:
                argv = ["train", "--env", env, "--algo", args.algo, *seed_args, "--frames", str(args.frames),
                        "--out", str(out), "--no-progress"]
                if ckpt.exists():
                    argv.append("--resume")
                if args.fast:
                    argv.append("--fast")
                if cli(argv) != 0:
                    raise SystemExit(f"training failed: {' '.join(argv)}")
        finals = [json.loads((r / "summary.json").read_text())["episode_len_mean"] for r in seed_runs]
        score = iqm(finals)
        expert, bcdc = EXPERT_REFERENCE.get(env), BC_DC_REFERENCE.get(env)
        rows.append({"env": env, "iqm_episode_len": score, "seeds": finals, "expert": expert, "bc_dc": bcdc,
                     "ratio_to_expert": score / expert if expert else None,
                     "beats_bc_dc": score < bcdc if bcdc else None})
    print(f"{'env':<10} {'MixTURE IQM':>12} {'expert':>8} {'ratio':>6} {'BC+DC':>7}  seeds")
    for r in rows:
        print(f"{r['env']:<10} {r['iqm_episode_len']:>12.2f} {r['expert']:>8.3f} "
              f"{r['ratio_to_expert']:>6.2f} {r['bc_dc']:>7.2f}  {', '.join(f'{v:.2f}' for v in r['seeds'])}")
    plot_runs(runs, Path(args.out) / "learning.png")
    print(f"# curves: {Path(args.out) / 'learning.png'}")
    print("# reproduce: python benchmarks/learning.py " + " ".join(sys.argv[1:]))
    print(json.dumps({"benchmark": "learning", "frames": args.frames, "fast": args.fast, "group": args.group,
                      "rows": rows}))


if __name__ == "__main__":
    main()
