"""Env throughput with random actions: env-steps/s and agent-steps/s per preset and batch size.

    python benchmarks/env_throughput.py [--preset P ...] [--num-envs B ...] [--threads T] [--repeats R]

Each measurement steps the batched env with ``step_and_maybe_reset`` (what collectors call: TorchRL's
per-step bookkeeping and auto-reset included) on pre-drawn random actions, for enough steps to fill
~0.3 s, and reports the median of ``--repeats`` runs. Peak memory is the process's max RSS increase
measured in a fresh subprocess per (preset, B). The last line is a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time

import torch


def measure(preset: str, num_envs: int, repeats: int) -> dict:
    from mixture.envs import make

    env = make(preset, num_envs=num_envs, seed=0)
    gen = torch.Generator().manual_seed(0)
    n_pool = 16
    pools = {g: torch.randint(0, env.config.n_actions(g), (n_pool, num_envs, n), generator=gen)
             for g, n in zip(env.groups, env.sizes)}
    td = env.reset()

    def run(steps):
        nonlocal td
        for i in range(steps):
            for g in env.groups:
                td.set((g, "action"), pools[g][i % n_pool])
            _, td = env.step_and_maybe_reset(td)

    # Warm up for ~0.3 s (the first steps of a process pay for lazy initialisation and a cold allocator:
    # without this the first preset measured at B=1 read up to 1.5x slow), then size the runs.
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 0.3:
        run(5)
    t0 = time.perf_counter()
    run(10)
    per = (time.perf_counter() - t0) / 10
    steps = max(10, int(0.3 / per))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run(steps)
        times.append((time.perf_counter() - t0) / steps)
    step_s = statistics.median(times)
    return {"preset": preset, "num_envs": num_envs, "step_ms": step_s * 1e3,
            "env_steps_per_s": num_envs / step_s, "agent_steps_per_s": num_envs * env.n_agents / step_s}


def peak_memory_mib(preset: str, num_envs: int, threads: int) -> float:
    # ru_maxrss survives exec on Linux (a child of a big parent starts at the parent's size), so read the
    # peak of the child's own address space (VmHWM) where /proc has it.
    code = (
        f"import resource, torch, sys; torch.set_num_threads({threads})\n"
        "def peak_kib():\n"
        "    try:\n"
        "        for line in open('/proc/self/status'):\n"
        "            if line.startswith('VmHWM:'):\n"
        "                return int(line.split()[1])\n"
        "    except OSError:\n"
        "        pass\n"
        "    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "base = peak_kib()\n"
        "sys.path.insert(0, '.'); from benchmarks.env_throughput import measure\n"
        f"measure({preset!r}, {num_envs}, 1)\n"
        "print((peak_kib() - base) / 1024)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    from mixture.envs import list_presets

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", nargs="*", default=None)
    p.add_argument("--num-envs", nargs="*", type=int, default=[1, 64, 1024, 4096])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--no-memory", action="store_true", help="skip the peak-memory subprocesses")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    presets = args.preset or list_presets()
    rows = []
    print(f"# torch threads = {args.threads}; median of {args.repeats} runs")
    print(f"{'preset':<18} {'B':>5} {'step ms':>9} {'env-steps/s':>12} {'agent-steps/s':>14} {'peak MiB':>9}")
    for preset in presets:
        for b in args.num_envs:
            r = measure(preset, b, args.repeats)
            r["peak_mib"] = None if args.no_memory else peak_memory_mib(preset, b, args.threads)
            rows.append(r)
            mem = "-" if r["peak_mib"] is None else f"{r['peak_mib']:.0f}"
            print(f"{preset:<18} {b:>5} {r['step_ms']:>9.3f} {r['env_steps_per_s']:>12,.0f} "
                  f"{r['agent_steps_per_s']:>14,.0f} {mem:>9}", flush=True)
    cmd = "python benchmarks/env_throughput.py " + " ".join(sys.argv[1:])
    print(f"# reproduce: {cmd}")
    print(json.dumps({"benchmark": "env_throughput", "threads": args.threads, "rows": rows}))


if __name__ == "__main__":
    _ = resource  # used in the memory subprocess
    main()
