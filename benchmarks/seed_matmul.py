"""Would modules batched over the seed dimension (no vmap) cost a group more than its floor in products?

    python benchmarks/seed_matmul.py [--seeds 4] [--repeats 5]

A group of S seeds written batched over the seed dimension computes each layer as one ``bmm`` of
``[S, R, F] @ [S, F, H]`` (each seed its own weight); the group's floor (docs/performance.md: one seed with S
times the rows) computes it as one ``mm`` of ``[S·R, F] @ [F, H]``. Everything else of a step (elementwise
ops, reductions, Adam) has the same size and count in both. This times the three products of a layer's
forward and backward (output, weight gradient ``xᵀg``, input gradient ``g wᵀ``) in both forms, at 1 thread,
for the largest shapes of the fc-5x5 paper-profile update at S = 4 (``benchmarks/update_profile.py
--shapes``). Prints the median of ``--repeats`` blocks of 30 calls per product (the two forms' blocks
alternated), and ``bmm / mm`` per shape.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch

# rows per seed, in features, out features (discriminator batch, encoder, attention, heads, GRU gates)
SHAPES = [(8192, 89, 64), (8192, 64, 64), (4096, 64, 64), (4096, 88, 64), (512, 64, 6), (128, 64, 192)]


def _pair(op_b, args_b, op_m, args_m, calls: int, repeats: int) -> tuple[float, float]:
    """Median ms per call of ``op_b(*args_b)`` and ``op_m(*args_m)``, their blocks alternated."""
    for _ in range(3):
        op_b(*args_b), op_m(*args_m)
    tb, tm = [], []
    for _ in range(repeats):
        for op, a, out in ((op_b, args_b, tb), (op_m, args_m, tm)):
            t0 = time.perf_counter()
            for _ in range(calls):
                op(*a)
            out.append((time.perf_counter() - t0) / calls * 1e3)
    return statistics.median(tb), statistics.median(tm)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--calls", type=int, default=30)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    S = args.seeds
    tot_b = tot_m = 0.0
    print(f"# S = {S}, 1 thread, ms per product (median of {args.repeats} blocks of {args.calls} calls)")
    print("rows/seed  F    H  | fwd bmm    mm | x^T g bmm    mm | g w^T bmm    mm | bmm/mm")
    for R, F, H in SHAPES:
        x, w, g = torch.randn(S, R, F), torch.randn(S, F, H), torch.randn(S, R, H)
        xf, wf, gf = x.reshape(S * R, F), w[0].contiguous(), g.reshape(S * R, H)
        xt, wt = x.transpose(1, 2), w.transpose(1, 2)
        pairs = [_pair(torch.bmm, (x, w), torch.mm, (xf, wf), args.calls, args.repeats),
                 _pair(torch.bmm, (xt, g), torch.mm, (xf.t(), gf), args.calls, args.repeats),
                 _pair(torch.bmm, (g, wt), torch.mm, (gf, wf.t()), args.calls, args.repeats)]
        b, m = [pb for pb, _ in pairs], [pm for _, pm in pairs]
        tot_b, tot_m = tot_b + sum(b), tot_m + sum(m)
        print(f"{R:9d} {F:3d} {H:4d} | {b[0]:7.3f} {m[0]:7.3f} | {b[1]:9.3f} {m[1]:7.3f} | {b[2]:9.3f} "
              f"{m[2]:7.3f} | {sum(b) / sum(m):.2f}")
    print(f"all shapes: bmm {tot_b:.2f} ms, mm {tot_m:.2f} ms, bmm/mm {tot_b / tot_m:.2f}")
    print("# reproduce: python benchmarks/seed_matmul.py " + " ".join(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    main()
