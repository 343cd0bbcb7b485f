"""A seed group's attention inside ``torch.vmap``: the library's written-out form vs SDPA via a vmap rule.

Under ``torch.vmap`` (a group of seeds, mixture.training.ensemble) ``scaled_dot_product_attention`` has no
batching rule and would loop over the seeds, so ``mixture.modules.comm.attention`` writes
``softmax(q kᵀ / √d) v`` out with batched products there. The alternative timed here: an
``autograd.Function`` whose ``vmap`` rule hands the stacked ``[S, ...]`` tensors to one SDPA call (its
backward is SDPA's own, recorded on the stacked tensors). Both run forward + backward on the attention of
fc-5x5's paper-profile update (3 agents, 2 heads of 32), blocks of the two forms alternated.

    python benchmarks/vmap_attention.py            # S = 4 seeds, 1024 rows a seed
    python benchmarks/vmap_attention.py --rows 256 --repeats 31

Prints the medians, their ratio and a last JSON line.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch
import torch.nn.functional as F

from mixture.modules.comm import attention


class _VmapSDPA(torch.autograd.Function):
    """``scaled_dot_product_attention(q, k, v)``; inside ``torch.vmap``, one call on the stacked tensors."""

    @staticmethod
    def forward(q, k, v):
        return F.scaled_dot_product_attention(q, k, v)

    @staticmethod
    def setup_context(ctx, inputs, output):
        ctx.save_for_backward(*inputs)

    @staticmethod
    def backward(ctx, g):  # outside vmap only (not timed): recompute and differentiate SDPA
        with torch.enable_grad():
            ins = [t.detach().requires_grad_() for t in ctx.saved_tensors]
            out = F.scaled_dot_product_attention(*ins)
        return torch.autograd.grad(out, ins, g)

    @staticmethod
    def vmap(info, in_dims, q, k, v):
        xs = [x.movedim(d, 0) if d is not None else x.expand(info.batch_size, *x.shape)
              for x, d in zip((q, k, v), in_dims)]
        return F.scaled_dot_product_attention(*xs), 0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--rows", type=int, default=1024, help="attention rows (samples x timesteps) a seed")
    p.add_argument("--repeats", type=int, default=21, help="alternated blocks of each form")
    p.add_argument("--calls", type=int, default=10, help="forward + backward calls a block")
    args = p.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    shape = (args.seeds, args.rows, 2, 3, 32)  # [S, R, heads, agents, d]
    q, k, v = (torch.randn(shape, requires_grad=True) for _ in range(3))
    g = torch.randn(shape)
    forms = {"written-out (library)": attention, "SDPA vmap rule": _VmapSDPA.apply}
    outs = {n: torch.vmap(f)(q, k, v) for n, f in forms.items()}
    grads = {n: torch.autograd.grad(o, (q, k, v), g) for n, o in outs.items()}
    a, b = grads.values()
    err = max((x - y).abs().max().item() for x, y in zip(a, b))
    times: dict[str, list[float]] = {n: [] for n in forms}
    for _ in range(args.repeats):
        for n, f in forms.items():
            t = time.perf_counter()
            for _ in range(args.calls):
                torch.autograd.grad(torch.vmap(f)(q, k, v), (q, k, v), g)
            times[n].append((time.perf_counter() - t) / args.calls * 1e3)
    med = {n: statistics.median(t) for n, t in times.items()}
    for n, m in med.items():
        print(f"{n:24s} {m:8.2f} ms (median of {args.repeats}; min {min(times[n]):.2f})")
    ratio = med["SDPA vmap rule"] / med["written-out (library)"]
    print(f"SDPA / written-out = {ratio:.3f}; largest gradient difference {err:.2e}")
    print(f"# reproduce: python benchmarks/vmap_attention.py --seeds {args.seeds} --rows {args.rows} "
          f"--repeats {args.repeats}")
    print(json.dumps({"benchmark": "vmap_attention", "seeds": args.seeds, "rows": args.rows,
                      "ms_written_out": med["written-out (library)"],
                      "ms_sdpa_vmap_rule": med["SDPA vmap rule"],
                      "ratio": ratio, "max_grad_diff": err}))


if __name__ == "__main__":
    main()
