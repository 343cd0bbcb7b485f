"""Time and profile the PPO minibatch steps of one iteration for a group of S seeds (or one seed).

Builds the real trainer (the paper profile of ``mixture train``, one PPO epoch, 1 thread), runs one
iteration as a warm-up, then in the next iteration times ``--steps`` minibatch steps of the policy update
without the profiler (the epoch's advantage pass and gather included), and in the iteration after that
profiles as many with ``torch.profiler`` (self CPU time per op). Steps are the unit of the seeds-in-parallel
targets in docs/performance.md: the update is nearly all of a paper-profile iteration.

    python benchmarks/update_profile.py --seeds 1 --steps 64
    python benchmarks/update_profile.py --seeds 8 --steps 64
    python benchmarks/update_profile.py --seeds 1 --steps 8 --segments-per-minibatch 64   # one set of weights
    python benchmarks/update_profile.py --seeds 4 --steps 32 --shapes   # + matrix products by input shape

Prints the ms per step, the op table and a last JSON line. Nothing else should run on the machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time

import torch
from torch.profiler import ProfilerActivity, profile


class _Stop(Exception):
    pass


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="fc-5x5")
    p.add_argument("--algo", default="mixture")
    p.add_argument("--seeds", type=int, default=1, help="group size S")
    p.add_argument("--steps", type=int, default=64, help="minibatch steps timed / profiled")
    p.add_argument("--rows", type=int, default=25, help="rows of the op table")
    p.add_argument("--shapes", action="store_true",
                   help="also print the matrix products grouped by input shape (which GEMMs the time is in)")
    p.add_argument("--segments-per-minibatch", type=int, default=None,
                   help="minibatch size (default: the paper profile's, 8 on 5x5); e.g. 64 for one seed gives "
                        "the work of an 8-seed group's step in one set of weights (the no-vmap floor)")
    args = p.parse_args()

    from mixture.cli import build_parser
    from mixture.cli.train import config_from_args
    from mixture.training.trainer import Trainer

    argv = ["train", "--env", args.env, "--algo", args.algo, "--iterations", "5", "--eval-every", "1000000",
            "--eval-episodes", "8", "--threads", "1", "--ppo-epochs", "1"]
    if args.segments_per_minibatch:
        argv += ["--segments-per-minibatch", str(args.segments_per_minibatch)]
    cfg, _ = config_from_args(build_parser().parse_args(argv))
    cfg = dataclasses.replace(cfg, checkpoint_every=10**6)
    torch.set_num_threads(1)
    tr = Trainer(cfg, tempfile.mkdtemp(), seeds=list(range(args.seeds)) if args.seeds > 1 else None)
    tr.train_iteration()  # warm-up

    count = {"n": 0}
    step, update = tr._step, tr._update_policy

    def limited_step(total, where="policy update"):
        count["n"] += 1
        out = step(total, where)
        if count["n"] >= args.steps:
            raise _Stop
        return out

    res: dict = {}

    def measured_update(data):
        count["n"] = 0
        if "plain_s" not in res:
            t0 = time.perf_counter()
            try:
                update(data)
            except _Stop:
                pass
            res["plain_s"] = (time.perf_counter() - t0) / count["n"]
        else:
            with profile(activities=[ProfilerActivity.CPU], record_shapes=args.shapes) as prof:
                try:
                    update(data)
                except _Stop:
                    pass
            res["prof"] = prof
        raise _Stop

    tr._step, tr._update_policy = limited_step, measured_update
    for _ in range(2):
        try:
            tr.train_iteration()
        except _Stop:
            pass
    events = res["prof"].key_averages()
    mb = cfg.segments_per_minibatch
    print(f"# {args.algo} on {args.env}, S = {args.seeds}, {mb} segments a minibatch: "
          f"{res['plain_s'] * 1e3:.1f} ms per minibatch step (unprofiled, {args.steps} steps)")
    print(events.table(sort_by="self_cpu_time_total", row_limit=args.rows, max_name_column_width=50))
    if args.shapes:
        rows = [e for e in res["prof"].key_averages(group_by_input_shape=True)
                if e.key in ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm")]
        rows.sort(key=lambda e: -e.self_cpu_time_total)
        print("# matrix products by input shape: self ms per step, calls per step, shapes")
        for e in rows[: args.rows]:
            ms, calls = e.self_cpu_time_total / 1e3 / args.steps, e.count / args.steps
            print(f"{ms:8.2f} ms {calls:6.1f}  {e.key:14s} {e.input_shapes}")
    matmul = sum(e.self_cpu_time_total for e in events if e.key in ("aten::mm", "aten::addmm", "aten::bmm",
                                                                      "aten::baddbmm"))
    total = sum(e.self_cpu_time_total for e in events)
    print("# reproduce: python benchmarks/update_profile.py " + " ".join(sys.argv[1:]))
    print(json.dumps({"benchmark": "update_profile", "env": args.env, "algo": args.algo, "seeds": args.seeds,
                      "segments_per_minibatch": mb, "steps": args.steps, "ms_per_step": res["plain_s"] * 1e3,
                      "profiled_matmul_ms_per_step": matmul / 1e3 / args.steps,
                      "profiled_total_ms_per_step": total / 1e3 / args.steps}))


if __name__ == "__main__":
    main()
