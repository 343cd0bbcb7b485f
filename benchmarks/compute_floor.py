"""How fast *can* the MixTURE update run on this CPU? Arithmetic and per-operation floors, measured.

    python benchmarks/compute_floor.py [--preset fc-5x5] [--width 64]

The loss and training targets (``benchmarks/loss_throughput.py``, ``benchmarks/train_throughput.py``) are
bounded below by two things this script measures on the machine it runs on:

* **arithmetic**: the floating-point work of one ``MixTURELoss`` forward + backward (counted with
  ``torch.utils.flop_counter.FlopCounterMode`` on the real modules: policy, attention comm, critic, MIM
  decoder, mixed discriminator, BC on as many demo frames) divided by the best fp32 matmul rate of this
  core on the layer shapes the model uses (``torch.mm`` on ``[rows, 64] x [64, 192]`` etc., 1 and 2
  threads; a 1024^3 product is printed for reference). Elementwise work is not in the FLOP count, so the
  real floor is higher;
* **per-operation overhead**: the number of ATen kernels one minibatch step launches (forward + backward,
  top-level calls counted with a ``TorchDispatchMode``; views and other aliasing ops excluded) times the
  cost of the cheapest kernel call (``torch.add`` of two 64-element tensors; Python, TensorDict and
  autograd bookkeeping not included).

It prints the floor each target implies next to the target itself. Last line: JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from loss_throughput import build, segments  # noqa: E402


class _KernelCounter(TorchDispatchMode):
    """Counts top-level ATen calls, split into compute kernels and views / aliasing ops."""

    def __init__(self) -> None:
        super().__init__()
        self.compute = self.views = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if f"aten::{func.overloadpacket.__name__}" in ALIASING:
            self.views += 1
        else:
            self.compute += 1
        return func(*args, **(kwargs or {}))


ALIASING = {
    "aten::as_strided", "aten::view", "aten::select", "aten::slice", "aten::t", "aten::transpose",
    "aten::expand", "aten::unsqueeze", "aten::squeeze", "aten::reshape", "aten::permute", "aten::unbind",
    "aten::split", "aten::split_with_sizes", "aten::narrow", "aten::detach", "aten::alias", "aten::movedim",
    "aten::_reshape_alias", "aten::lift_fresh", "aten::empty", "aten::empty_strided", "aten::resize_",
    "aten::unsafe_view", "aten::_unsafe_view", "aten::numpy_T", "aten::view_as", "aten::expand_as",
    "aten::result_type", "aten::is_nonzero", "aten::item", "aten::_local_scalar_dense",
}


def median_time(fn, reps: int) -> float:
    fn()
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def matmul_peak(threads: int) -> dict[str, float]:
    """GFLOP/s of fp32 ``mm`` on the model's layer shapes (rows = frames x agents)."""
    torch.set_num_threads(threads)
    out = {}
    for m, k, n in ((24576, 64, 192), (24576, 64, 64), (24576, 192, 64), (1024, 1024, 1024)):
        a, b = torch.randn(m, k), torch.randn(k, n)
        dt = min(median_time(lambda a=a, b=b: a @ b, 15) for _ in range(3))
        out[f"{m}x{k}x{n}"] = 2 * m * k * n / dt / 1e9
    torch.set_num_threads(1)
    return out


def per_op_us() -> float:
    torch.set_num_threads(1)
    a, b = torch.randn(64), torch.randn(64)

    def loop():
        for _ in range(1000):
            torch.add(a, b)

    return min(median_time(loop, 7) for _ in range(3)) * 1e3  # us per call (1000 calls)


