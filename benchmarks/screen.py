"""Screen training variants on one preset: each variant is ``mixture train`` flags added to a common base.

    python benchmarks/screen.py --env fc-10x10 --base "--fast --ppo-epochs 1 --threads 1" \\
        --variant base= --variant bc1="--bc-coef 1" --seeds 0 --out runs/screen_fc10

Runs one variant x seed after another (one heavy job: pin it to a core with ``--threads 1``); rerunning
skips finished runs and resumes killed ones (``--resume``). Each finished run's last checkpoint is evaluated
on ``--episodes`` sampled episodes (``mixture eval RUN --checkpoint last``; the JSON is kept as
``RUN/eval_last_<episodes>.json``). Prints one row per variant (mean over seeds of the final
evaluation, each seed's value, success rate) and a last JSON line.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import shlex
import sys
from pathlib import Path


def parse_variant(text: str) -> tuple[str, list[str]]:
    name, sep, flags = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"--variant must be NAME=FLAGS (FLAGS may be empty); got {text!r}")
    return name, shlex.split(flags)


def run_variant(cli, env: str, algo: str, run: Path, seed: int, flags: list[str]) -> None:
    """Train ``run`` to the end of its budget (resuming it when a checkpoint exists)."""
    if (run / "summary.json").exists():  # written once, at the end of the budget
        return
    argv = ["train", "--env", env, "--algo", algo, "--seed", str(seed), "--out", str(run), "--no-progress",
            *flags]
    if (run / "checkpoints" / "last.pt").exists():
        argv.append("--resume")
    print("#", "mixture", " ".join(shlex.quote(a) for a in argv), flush=True)
    if cli(argv) != 0:
        raise SystemExit(f"training failed: {' '.join(argv)}")


def evaluate_last(cli, run: Path, episodes: int) -> dict:
    path = run / f"eval_last_{episodes}.json"
    if not path.exists():
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            if cli(["eval", str(run), "--episodes", str(episodes), "--checkpoint", "last"]) != 0:
                raise SystemExit(f"evaluation failed: {run}")
        result = json.loads(buf.getvalue().strip().splitlines()[-1])
        path.write_text(json.dumps(result, indent=2))
    return json.loads(path.read_text())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", required=True)
    p.add_argument("--algo", default="mixture")
    p.add_argument("--base", default="", help="flags every variant gets (one string)")
    p.add_argument("--variant", type=parse_variant, action="append", required=True,
                   help="NAME=FLAGS, repeatable; FLAGS are added after --base (a variant may set --algo)")
    p.add_argument("--seeds", nargs="+", type=int, default=[0])
    p.add_argument("--episodes", type=int, default=1000, help="episodes of the final evaluation")
    p.add_argument("--out", required=True)
    args = p.parse_args()

    from mixture.cli import main as cli

    base = shlex.split(args.base)
    rows = []
    for name, flags in args.variant:
        algo = args.algo
        if "--algo" in flags:
            i = flags.index("--algo")
            algo, flags = flags[i + 1], flags[:i] + flags[i + 2:]
        finals = []
        for seed in args.seeds:
            run = Path(args.out) / f"{name}_s{seed}"
            run_variant(cli, args.env, algo, run, seed, base + flags)
            ev = evaluate_last(cli, run, args.episodes)
            summary = json.loads((run / "summary.json").read_text())
            finals.append({"seed": seed, "episode_len_mean": ev["episode_len_mean"],
                           "episode_len_std": ev["episode_len_std"], "success_rate": ev["success_rate"],
                           "frames": summary["frames"], "train_time_s": summary["train_time_s"]})
            print(f"{name} seed {seed}: {ev['episode_len_mean']:.2f} ± {ev['episode_len_std']:.2f} "
                  f"success {ev['success_rate']:.2f} ({summary['frames']} frames, "
                  f"{summary['train_time_s']:.0f} s)", flush=True)
        mean = sum(f["episode_len_mean"] for f in finals) / len(finals)
        rows.append({"variant": name, "algo": algo, "flags": " ".join(base + flags), "mean": mean,
                     "runs": finals})
    print(f"{'variant':<16} {'mean':>7}  seeds (episode length, success)")
    for r in rows:
        seeds = ", ".join(f"{f['episode_len_mean']:.2f} ({f['success_rate']:.2f})" for f in r["runs"])
        print(f"{r['variant']:<16} {r['mean']:>7.2f}  {seeds}")
    print("# reproduce: python benchmarks/screen.py " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    print(json.dumps({"benchmark": "screen", "env": args.env, "episodes": args.episodes, "rows": rows}))


if __name__ == "__main__":
    main()
