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
    elementwise ops and one ``addmm``; the weight gradients are one ``mm`` each over all ``T * M`` rows.

    Two layouts: unbatched (``x [M, T, I]``, ``w_ih [3H, I]``, ``keep [T, M, 1]``; the ``mm`` path above)
    and batched over a leading seed dimension ``S`` (``x [S, M, T, I]``, ``w_ih [S, 3H, I]``,
    ``keep [T, S, M, 1]``; the same ops with ``baddbmm`` / ``bmm``, each seed with its own weights).
    Under ``torch.vmap`` (a group of seeds with stacked parameters, mixture.training.ensemble) the
    :meth:`vmap` rule calls the batched layout once for the whole group. The extra outputs are the saved
    buffers (time-major, ``[T(+1), (S,) M, ·]``); :func:`gru_sequence` returns only the first."""

    @staticmethod
    def forward(x, h0, keep, w_ih, w_hh, b_ih, b_hh):
        batched = w_hh.dim() == 3
        H = w_hh.shape[-1]
        if batched:
            S, M, T, _ = x.shape
            lead = (S, M)
            # input projection for every step at once, [S, T, M, 3H]; read per step as gi[:, t]
            gi = torch.baddbmm(b_ih.unsqueeze(1), x.transpose(1, 2).reshape(S, T * M, -1),
                               w_ih.transpose(1, 2)).view(S, T, M, 3 * H)
            gi_t = gi.unbind(1)
            w_hh_t, b_hh_r = w_hh.transpose(1, 2), b_hh.unsqueeze(1)
        else:
            M, T, _ = x.shape
            lead = (M,)
            # input projection for every step at once, time-major [T, M, 3H]
            gi = torch.addmm(b_ih, x.transpose(0, 1).reshape(T * M, -1), w_ih.t()).view(T, M, 3 * H)
            gi_t = gi.unbind(0)
            w_hh_t, b_hh_r = w_hh.t(), b_hh
        hs = x.new_empty(T + 1, *lead, H)  # hs[0] = h0, hs[t + 1] = output of step t
        gh = x.new_empty(T, *lead, 3 * H)  # W_hh h + b_hh
        gates = x.new_empty(T, *lead, 3 * H)  # r, z, n
        hin = x.new_empty(T, *lead, H) if keep is not None else x.new_empty(0)  # state entering each step
        hs[0] = h0
        for t in range(T):
            h = hs[t]
            if keep is not None:
                h = torch.mul(h, keep[t], out=hin[t])
            if batched:
                torch.baddbmm(b_hh_r, h, w_hh_t, out=gh[t])
            else:
                torch.addmm(b_hh_r, h, w_hh_t, out=gh[t])
            g, i = gates[t], gi_t[t]
            rz = g[..., : 2 * H]
            torch.add(i[..., : 2 * H], gh[t][..., : 2 * H], out=rz).sigmoid_()
            n = g[..., 2 * H :]
            torch.addcmul(i[..., 2 * H :], rz[..., :H], gh[t][..., 2 * H :], out=n).tanh_()
            torch.lerp(n, h, rz[..., H:], out=hs[t + 1])  # (1 - z) * n + z * h
        out = hs[1:].permute(1, 2, 0, 3) if batched else hs[1:].transpose(0, 1)
        return out, hs, hin, gh, gates

    @staticmethod
    def setup_context(ctx, inputs, output):
        x, h0, keep, w_ih, w_hh, _, _ = inputs
        _, hs, hin, gh, gates = output
        ctx.mark_non_differentiable(hs, hin, gh, gates)
        ctx.save_for_backward(x, keep, w_ih, w_hh, hs, hin, gh, gates)
        ctx.h0_needs_grad = h0.requires_grad

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, dy, *_):
        x, keep, w_ih, w_hh, hs, hin, gh, gates = ctx.saved_tensors
        batched = w_hh.dim() == 3
        T, H = gh.shape[0], w_hh.shape[-1]
        lead = gh.shape[1:-1]  # (M,) or (S, M)
        h_in = hs[:-1] if keep is None else hin
        r, z, n = gates[..., :H], gates[..., H : 2 * H], gates[..., 2 * H :]
        # gradient-independent factors, all steps at once: dn = d * a, dz = d * b, dr = dn * c
        one_m_z = 1 - z
        a = one_m_z * (1 - n * n)
        b = (h_in - n) * z * one_m_z
        c = gh[..., 2 * H :] * r * (1 - r)
        dy = dy.permute(2, 0, 1, 3) if batched else dy.transpose(0, 1)  # [T, (S,) M, H]
        dgh = x.new_empty(T, *lead, 3 * H)  # d(W_hh h + b_hh): dr, dz, dn * r
        dn = x.new_empty(T, *lead, H)
        dh = None
        for t in range(T - 1, -1, -1):
            d = dy[t] if dh is None else dy[t] + dh
            torch.mul(d, a[t], out=dn[t])
            torch.mul(d, b[t], out=dgh[t][..., H : 2 * H])
            torch.mul(dn[t], c[t], out=dgh[t][..., :H])
            torch.mul(dn[t], r[t], out=dgh[t][..., 2 * H :])
            dh = torch.baddbmm(d * z[t], dgh[t], w_hh) if batched else torch.addmm(d * z[t], dgh[t], w_hh)
            if keep is not None:
                dh = dh * keep[t]
        dgi = torch.cat([dgh[..., : 2 * H], dn], -1)
        if batched:
            S, M = lead
            # seed-major rows [S, T * M, ·] for the per-seed weight gradients
            dgi_s = dgi.transpose(0, 1).reshape(S, T * M, 3 * H)
            dgh_s = dgh.transpose(0, 1).reshape(S, T * M, 3 * H)
            xf = x.transpose(1, 2).reshape(S, T * M, -1)
            hf = h_in.transpose(0, 1).reshape(S, T * M, H)
            dx = None
            if ctx.needs_input_grad[0]:
                dx = torch.bmm(dgi_s, w_ih).view(S, T, M, -1).transpose(1, 2)
            return (dx, dh if ctx.h0_needs_grad else None, None,
                    dgi_s.transpose(1, 2) @ xf, dgh_s.transpose(1, 2) @ hf, dgi_s.sum(1), dgh_s.sum(1))
        M = lead[0]
        dgi = dgi.view(T * M, 3 * H)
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

    @staticmethod
    def vmap(info, in_dims, x, h0, keep, w_ih, w_hh, b_ih, b_hh):
        """One batched call for a vmapped group (seed dimension first; an unbatched input is expanded)."""
        if x.dim() + (in_dims[0] is None) > 4:
            raise NotImplementedError("gru_sequence: one vmap level over the unbatched layout only")

        def lead(t, d):
            if t is None:
                return None
            return t.movedim(d, 0) if d is not None else t.expand(info.batch_size, *t.shape)

        x, h0, keep, w_ih, w_hh, b_ih, b_hh = (
            lead(t, d) for t, d in zip((x, h0, keep, w_ih, w_hh, b_ih, b_hh), in_dims))
        if keep is not None:
            keep = keep.transpose(0, 1)  # [S, T, M, 1] -> [T, S, M, 1]
        out = _FusedGRU.apply(x.contiguous(), h0, keep, w_ih, w_hh, b_ih, b_hh)
        return out, (0, 1, None if keep is None else 1, 1, 1)


def gru_sequence(
    x: torch.Tensor,
    h0: torch.Tensor,
    keep: torch.Tensor | None,
    w_ih: torch.Tensor,
    w_hh: torch.Tensor,
    b_ih: torch.Tensor,
    b_hh: torch.Tensor,
) -> torch.Tensor:
    """GRU outputs ``[M, T, H]`` of ``x [M, T, I]`` from ``h0 [M, H]``; ``keep [M, T]`` (bool) or ``None``.

    Batched over seeds: ``x [S, M, T, I]``, ``h0 [S, M, H]``, ``keep [S, M, T]`` and weights with a leading
    ``S`` give ``[S, M, T, H]``, each seed with its own weights; ``torch.vmap`` of the unbatched call over
    stacked weights runs that batched call once."""
    if keep is not None:
        keep = keep.to(x.dtype)
        keep = keep.permute(2, 0, 1).unsqueeze(-1) if x.dim() == 4 else keep.t().unsqueeze(-1)
    return _FusedGRU.apply(x, h0, keep, w_ih, w_hh, b_ih, b_hh)[0]
