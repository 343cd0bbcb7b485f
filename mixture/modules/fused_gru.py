"""A fused single-layer GRU over ``[M, T]`` sequences with a hand-written backward (training hot path).

``gru_sequence(x, h0, keep, w_ih, w_hh, b_ih, b_hh)`` computes exactly ``nn.GRU`` (PyTorch's gate layout
``r, z, n``; ``n = tanh(W_in x + b_in + r * (W_hn h + b_hn))``; ``h' = (1 - z) * n + z * h``) over
``x [M, T, I]`` from ``h0 [M, H]``, with an optional reset mask ``keep [M, T]`` (the state entering step
``t`` is multiplied by ``keep[:, t]``, so ``keep = ~is_init`` restarts a sequence from zeros anywhere,
step 0 included). Returns the outputs ``[M, T, H]``.

Why: ``nn.GRU``'s CPU autograd is a chain of ~10 small ops per step and two ``mm`` per step in the
backward; here the input projection and every weight gradient are one ``mm`` over all ``M * T`` rows, the
recurrence costs one ``addmm`` per step forward and one ``mm`` per step backward, and the whole GRU is one
autograd node (no per-step Python graph), so small minibatches pay little fixed overhead and resets inside
a segment cost one multiply (no per-row split, no host sync). Checked against ``nn.GRU`` / ``gru_cell``
in ``tests/modules/test_fused_gru.py`` (values and gradients, with and without resets).
"""

from __future__ import annotations

import torch


class _FusedGRU(torch.autograd.Function):
    """Forward: one ``mm`` for the input projection, then per step one ``addmm`` and 5 elementwise ops
    written in place into preallocated time-major buffers. Backward: the gate derivatives that do not
    depend on the incoming gradient are formed once over all steps, so the per-step recurrence is 6
    elementwise ops and one ``addmm``; the weight gradients are one ``mm`` each over all ``T * M`` rows."""

    @staticmethod
    def forward(ctx, x, h0, keep, w_ih, w_hh, b_ih, b_hh):
        M, T, _ = x.shape
        H = w_hh.shape[1]
        # input projection for every step at once, time-major [T, M, 3H]
        gi = torch.addmm(b_ih, x.transpose(0, 1).reshape(T * M, -1), w_ih.t()).view(T, M, 3 * H)
        w_hh_t = w_hh.t()
        hs = x.new_empty(T + 1, M, H)  # hs[0] = h0, hs[t + 1] = output of step t
        gh = x.new_empty(T, M, 3 * H)  # W_hh h + b_hh
        gates = x.new_empty(T, M, 3 * H)  # r, z, n
        hin = x.new_empty(T, M, H) if keep is not None else None  # state entering each step
        hs[0] = h0
        for t in range(T):
            h = hs[t]
            if hin is not None:
                h = torch.mul(h, keep[t], out=hin[t])
            torch.addmm(b_hh, h, w_hh_t, out=gh[t])
            rz = gates[t, :, : 2 * H]
            torch.add(gi[t, :, : 2 * H], gh[t, :, : 2 * H], out=rz).sigmoid_()
            n = gates[t, :, 2 * H :]
            torch.addcmul(gi[t, :, 2 * H :], rz[:, :H], gh[t, :, 2 * H :], out=n).tanh_()
            torch.lerp(n, h, rz[:, H:], out=hs[t + 1])  # (1 - z) * n + z * h
        ctx.save_for_backward(x, keep, w_ih, w_hh, hs, hin, gh, gates)
        ctx.h0_needs_grad = h0.requires_grad
        return hs[1:].transpose(0, 1)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, dy):
        x, keep, w_ih, w_hh, hs, hin, gh, gates = ctx.saved_tensors
        T, M, H = gh.shape[0], gh.shape[1], w_hh.shape[1]
        h_in = hs[:-1] if hin is None else hin
        r, z, n = gates[..., :H], gates[..., H : 2 * H], gates[..., 2 * H :]
        # gradient-independent factors, all steps at once: dn = d * a, dz = d * b, dr = dn * c
        one_m_z = 1 - z
        a = one_m_z * (1 - n * n)
        b = (h_in - n) * z * one_m_z
        c = gh[..., 2 * H :] * r * (1 - r)
        dy = dy.transpose(0, 1)  # [T, M, H]
        dgh = x.new_empty(T, M, 3 * H)  # d(W_hh h + b_hh): dr, dz, dn * r
        dn = x.new_empty(T, M, H)
        dh = None
        for t in range(T - 1, -1, -1):
            d = dy[t] if dh is None else dy[t] + dh
            torch.mul(d, a[t], out=dn[t])
            torch.mul(d, b[t], out=dgh[t, :, H : 2 * H])
            torch.mul(dn[t], c[t], out=dgh[t, :, :H])
            torch.mul(dn[t], r[t], out=dgh[t, :, 2 * H :])
            dh = torch.addmm(d * z[t], dgh[t], w_hh)
            if keep is not None:
                dh = dh * keep[t]
        dgi = torch.cat([dgh[..., : 2 * H], dn], -1).view(T * M, 3 * H)
        xf = x.transpose(0, 1).reshape(T * M, -1)
        dx = (dgi @ w_ih).view(T, M, -1).transpose(0, 1) if ctx.needs_input_grad[0] else None
        dgh_f = dgh.view(T * M, 3 * H)
        return (
            dx,
            dh if ctx.h0_needs_grad else None,
            None,
            dgi.t() @ xf,
            dgh_f.t() @ h_in.reshape(T * M, H),
            dgi.sum(0),
            dgh_f.sum(0),
        )


def gru_sequence(
    x: torch.Tensor,
    h0: torch.Tensor,
    keep: torch.Tensor | None,
    w_ih: torch.Tensor,
    w_hh: torch.Tensor,
    b_ih: torch.Tensor,
    b_hh: torch.Tensor,
) -> torch.Tensor:
    """GRU outputs ``[M, T, H]`` of ``x [M, T, I]`` from ``h0 [M, H]``; ``keep [M, T]`` (bool) or ``None``."""
    if keep is not None:
        keep = keep.to(x.dtype).t().unsqueeze(-1)  # [T, M, 1]
    return _FusedGRU.apply(x, h0, keep, w_ih, w_hh, b_ih, b_hh)
