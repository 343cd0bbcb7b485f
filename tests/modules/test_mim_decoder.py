"""MIM decoders reconstruct h_i from the others, never from h_i itself (the original's leak fixed,
docs/original.md#mim-reverse-models)."""

from __future__ import annotations

import pytest
import torch
from batches import make_batch, make_spec

from mixture.modules import make_mim_decoder, make_policy

H = 16


@pytest.mark.parametrize("kind", ["mlp", "attention"])
@pytest.mark.parametrize("preset", ["fc-5x5", "pcp-10x10"])
def test_prediction_ignores_own_message_but_reads_others(kind, preset):
    spec = make_spec(preset)
    policy = make_policy(spec, H, "attention")
    decoder = make_mim_decoder(spec, H, kind)
    td = policy(make_batch(spec, (3,), H, training=False))
    embeds = {g: td[g, "embedding"].detach().requires_grad_(True) for g in spec.groups}
    for g in spec.groups:
        td[g, "embedding"] = embeds[g]
        td[g, "logits"] = td[g, "logits"].detach()
    out = decoder(td)
    g0 = spec.groups[0]
    pred = out[g0, "mim_prediction"]
    assert pred.shape == (3, spec.teams[g0], H)
    grads = torch.autograd.grad(pred[:, 0].sum(), list(embeds.values()), allow_unused=True)
    own = grads[0][:, 0]
    assert own.abs().max() == 0  # never fed h_i
    others = torch.cat([gr.reshape(3, -1, H) for gr in grads if gr is not None], 1)
    assert others.abs().sum() > 0  # but it does read the other agents' messages


def test_needs_two_agents():
    with pytest.raises(ValueError, match="at least two agents"):
        make_mim_decoder(make_spec("pp-5x5", n_predator=1), H, "mlp")
