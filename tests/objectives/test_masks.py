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

from mixture.errors import InputError
from mixture.modules import make_critic, make_discriminator, make_mim_decoder, make_policy
from mixture.objectives import BCLoss, DiscriminatorLoss, MIMLoss, MixTURELoss

H = 8
BIAS = {"perception": [0.0, 1.0, -1.0, 0.5, 2.0], "action": [1.0, 0.0, 0.0, -2.0, 0.3, 0.1]}
#: [B=2, T=4]: the last step of row 0 and the last two of row 1 are padding
MASK = torch.tensor([[True, True, True, False], [True, True, False, False]])


def _nll(spec, demo, mask) -> float:
    """A plain-Python mean of -log p (the constant heads' ``BIAS``) over the steps ``mask`` selects, summed
    over agents."""
    total = 0.0
    for g, n in spec.teams.items():
        logp = log_softmax(BIAS[g])
        for i in range(n):
            acts = demo[g, "action"][..., i][mask].tolist()
            total += -sum(logp[a] for a in acts) / len(acts)
    return total


def test_bc_ignores_padded_steps(fc_spec):
    policy = make_policy(fc_spec, H, "attention")
    constant_heads(policy, BIAS)
    demo = make_batch(fc_spec, (2, 4), H, training=False)
    del demo["perception", "rhs"], demo["action", "rhs"]
    demo["collector", "mask"] = MASK
    for g in fc_spec.groups:  # padding: the least likely action everywhere
        worst = min(range(len(BIAS[g])), key=lambda a: BIAS[g][a])
        demo[g, "action"][~MASK] = worst
    assert BCLoss(policy)(demo)["loss_bc"].item() == pytest.approx(_nll(fc_spec, demo, MASK), rel=1e-5)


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


def test_torchrl_loss_mask_key_names_the_mask_or_turns_it_off(fc_spec):
    """TorchRL's ``LossModule.loss_mask_key``: a NestedKey reads the mask there, ``None`` counts every step
    (the padding too), ``"auto"`` is the default ``("collector", "mask")``; a bad value is refused."""
    policy = make_policy(fc_spec, H, "attention")
    constant_heads(policy, BIAS)
    demo = make_batch(fc_spec, (2, 4), H, training=False)
    del demo["perception", "rhs"], demo["action", "rhs"]

    def nll(mask):
        return _nll(fc_spec, demo, mask)

    for g in fc_spec.groups:
        worst = min(range(len(BIAS[g])), key=lambda a: BIAS[g][a])
        demo[g, "action"][~MASK] = worst
    loss = BCLoss(policy)
    assert loss.loss_mask_key == ("collector", "mask")
    demo["my", "valid"] = MASK
    loss.loss_mask_key = ("my", "valid")
    assert loss.tensor_keys.mask == ("my", "valid") and ("my", "valid") in loss.in_keys
    assert loss(demo)["loss_bc"].item() == pytest.approx(nll(MASK), rel=1e-5)
    demo["collector", "mask"] = MASK
    loss.loss_mask_key = None
    assert None not in loss.in_keys and loss.loss_mask_key is None
    assert nll(torch.ones_like(MASK)) != pytest.approx(nll(MASK), rel=1e-3)
    assert loss(demo)["loss_bc"].item() == pytest.approx(nll(torch.ones_like(MASK)), rel=1e-5)
    loss.loss_mask_key = "auto"
    assert loss.loss_mask_key == ("collector", "mask")
    assert loss(demo)["loss_bc"].item() == pytest.approx(nll(MASK), rel=1e-5)
    with pytest.raises(InputError, match="loss_mask_key must be 'auto', None or a NestedKey"):
        loss.loss_mask_key = 3


def test_loss_mask_key_reaches_every_term_of_mixture_loss(fc_spec):
    policy, critic = make_policy(fc_spec, H, "attention"), make_critic(fc_spec, H, shuffle=False)
    loss = MixTURELoss(policy, critic, make_discriminator(fc_spec, "mixed", shuffle=False),
                       make_mim_decoder(fc_spec, H, "mlp"), bc_coef=0.3, own_fire_coef=1.0)
    terms = [loss.ppo, loss.bc, loss.mim, loss.disc, loss.own_fire]
    loss.loss_mask_key = "valid"
    assert all(t.tensor_keys.mask == "valid" for t in [loss, *terms])
    loss.loss_mask_key = None
    assert all(t.tensor_keys.mask is None and t.loss_mask_key is None for t in [loss, *terms])
    assert None not in loss.in_keys and all(None not in t.in_keys for t in terms)
