"""Is the bias add what makes a vmapped ``Linear`` slow for a seed group (docs/performance.md)?

    python benchmarks/vmap_linear.py

Times forward + backward of ``torch.vmap(F.linear)`` over S = 3 seeds' stacked weights (the fc-10x10 update's
shapes: [1536, 256] -> 768) against a ``Linear`` whose vmap rule calls one ``baddbmm`` (bias fused) forward
and ``bmm`` backward, at 1 thread; prints the median of 30 calls, three times each, interleaved.
"""
import time

import torch
from torch.func import vmap

torch.set_num_threads(1)
S, M, I, O = 3, 1536, 256, 768

class FusedLinear(torch.autograd.Function):
    generate_vmap_rule = False
    @staticmethod
    def forward(x, w, b):
        return torch.nn.functional.linear(x, w, b)
    @staticmethod
    def setup_context(ctx, inputs, output):
        x, w, b = inputs
        ctx.save_for_backward(x, w)
    @staticmethod
    def backward(ctx, g):
        x, w = ctx.saved_tensors
        gx = g @ w
        gw = g.reshape(-1, g.shape[-1]).t() @ x.reshape(-1, x.shape[-1])
        gb = g.reshape(-1, g.shape[-1]).sum(0)
        return gx, gw, gb
    @staticmethod
    def vmap(info, in_dims, x, w, b):
        xd, wd, bd = in_dims
        x = x.movedim(xd, 0) if xd is not None else x.expand(info.batch_size, *x.shape)
        w = w.movedim(wd, 0) if wd is not None else w.expand(info.batch_size, *w.shape)
        b = b.movedim(bd, 0) if bd is not None else b.expand(info.batch_size, *b.shape)
        out = BLinear.apply(x, w, b)
        return out, 0

class BLinear(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, w, b):  # x [S, M, I], w [S, O, I], b [S, O]
        ctx.save_for_backward(x, w)
        return torch.baddbmm(b.unsqueeze(1), x, w.transpose(1, 2))
    @staticmethod
    def backward(ctx, g):
        x, w = ctx.saved_tensors
        return torch.bmm(g, w), torch.bmm(g.transpose(1, 2), x), g.sum(1)

x = torch.randn(S, M, I, requires_grad=True)
W = torch.randn(S, O, I, requires_grad=True)
B = torch.randn(S, O, requires_grad=True)

def f_plain(x, w, b):
    return torch.nn.functional.linear(x, w, b)


def f_fused(x, w, b):
    return FusedLinear.apply(x, w, b)


def bench(f, n=30):
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        y = vmap(f)(x, W, B)
        y.sum().backward()
        ts.append(time.perf_counter() - t)
    ts.sort()
    return ts[len(ts) // 2] * 1e3
# correctness
y1 = vmap(f_plain)(x, W, B)
y2 = vmap(f_fused)(x, W, B)
print("max diff", (y1 - y2).abs().max().item())
g1 = torch.autograd.grad(y1.pow(2).sum(), (x, W, B))
g2 = torch.autograd.grad(y2.pow(2).sum(), (x, W, B))
print("grad diffs", [(a - b).abs().max().item() for a, b in zip(g1, g2)])
for _ in range(3):
    plain, fused = bench(f_plain), bench(f_fused)
    print(f"vmapped F.linear {plain:.1f} ms   fused-bias Linear {fused:.1f} ms   (median of 30)")
