"""The fused GRU of the training path equals ``nn.GRU`` / a ``gru_cell`` loop (values and gradients)."""

from __future__ import annotations

import pytest
import torch

from mixture.modules.actor import _GroupRecurrentEncoder
from mixture.modules.fused_gru import gru_sequence

_GRU_PARAMS = ("weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0")


def _grads(net, obs, h0, keep, fn):
    net.zero_grad()
    obs = obs.clone().requires_grad_(True)
    h0 = h0.clone().requires_grad_(True)
    y = fn(obs, h0, keep)
    w = torch.randn(y.shape, dtype=y.dtype, generator=torch.Generator().manual_seed(1))
    (y * w).sum().backward()
    return y.detach(), [obs.grad, h0.grad] + [p.grad.clone() for p in net.parameters()]


@pytest.mark.parametrize("reset", ["none", "start", "inside"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_fused_gru_matches_reference(reset, dtype):
    M, T, F, H = 7, 8, 5, 6
    net = _GroupRecurrentEncoder(F, H).to(dtype)
    obs = torch.randn(M, T, F, dtype=dtype)
    h0 = torch.randn(M, H, dtype=dtype)
    keep = None
    if reset != "none":
        keep = torch.ones(M, T, dtype=torch.bool)
        keep[::2, 0] = False
        if reset == "inside":
            keep[1, 3] = keep[4, 5] = keep[6, 7] = False
    y_ref, g_ref = _grads(net, obs, h0, keep, net.sequence_reference)
    y, g = _grads(
        net,
        obs,
        h0,
        keep,
        lambda o, h, k: gru_sequence(
            torch.relu(net.encoder(o)), h, k, *(getattr(net.gru, n) for n in _GRU_PARAMS)
        ),
    )
    y2, g2 = _grads(net, obs, h0, keep, net.sequence)  # dispatcher (fused at this size)
    torch.testing.assert_close(y2, y)
    tol = 1e-5 if dtype == torch.float32 else 1e-10
    torch.testing.assert_close(y, y_ref, atol=tol, rtol=tol)
    for a, b in zip(g, g_ref):
        torch.testing.assert_close(a, b, atol=tol, rtol=tol)


def test_fused_gru_gradcheck():
    M, T, I, H = 3, 4, 2, 3
    kw = dict(dtype=torch.float64, requires_grad=True)
    args = [torch.randn(M, T, I, **kw), torch.randn(M, H, **kw)]
    params = [
        torch.randn(3 * H, I, **kw),
        torch.randn(3 * H, H, **kw),
        torch.randn(3 * H, **kw),
        torch.randn(3 * H, **kw),
    ]
    keep = torch.tensor([[1, 1, 0, 1], [0, 1, 1, 1], [1, 1, 1, 0]], dtype=torch.bool)
    assert torch.autograd.gradcheck(lambda x, h: gru_sequence(x, h, keep, *params), args)
    assert torch.autograd.gradcheck(lambda *p: gru_sequence(args[0], args[1], None, *p), params)


@pytest.mark.parametrize("preset", ["fc-5x5", "fc-10x10", "pcp-10x10"])
def test_fast_attention_comm_and_mim_match_reference(preset):
    """``AttentionComm.mix`` == ``nn.MultiheadAttention``; ``AttentionMimDecoder.forward`` == the gathered
    reference; values and gradients."""
    from batches import make_batch, make_spec

    from mixture.modules import make_mim_decoder, make_policy

    spec, H = make_spec(preset), 16
    policy = make_policy(spec, H, "attention")
    comm = policy.comm
    h = torch.randn(5, spec.n_agents, H, requires_grad=True)
    outs = []
    for fn in (comm.mix, comm.mix_reference):
        comm.zero_grad()
        h.grad = None
        y = fn(h)
        y.pow(2).sum().backward()
        outs.append([y.detach(), h.grad.clone()] + [p.grad.clone() for p in comm.parameters()])
    for a, b in zip(*outs):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)

    decoder = make_mim_decoder(spec, H, "attention")
    with torch.no_grad():
        td = policy(make_batch(spec, (4, 3), H, training=False))
    outs = []
    for fn in (decoder.forward, decoder.forward_reference):
        decoder.zero_grad()
        out = fn(td.clone())
        loss = sum(out[g, "mim_prediction"].pow(2).sum() for g in spec.groups)
        loss.backward()
        outs.append(
            [out[g, "mim_prediction"].detach() for g in spec.groups]
            + [p.grad.clone() for p in decoder.parameters()]
        )
    for a, b in zip(*outs):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