def loss_step(loss, td, ex):
    def step():
        loss.zero_grad(set_to_none=True)
        out = loss(td, ex)
        sum(v for k, v in out.items() if k.startswith("loss_")).backward()

    return step


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="fc-5x5")
    ap.add_argument("--width", type=int, default=64)
    ap.add_argument("--frames", type=int, default=4096)
    ap.add_argument("--minibatch", type=int, default=8, help="segments per minibatch (paper: 8 easy)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    T = 8
    _, loss = build(args.preset, args.width, "full")
    spec = loss.policy.agent_groups
    gen = torch.Generator().manual_seed(0)

    # Arithmetic of one full-batch forward + backward (policy frames + as many BC demo frames).
    n_seg = args.frames // T
    td, ex = segments(spec, n_seg, T, args.width, gen, True), segments(spec, n_seg, T, args.width, gen, False)
    step = loss_step(loss, td, ex)
    step()
    with FlopCounterMode(display=False) as fc:
        step()
    flops = fc.get_total_flops()
    flop_per_frame = flops / args.frames
    measured_full = median_time(step, 3)

    # Kernel launches of one minibatch step (top-level ATen calls seen by the dispatcher, forward and
    # backward; ops called from inside other ops are not counted twice).
    mb_td = segments(spec, args.minibatch, T, args.width, gen, True)
    mb_ex = segments(spec, args.minibatch, T, args.width, gen, False)
    mb_step = loss_step(loss, mb_td, mb_ex)
    for _ in range(3):
        mb_step()
    counter = _KernelCounter()
    with counter:
        mb_step()
    kernels, aliasing = counter.compute, counter.views
    measured_mb = median_time(mb_step, 30)
    op_us = per_op_us()
    peaks = {t: matmul_peak(t) for t in (1, 2)}
    # The floor uses the best rate on the model's own layer shapes; the 1024^3 square is printed as the
    # machine's reference peak only (no layer of the model is that large).
    best = {t: max(v for k, v in p.items() if k != "1024x1024x1024") for t, p in peaks.items()}

    full_floor_ms = flops / (best[1] * 1e9) * 1e3
    mb_flops = flop_per_frame * args.minibatch * T
    mb_floor_ms = max(mb_flops / (best[1] * 1e9) * 1e3, kernels * op_us / 1e3)
    # Training: every frame goes through the update once per PPO epoch (3 in the paper, FAST_PPO_EPOCHS' of
    # the preset's difficulty in --fast); the paper profile is minibatch-bound, the fast one arithmetic-bound.
    from mixture.cli.train import FAST_PPO_EPOCHS
    from mixture.training.config import difficulty_of

    fast_epochs = FAST_PPO_EPOCHS[difficulty_of(args.preset)]
    paper_ceiling = args.minibatch * T / (3 * mb_floor_ms / 1e3)
    fast_ceiling = best[2] * 1e9 / (fast_epochs * flop_per_frame)

    mm = lambda t: ", ".join(f"{k} {v:.0f}" for k, v in peaks[t].items())  # noqa: E731
    print(f"# {args.preset} width {args.width}: MixTURELoss (attention comm, MIM, BC, mixed discriminator)")
    print(f"matmul fp32 GFLOP/s, 1 thread: {mm(1)}")
    print(f"matmul fp32 GFLOP/s, 2 threads: {mm(2)}")
    print(f"cheapest kernel call (torch.add, 64 floats): {op_us:.2f} us")
    print(f"forward+backward work: {flops / 1e9:.2f} GFLOP per {args.frames} policy + {args.frames} demo "
          f"frames = {flop_per_frame / 1e6:.2f} MFLOP per policy frame")
    print(f"minibatch step ({args.minibatch} + {args.minibatch} segments): {kernels:.0f} kernels "
          f"(+ {aliasing:.0f} views), {mb_flops / 1e6:.0f} MFLOP")
    print()
    rows = [
        (f"loss fwd+bwd, {args.frames} frames, 1 thread (ms)", f"{full_floor_ms:.1f}",
         f"{measured_full * 1e3:.1f}", "< 60"),
        ("loss fwd+bwd, one minibatch, 1 thread (ms)", f"{mb_floor_ms:.2f}", f"{measured_mb * 1e3:.2f}", ""),
        ("paper-profile training, env-steps/s (ceiling)", f"{paper_ceiling:,.0f}", "", ">= 4,000"),
        (f"fast-profile training, 2 threads, {fast_epochs} epoch(s) (ceiling)", f"{fast_ceiling:,.0f}", "",
         ">= 20,000"),
    ]
    print(f"{'quantity':<56} {'floor':>10} {'measured':>10} {'target':>10}")
    for name, floor, measured, target in rows:
        print(f"{name:<56} {floor:>10} {measured:>10} {target:>10}")
    print("(ceilings: the update alone; collection and the discriminator come on top)")
    print("reproduce: python benchmarks/compute_floor.py")
    record = {
        "benchmark": "compute_floor", "preset": args.preset, "width": args.width, "torch": torch.__version__,
        "gflop_full": flops / 1e9, "mflop_per_frame": flop_per_frame / 1e6,
        "matmul_gflops": {str(t): p for t, p in peaks.items()}, "kernel_us": op_us,
        "minibatch_kernels": kernels, "full_floor_ms": full_floor_ms, "full_measured_ms": measured_full * 1e3,
        "minibatch_floor_ms": mb_floor_ms, "minibatch_measured_ms": measured_mb * 1e3,
        "paper_ceiling_env_steps_per_s": paper_ceiling, "fast_ceiling_env_steps_per_s": fast_ceiling,
    }
    print(json.dumps(record))


if __name__ == "__main__":
    main()
