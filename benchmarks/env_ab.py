"""Interleaved A/B of env step time between two checkouts (this host's speed drifts too much between
hours for before/after numbers taken apart).

    git worktree add /tmp/base <old-commit>
    python benchmarks/env_ab.py --base /tmp/base [--new .] [--preset fc-10x10 pp-10x10] [--num-envs 1]
                                [--rounds 4]

Each round runs the base and then the new tree in a fresh subprocess (``sys.path`` puts the tree's
``mixture`` first), steps every preset with ``step_and_maybe_reset`` on random actions at one torch thread
and keeps the fastest of 5 repeats in process time; the report is the median over rounds and the ratio
new / base. Interleaving spreads the host's drift over both sides; a base-vs-base run reads within ~4 %.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

CODE = r'''
import json, sys, time, torch
torch.set_num_threads(1)
sys.path.insert(0, ROOT)
from mixture.envs import make
out = {}
for preset in PRESETS:
    env = make(preset, num_envs=NE, seed=0)
    gen = torch.Generator().manual_seed(0)
    pools = {g: torch.randint(0, env.config.n_actions(g), (16, NE, n), generator=gen)
             for g, n in zip(env.groups, env.sizes)}
    td = env.reset()
    def run(steps, td):
        for i in range(steps):
            for g in env.groups:
                td.set((g, "action"), pools[g][i % 16])
            _, td = env.step_and_maybe_reset(td)
        return td
    td = run(100, td)
    times = []
    for _ in range(5):
        t0 = time.process_time()
        td = run(STEPS, td)
        times.append((time.process_time() - t0) / STEPS * 1e3)
    out[preset] = min(times)
print(json.dumps(out))
'''


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--base", required=True, help="checkout of the old code (e.g. a git worktree)")
    p.add_argument("--new", default=".", help="checkout of the new code (default: this one)")
    p.add_argument("--preset", nargs="+", default=["pp-10x10", "pcp-10x10", "fc-10x10"])
    p.add_argument("--num-envs", type=int, default=1)
    p.add_argument("--rounds", type=int, default=4)
    args = p.parse_args()
    roots = {"base": os.path.abspath(args.base), "new": os.path.abspath(args.new)}
    steps = 600 if args.num_envs <= 16 else 30
    res = {k: {pr: [] for pr in args.preset} for k in roots}
    for _ in range(args.rounds):
        for k, root in roots.items():
            code = (CODE.replace("ROOT", repr(root)).replace("PRESETS", repr(args.preset))
                    .replace("NE", str(args.num_envs)).replace("STEPS", str(steps)))
            out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                 cwd=os.path.dirname(root) or "/")
            for pr, v in json.loads(out.stdout.strip().splitlines()[-1]).items():
                res[k][pr].append(v)
    print(f"# B={args.num_envs}, 1 thread, process time, median of {args.rounds} interleaved rounds")
    rows = []
    for pr in args.preset:
        b, n = statistics.median(res["base"][pr]), statistics.median(res["new"][pr])
        rows.append({"preset": pr, "base_ms": b, "new_ms": n, "ratio": n / b})
        print(f"{pr:<18} base {b:.3f} ms  new {n:.3f} ms  ratio {n / b:.2f}")
    print("# reproduce: python benchmarks/env_ab.py " + " ".join(sys.argv[1:]))
    print(json.dumps({"benchmark": "env_ab", "num_envs": args.num_envs, "rows": rows}))


if __name__ == "__main__":
    main()
