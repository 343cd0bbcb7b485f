"""Demonstration throughput: seconds to generate 10,000 expert timesteps for every preset.

Target (issue 3): <= 10 s for every 5x5 and 10x10 preset, <= 60 s for 20x20, on a 2-core CPU with one
torch thread. Whole episodes are generated with ``mixture.data.generate_demos`` (vectorised envs, the
scripted expert when ``mixture.experts`` provides it); ``--comm-size 26`` also times the K-means
communication heuristic applied to the same episodes.

Reproduce::

    python benchmarks/demo_throughput.py                 # every preset, 10,000 timesteps, seed 0
    python benchmarks/demo_throughput.py --comm-size 26  # + the K-means messages

Prints a table, the command, and a last JSON line.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import torch


def _target(preset: str) -> float | None:
    from mixture.envs import resolve

    n = resolve(preset).map_size
    if n <= 10:
        return 10.0
    if n <= 20:
        return 60.0
    return None


def main(argv=None) -> int:
    from mixture.data import episode_lengths, generate_demos
    from mixture.data.demos import demo_metadata
    from mixture.data.kmeans_comm import add_comm
    from mixture.envs import list_presets, resolve

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--presets", nargs="*", default=None, help="default: every preset")
    p.add_argument("--timesteps", type=int, default=10_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--comm-size", type=int, default=None, help="also time the K-means messages")
    p.add_argument("--num-envs", type=int, default=None, help="default: generate_demos' choice")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    presets = args.presets or list_presets()

    rows = []
    hdr = (f"{'preset':<18} {'expert':<18} {'envs':>4} {'episodes':>8} {'steps':>6} {'len mean±std':>14} "
           f"{'gen s':>6} {'steps/s':>8} {'target':>6}  ok" + ("  kmeans s" if args.comm_size else ""))
    print(hdr)
    print("-" * len(hdr))
    for preset in presets:
        t0 = time.perf_counter()
        td = generate_demos(preset, args.timesteps, seed=args.seed, num_envs=args.num_envs)
        gen_s = time.perf_counter() - t0
        meta = demo_metadata(td)
        lengths = episode_lengths(td).to(torch.float64)
        km_s = None
        if args.comm_size:
            t0 = time.perf_counter()
            add_comm(td, resolve(preset), args.comm_size, seed=args.seed)
            km_s = time.perf_counter() - t0
        target = _target(preset)
        ok = target is None or gen_s <= target
        row = {
            "preset": preset, "expert": meta["expert"]["name"], "variant": meta["expert"]["variant"],
            "num_envs": meta["num_envs"], "episodes": int(lengths.numel()), "transitions": int(td.shape[0]),
            "len_mean": round(float(lengths.mean()), 3),
            "len_std": round(float(lengths.std(unbiased=False)), 3),
            "seconds": round(gen_s, 3), "steps_per_s": round(td.shape[0] / gen_s, 1), "target_s": target,
            "ok": ok, "kmeans_seconds": None if km_s is None else round(km_s, 3),
        }
        rows.append(row)
        line = (f"{preset:<18} {row['expert']:<18} {row['num_envs']:>4} {row['episodes']:>8} "
                f"{row['transitions']:>6} {row['len_mean']:>7.3f}±{row['len_std']:<6.3f} {gen_s:>6.2f} "
                f"{row['steps_per_s']:>8.0f} {target if target else '-':>6}  {'yes' if ok else 'NO'}")
        if km_s is not None:
            line += f"  {km_s:>8.2f}"
        print(line, flush=True)
    cmd = "python benchmarks/demo_throughput.py " + " ".join(sys.argv[1:] if argv is None else argv)
    print(f"\nreproduce: {cmd.strip()}")
    print(f"machine: {platform.processor() or platform.machine()}, torch threads {args.threads}, "
          f"torch {torch.__version__}")
    print(json.dumps({"benchmark": "demo_throughput", "timesteps": args.timesteps, "seed": args.seed,
                      "comm_size": args.comm_size, "threads": args.threads,
                      "all_ok": all(r["ok"] for r in rows), "rows": rows}))
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
