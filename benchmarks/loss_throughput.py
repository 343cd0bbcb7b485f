"""Forward + backward time of ``MixTURELoss`` on one 4096-frame batch cut into 8-step segments.

Reproduce:  python benchmarks/loss_throughput.py            (add --reps N, --configs fc-5x5, --quick)

Configurations (docs/original.md#per-difficulty-settings): FC 5x5 at width 64 and FC 10x10 at width 256, each
measured with 1 and 2 intra-op threads. Variants:

* ``full``  — attention comm + attention MIM + online BC + mixed discriminator: every term on; the
  policy batch is 512 segments x 8 steps (4096 frames) and the BC batch another 512 x 8 demo segments;
* ``easy``  — the paper's 5x5 MixTURE (concatenation channel + MLP MIM, lambda_MIM 0.1, no BC);
* ``trainer`` — exactly what ``mixture train --env fc-5x5`` calls per minibatch: attention comm +
  attention MIM + online BC (lambda 0.1), modules built with ``validate=False`` as the trainer builds them,
  the discriminator left out (the trainer updates it in its own loop).

Per-minibatch rows (``--minibatch 8 32``): the trainer calls the loss on minibatches of 8 (easy) or 32
(medium / hard) segments x 8 steps (plus as many demo segments in ``full``), so the fixed cost per call
matters as much as the FLOPs; those rows time one such call (``segments`` column), median of more reps.
Every row reports the median wall time and the median ``time.process_time`` (CPU time of this process,
less sensitive to other jobs on a shared machine).

Prints a table and, as the last line, a JSON record. Target: < 60 ms for FC 5x5 at one thread.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import torch
from tensordict import TensorDict

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mixture.envs.presets import resolve  # noqa: E402
from mixture.modules import (  # noqa: E402
    AgentGroups,
    make_critic,
    make_discriminator,
    make_mim_decoder,
    make_policy,
)
from mixture.objectives import MixTURELoss  # noqa: E402

VARIANTS = {
    "full": dict(comm="attention", mim="attention", bc_coef=10**-0.5, mim_coef=0.01),
    "easy": dict(comm="concat", mim="mlp", bc_coef=0.0, mim_coef=0.1),
    # exactly what ``mixture train --env fc-5x5`` runs per minibatch: no per-call input scans, the
    # discriminator trained in its own loop (not inside this loss)
    "trainer": dict(comm="attention", mim="attention", bc_coef=0.1, mim_coef=0.1, discriminator_coef=0.0,
                    validate=False),
}


def segments(
    spec: AgentGroups, n_seg: int, T: int, hidden: int, gen: torch.Generator, policy: bool
) -> TensorDict:
    td = TensorDict({}, [n_seg, T])
    for g, n in spec.teams.items():
        sub = {
            "observation": torch.randn(n_seg, T, n, spec.obs_dims[g], generator=gen),
            "action": torch.randint(0, spec.n_actions[g], (n_seg, T, n), generator=gen),
        }
        if policy:
            sub.update(
                rhs=torch.randn(n_seg, T, n, 1, hidden, generator=gen) * 0.1,
                action_log_prob=-torch.rand(n_seg, T, n, generator=gen) * 2,
                advantage=torch.randn(n_seg, T, n, 1, generator=gen),
                value_target=torch.randn(n_seg, T, n, 1, generator=gen),
            )
        td[g] = TensorDict(sub, [n_seg, T, n])
    is_init = torch.zeros(n_seg, T, 1, dtype=torch.bool)
    is_init[::4, 0] = True
    td["is_init"] = is_init
    return td


def build(preset: str, width: int, variant: str):
    spec = AgentGroups.from_config(resolve(preset))
    v = VARIANTS[variant]
    validate = v.get("validate", True)
    loss = MixTURELoss(
        make_policy(spec, width, v["comm"], validate=validate),
        make_critic(spec, width, validate=validate),
        make_discriminator(spec, "mixed", 64, validate=validate),
        make_mim_decoder(spec, width, v["mim"]),
        bc_coef=v["bc_coef"],
        mim_coef=v["mim_coef"],
        discriminator_coef=v.get("discriminator_coef", 1.0),
    )
    return spec, loss


def measure(loss, td, expert, reps: int) -> tuple[list[float], list[float]]:
    """Wall and CPU (``process_time``) milliseconds of ``reps`` forward + backward calls."""

    def step():
        loss.zero_grad(set_to_none=True)
        out = loss(td, expert)
        sum(val for k, val in out.items() if k.startswith("loss_")).backward()

    step()  # warm-up
    times, cpu = [], []
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        step()
        times.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    return times, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--frames", type=int, default=4096)
    ap.add_argument("--configs", nargs="*", default=["fc-5x5:64", "fc-10x10:256"])
    ap.add_argument("--variants", nargs="*", default=["full", "easy", "trainer"])
    ap.add_argument("--threads", nargs="*", type=int, default=[1, 2])
    ap.add_argument("--minibatch", nargs="*", type=int, default=[8, 32], help="segments per minibatch row")
    ap.add_argument("--mb-reps", type=int, default=30)
    args = ap.parse_args()
    T = 8
    n_seg = args.frames // T
    rows = []
    for config in args.configs:
        preset, width = config.split(":") if ":" in config else (config, "64")
        width = int(width)
        for variant in args.variants:
            torch.manual_seed(0)
            spec, loss = build(preset, width, variant)
            batches = [(n_seg, args.reps)] + [(m, args.mb_reps) for m in args.minibatch]
            for seg, base_reps in batches:
                gen = torch.Generator().manual_seed(0)
                td = segments(spec, seg, T, width, gen, True)
                need_expert = loss.bc_coef > 0 or (loss.disc is not None and loss.discriminator_coef > 0)
                expert = segments(spec, seg, T, width, gen, False) if need_expert else None
                for threads in args.threads:
                    torch.set_num_threads(threads)
                    reps = base_reps if width <= 64 else max(2, base_reps // 2)
                    ts, cpu = measure(loss, td, expert, reps)
                    rows.append(
                        dict(
                            preset=preset,
                            width=width,
                            variant=variant,
                            threads=threads,
                            segments=seg,
                            frames=seg * T,
                            expert_frames=0 if expert is None or loss.bc_coef == 0 else seg * T,
                            median_ms=round(statistics.median(ts), 2),
                            min_ms=round(min(ts), 2),
                            cpu_median_ms=round(statistics.median(cpu), 2),
                        )
                    )
                    r = rows[-1]
                    print(
                        f"{preset:>9} w{width:<4} {variant:<5} seg={seg:<4} threads={threads}  "
                        f"median {r['median_ms']:8.2f} ms  min {r['min_ms']:8.2f} ms  "
                        f"cpu {r['cpu_median_ms']:8.2f} ms",
                        file=sys.stderr,
                        flush=True,
                    )
    torch.set_num_threads(1)
    print()
    print(
        f"{'preset':>10} {'width':>5} {'variant':>7} {'threads':>7} {'segments':>8} {'policy fr':>9} "
        f"{'BC fr':>6} {'median ms':>10} {'min ms':>8} {'cpu ms':>8}"
    )
    for r in rows:
        print(
            f"{r['preset']:>10} {r['width']:>5} {r['variant']:>7} {r['threads']:>7} {r['segments']:>8} "
            f"{r['frames']:>9} {r['expert_frames']:>6} {r['median_ms']:>10.2f} {r['min_ms']:>8.2f} "
            f"{r['cpu_median_ms']:>8.2f}"
        )
    target = next(
        (
            r["median_ms"]
            for r in rows
            if r["preset"] == "fc-5x5"
            and r["threads"] == 1
            and r["variant"] == "full"
            and r["segments"] == n_seg
        ),
        None,
    )
    print(
        f"target: FC 5x5, 1 thread < 60 ms -> {target} ms ({'met' if target and target < 60 else 'NOT met'})"
    )
    print("reproduce: python benchmarks/loss_throughput.py")
    print(
        json.dumps(
            {
                "benchmark": "loss_throughput",
                "torch": torch.__version__,
                "machine": platform.machine(),
                "rows": rows,
                "target_ms": 60,
                "fc5x5_1thread_full_ms": target,
                "minibatch_ms": {
                    f"{r['preset']}:{r['width']}:{r['variant']}:{r['segments']}seg:{r['threads']}t": r[
                        "median_ms"
                    ]
                    for r in rows
                    if r["segments"] != n_seg
                },
            }
        )
    )


if __name__ == "__main__":
    main()
