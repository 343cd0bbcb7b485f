"""The validity mask ``("collector", "mask")`` of BC, MIM and the discriminator, against hand-computed values.

Padded steps (``split_segments`` pads episode tails) hold garbage; every loss must ignore them. Each test
puts garbage where the mask is False and compares with a plain-Python mean over the valid entries only.
"""

from __future__ import annotations

import math

import pytest
import torch
from batches import make_batch
from loss_helpers import constant_heads, log_softmax
from torchrl.modules import set_recurrent_mode

from mixture.modules import make_discriminator, make_mim_decoder, make_policy
from mixture.objectives import BCLoss, DiscriminatorLoss, MIMLoss

H = 8
BIAS = {"perception": [0.0, 1.0, -1.0, 0.5, 2.0], "action": [1.0, 0.0, 0.0, -2.0, 0.3, 0.1]}
#: [B=2, T=4]: the last step of row 0 and the last two of row 1 are padding
MASK = torch.tensor([[True, True, True, False], [True, True, False, False]])


def test_bc_ignores_padded_steps(fc_spec):
    policy = make_policy(fc_spec, H, "attention")
    constant_heads(policy, BIAS)
    demo = make_batch(fc_spec, (2, 4), H, training=False)
    del demo["perception", "rhs"], demo["action", "rhs"]
    demo["collector", "mask"] = MASK
    for g in fc_spec.groups:  # padding: the least likely action everywhere
        worst = min(range(len(BIAS[g])), key=lambda a: BIAS[g][a])
        demo[g, "action"][~MASK] = worst
    expected = 0.0
    for g, n in fc_spec.teams.items():
        logp = log_softmax(BIAS[g])
        for i in range(n):
            acts = demo[g, "action"][..., i][MASK].tolist()
            expected += -sum(logp[a] for a in acts) / len(acts)
    assert BCLoss(policy)(demo)["loss_bc"].item() == pytest.approx(expected, rel=1e-5)


def test_mim_ignores_padded_steps(fc_spec):
    policy = make_policy(fc_spec, H, "attention")
    decoder = make_mim_decoder(fc_spec, H, "mlp")
    c = torch.linspace(-1, 1, H)
    with torch.no_grad():  # constant prediction c
        for net in decoder.nets.values():
            net[-1].weight.zero_()
            net[-1].bias.copy_(c)
    td = make_batch(fc_spec, (2, 4), H)
    for g in fc_spec.groups:  # padded observations far from anything real: their h differ a lot
        td[g, "observation"][~MASK] = 50.0
    td["collector", "mask"] = MASK
    with set_recurrent_mode(True):
        h = policy.evaluate(td.exclude("collector").clone())
    expected = 0.0
    for g, n in fc_spec.teams.items():
        for i in range(n):
            emb = h[g, "embedding"][..., i, :][MASK]  # [valid steps, H]
            expected += ((emb - c) ** 2).mean().item()
    out = MIMLoss(policy, decoder, coef=1.0)(td)
    assert out["loss_mim"].item() == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("kind", ["decentralized", "centralized", "mixed"])
def test_discriminator_ignores_masked_samples(fc_spec, kind):
    d = make_discriminator(fc_spec, kind, shuffle=False)
    pol = make_batch(fc_spec, (2, 4), training=False, seed=1)
    exp = make_batch(fc_spec, (2, 4), training=False, seed=2)
    for g in fc_spec.groups:  # masked samples get inputs the discriminator scores very differently
        pol[g, "observation"][~MASK] = 30.0
        exp[g, "observation"][~MASK] = -30.0
    pol["collector", "mask"] = MASK
    exp["collector", "mask"] = MASK
    sp = lambda x: math.log1p(math.exp(x)) if x < 30 else x  # noqa: E731  softplus

    def mean_bce(td, target):  # mean over the valid (sample, agent) pairs of -log p(target)
        logits = d(td.exclude("collector").clone())
        vals = []
        for g in fc_spec.groups:
            z = logits[g, "d_logit"][..., 0][MASK]  # [valid, n_g]
            vals += [sp(-x) if target == 1 else sp(x) for x in z.flatten().tolist()]
        return sum(vals) / len(vals)

    expected = mean_bce(exp, 1) + mean_bce(pol, 0)
    out = DiscriminatorLoss(d)(pol, exp)
    assert out["loss_discriminator"].item() == pytest.approx(expected, rel=1e-5)
