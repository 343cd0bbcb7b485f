"""Expert fidelity and speed: our experts' mean episode length on the nine Table-1 presets beside the
paper's Table 3, and demonstration throughput.

    python benchmarks/expert_table.py                    # 1000 episodes (200 for fc-20x20), the bar
    python benchmarks/expert_table.py --episodes 100     # quick check (fc-20x20 gets min(N, 200))

Fidelity bar: |mean / paper - 1| <= 4 % on all nine presets. Speed target: 10,000 demonstration timesteps
(expert + env, batched) in <= 10 s for the 5x5 and 10x10 presets and <= 60 s for 20x20, on one thread.
The last line is a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import torch

from mixture.experts.evaluate import episode_lengths, throughput

#: Paper Table 3 (mean, std) in steps; FC rows are the 1-fire configuration
#: (docs/original.md#expert-performance).
PAPER = {
    "pp-5x5": (8.573, 2.175), "pp-10x10": (12.221, 3.017), "pp-20x20": (24.915, 5.512),
    "pcp-5x5": (9.677, 2.628), "pcp-10x10": (14.763, 3.858), "pcp-20x20": (27.701, 6.617),
    "fc-5x5": (14.439, 8.712), "fc-10x10": (16.160, 8.247), "fc-20x20": (24.213, 13.721),
}
TOLERANCE = 0.04
SPEED_LIMIT_S = {"5x5": 10.0, "10x10": 10.0, "20x20": 60.0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=1000, help="episodes per preset (fc-20x20: min(N, 200))")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variant", default="original", choices=("original", "corrected"))
    ap.add_argument("--presets", nargs="*", default=list(PAPER))
    ap.add_argument("--timesteps", type=int, default=10_000, help="demo timesteps timed per preset (0: skip)")
    ap.add_argument("--num-envs", type=int, default=64, help="envs simulated together for the speed test")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)  # deliberate: the 2-core box; numpy/scipy work is single-threaded as well

    rows = []
    print(f"{'preset':<10} {'episodes':>8} {'ours':>16} {'paper':>16} {'rel.err':>8} {'ok':>3} "
          f"{'ts/s':>8} {'10k ts (s)':>10}")
    for preset in args.presets:
        n = min(args.episodes, 200) if preset == "fc-20x20" else args.episodes
        t0 = time.perf_counter()
        lengths, won = episode_lengths(preset, n, seed=args.seed, variant=args.variant, return_won=True)
        eval_s = time.perf_counter() - t0
        mean, std = float(lengths.mean()), float(lengths.std(ddof=1))
        pm, ps = PAPER[preset]
        rel = mean / pm - 1
        speed = throughput(preset, args.timesteps, num_envs=args.num_envs, seed=args.seed,
                           variant=args.variant) if args.timesteps else None
        row = {"preset": preset, "episodes": n, "mean": round(mean, 3), "std": round(std, 3),
               "sem": round(std / n ** 0.5, 3), "paper_mean": pm, "paper_std": ps, "rel_err": round(rel, 4),
               "within_4pct": abs(rel) <= TOLERANCE, "success_rate": round(float(won.mean()), 4),
               "eval_seconds": round(eval_s, 2)}
        if speed:
            size = preset.split("-")[1]
            s10k = speed["seconds"] * 10_000 / speed["timesteps"]
            row.update(timesteps_per_s=round(speed["timesteps_per_s"], 1), seconds_per_10k=round(s10k, 2),
                       expert_share=round(speed["expert_seconds"] / speed["seconds"], 3),
                       speed_ok=s10k <= SPEED_LIMIT_S[size])
        rows.append(row)
        sp = f"{row['timesteps_per_s']:>8.0f} {row['seconds_per_10k']:>10.2f}" if speed else ""
        print(f"{preset:<10} {n:>8} {mean:>7.3f} ± {std:<6.3f} {pm:>7.3f} ± {ps:<6.3f} {100 * rel:>+7.2f}% "
              f"{'yes' if row['within_4pct'] else 'NO':>3} {sp}", flush=True)
    summary = {
        "benchmark": "expert_table", "variant": args.variant, "seed": args.seed, "threads": 1,
        "num_envs_speed": args.num_envs, "machine": platform.processor() or platform.machine(),
        "all_within_4pct": all(r["within_4pct"] for r in rows),
        "all_speed_ok": all(r.get("speed_ok", True) for r in rows),
        "rows": rows,
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
