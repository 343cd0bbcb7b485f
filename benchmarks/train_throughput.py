"""End-to-end training throughput of `mixture` on a preset, with the time breakdown.

    python benchmarks/train_throughput.py [--env fc-5x5] [--iterations 5] [--fast] [--threads T]
                                          [--ppo-epochs E] [--num-envs N]
                                          [--seeds 1 2 4 8 --repeats 3 [--floor] [--group-threads T]]

Runs the real trainer (paper hyper-parameters, or the ``--fast`` profile of ``mixture train --fast``) for a
few iterations after one warm-up iteration and reports env-steps/s over the training iterations (collect +
rewards + discriminator + PPO/BC/MIM; evaluation excluded) and where the time goes. Last line: JSON.

``--seeds S1 S2 ...`` measures groups of S seeds trained together (``mixture train --seeds``): each group
size runs in its own process (so its peak RSS is its own), interleaved with an S = 1 baseline in the same
sitting, ``--repeats`` times; the table gives the median aggregate env-steps/s (all seeds' frames over the
wall time), its ratio to the median S = 1 figure, and the peak RSS. With ``--floor`` each group is also
compared with its floor: one seed with S times the envs, frames, segments per minibatch and discriminator
batch (the group's arithmetic under one set of weights, the best any grouping of S seeds can do). With
``--group-threads T`` the groups (and floors) run with T torch threads while the S = 1 baseline keeps
``--threads``; one S = 1 run at T threads is then added before each group ("1 @T"), so the table shows
whether T threads would help a solo run as well (the ratios are always to the S = 1 run at ``--threads``).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import time

import torch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="fc-5x5")
    p.add_argument("--algo", default="mixture")
    p.add_argument("--iterations", type=int, default=5)
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: 1, 2 with --fast)")
    p.add_argument("--fast", action="store_true")
    p.add_argument("--width", type=int, default=None)
    p.add_argument("--ppo-epochs", type=int, default=None, help="override the profile's PPO epochs")
    p.add_argument("--num-envs", type=int, default=None, help="override the profile's parallel envs")
    p.add_argument("--seeds", type=int, nargs="+", default=None, metavar="S",
                   help="group sizes to compare with S = 1 (each in its own process, interleaved)")
    p.add_argument("--repeats", type=int, default=3, help="with --seeds: measurements per group size")
    p.add_argument("--floor", action="store_true",
                   help="with --seeds: also measure each group's floor, one seed with S times the batch")
    p.add_argument("--group-threads", type=int, default=None, metavar="T",
                   help="with --seeds: torch threads for the groups and floors (the S = 1 baseline keeps "
                        "--threads) and one extra S = 1 run at T threads before each group")
    p.add_argument("--group-size", type=int, default=1, help=argparse.SUPPRESS)  # one measurement
    p.add_argument("--batch-scale", type=int, default=1, help=argparse.SUPPRESS)  # one floor measurement
    args = p.parse_args()
    if args.seeds:
        return compare_groups(args)

    import dataclasses

    from mixture.cli import build_parser
    from mixture.cli.train import config_from_args
    from mixture.training.trainer import Trainer

    # The same configuration ``mixture train`` builds (``--fast`` included), evaluation and checkpoints off.
    argv = ["train", "--env", args.env, "--algo", args.algo, "--iterations", str(args.iterations + 1),
            "--eval-every", str(10**6), "--eval-episodes", "8"]
    if args.threads is not None:
        argv += ["--threads", str(args.threads)]
    if args.width:
        argv += ["--width", str(args.width)]
    if args.ppo_epochs:
        argv += ["--ppo-epochs", str(args.ppo_epochs)]
    if args.num_envs:
        argv += ["--num-envs", str(args.num_envs)]
    if args.fast:
        argv.append("--fast")
    cfg, _ = config_from_args(build_parser().parse_args(argv))
    cfg = dataclasses.replace(cfg, checkpoint_every=10**6)
    if args.batch_scale > 1:
        # The floor of a group of K seeds: the same arithmetic per gradient step under one set of weights --
        # K times the envs, frames, segments per minibatch and discriminator batch, so the same number of
        # collector steps, discriminator steps and PPO/BC steps as the group, each K times as large.
        k = args.batch_scale
        cfg = dataclasses.replace(cfg, num_envs=k * cfg.num_envs, frames_per_batch=k * cfg.frames_per_batch,
                                  segments_per_minibatch=k * cfg.segments_per_minibatch,
                                  discriminator_batch=k * cfg.discriminator_batch)
    torch.set_num_threads(cfg.threads)
    with tempfile.TemporaryDirectory() as tmp:
        tr = Trainer(cfg, tmp, seeds=list(range(args.group_size)) if args.group_size > 1 else None)
        tr.train_iteration()  # warm-up
        tr.timings = dict.fromkeys(tr.timings, 0.0)
        t0, f0 = time.perf_counter(), tr.frames
        for _ in range(args.iterations):
            tr.train_iteration()
            tr.iteration += 1
        wall = time.perf_counter() - t0
    frames = (tr.frames - f0) * args.group_size
    t = tr.timings
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"# {args.algo} on {args.env}: {frames} frames in {wall:.2f} s, threads={cfg.threads}, "
          f"width={cfg.width}, envs={cfg.num_envs}, frames/iter={cfg.frames_per_batch}, "
          f"segments/minibatch={cfg.segments_per_minibatch}, PPO epochs={cfg.ppo_epochs}, "
          f"seeds={args.group_size}, batch scale={args.batch_scale}"
          f"{' (fast profile)' if args.fast else ''}")
    print(f"{'env-steps/s':>12} {'collect s':>10} {'discr. s':>9} {'PPO+BC+MIM s':>13} {'peak RSS MiB':>13}")
    print(f"{frames / wall:>12,.0f} {t['collect']:>10.2f} {t['discriminator']:>9.2f} {t['policy']:>13.2f} "
          f"{rss:>13.0f}")
    print("# reproduce: python benchmarks/train_throughput.py " + " ".join(sys.argv[1:]))
    print(json.dumps({"benchmark": "train_throughput", "env": args.env, "algo": args.algo, "fast": args.fast,
                      "threads": cfg.threads, "frames": frames, "seconds": wall,
                      "env_steps_per_s": frames / wall, "breakdown_s": t, "peak_rss_mib": rss,
                      "width": cfg.width, "ppo_epochs": cfg.ppo_epochs, "seeds": args.group_size,
                      "batch_scale": args.batch_scale}))


def _without(argv: list[str], flag: str, nargs: int | None) -> tuple[list[str], list[str]]:
    """``argv`` without ``flag`` and its ``nargs`` values (``None``: every value up to the next ``--``
    option), and the removed part (``[]`` if ``flag`` is absent)."""
    if flag not in argv:
        return list(argv), []
    i = argv.index(flag)
    j = i + 1
    if nargs is None:
        while j < len(argv) and not argv[j].startswith("--"):
            j += 1
    else:
        j += nargs
    return argv[:i] + argv[j:], argv[i:j]


def compare_groups(args) -> None:
    """Each group size in ``args.seeds`` against S = 1, interleaved, ``args.repeats`` times (subprocesses)."""
    import statistics
    import subprocess

    base, _ = _without(sys.argv[1:], "--seeds", None)
    base, _ = _without(base, "--repeats", 1)
    base, _ = _without(base, "--floor", 0)
    base, _ = _without(base, "--group-threads", 1)
    solo_threads: list[str] = []
    if args.group_threads is not None:
        base, solo_threads = _without(base, "--threads", 1)
    gt = ["--threads", str(args.group_threads)] if args.group_threads is not None else solo_threads
    sizes = sorted(set(args.seeds) - {1})
    # keys: "S" for a group of S seeds, "floor S" for one seed with S times the batch (``--floor``)
    kinds = []  # interleaved: S = 1 before each group (and its floor), every repeat
    for size in sizes:
        kinds.append(("1", ["--group-size", "1", *solo_threads]))
        if args.group_threads is not None:
            kinds.append((f"1 @{args.group_threads}", ["--group-size", "1", *gt]))
        kinds.append((str(size), ["--group-size", str(size), *gt]))
        if args.floor:
            kinds.append((f"floor {size}", ["--batch-scale", str(size), *gt]))
    runs: dict[str, list[dict]] = {name: [] for name, _ in kinds}
    for r in range(args.repeats):
        for name, extra in kinds:
            out = subprocess.run([sys.executable, __file__, *base, *extra],
                                 capture_output=True, text=True, check=True).stdout
            runs[name].append(json.loads(out.strip().splitlines()[-1]))
            rate = runs[name][-1]["env_steps_per_s"]
            print(f"# repeat {r + 1} S={name}: {rate:,.0f} env-steps/s", flush=True)
    med = {s: statistics.median(x["env_steps_per_s"] for x in v) for s, v in runs.items()}
    rss = {s: max(x["peak_rss_mib"] for x in v) for s, v in runs.items()}
    print(f"# {args.env} {'--fast' if args.fast else 'paper profile'}, medians of {args.repeats}"
          + ("; 'floor S': one seed with S times the envs, frames and minibatches" if args.floor else "")
          + (f"; groups at {args.group_threads} threads ('1 @T': one seed at T threads)"
             if args.group_threads is not None else ""))
    # where each kind's time goes: median seconds per training iteration of each phase (all seeds together)
    phases = ("collect", "discriminator", "policy")
    split = {s: {ph: statistics.median(x["breakdown_s"].get(ph, 0.0) for x in v) / args.iterations
                 for ph in phases} for s, v in runs.items()}
    print(f"{'S':>8} {'aggregate env-steps/s':>22} {'x S=1':>6} {'peak RSS MiB':>13} "
          f"{'collect s/it':>13} {'discr. s/it':>12} {'PPO+BC+MIM s/it':>16}")
    for s in runs:
        print(f"{s:>8} {med[s]:>22,.0f} {med[s] / med['1']:>6.2f} {rss[s]:>13.0f} "
              f"{split[s]['collect']:>13.2f} {split[s]['discriminator']:>12.2f} {split[s]['policy']:>16.2f}")
    print("# reproduce: python benchmarks/train_throughput.py " + " ".join(sys.argv[1:]))
    print(json.dumps({"benchmark": "train_throughput_seeds", "env": args.env, "fast": args.fast,
                      "repeats": args.repeats, "group_threads": args.group_threads,
                      "median_env_steps_per_s": med, "peak_rss_mib": rss,
                      "median_seconds_per_iteration": split,
                      "speedup": {s: med[s] / med["1"] for s in med}}))


if __name__ == "__main__":
    main()
