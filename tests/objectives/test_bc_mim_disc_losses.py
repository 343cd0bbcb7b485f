"""BCLoss, MIMLoss and DiscriminatorLoss against hand-computed values."""

from __future__ import annotations

import math

import pytest
import torch
from batches import make_batch, make_spec
from loss_helpers import constant_heads, log_softmax
from torchrl.modules import set_recurrent_mode

from mixture.modules import make_discriminator, make_mim_decoder, make_policy
from mixture.objectives import BCLoss, DiscriminatorLoss, MIMLoss

H = 8
BIAS = {"perception": [0.0, 1.0, -1.0, 0.5, 2.0], "action": [1.0, 0.0, 0.0, -2.0, 0.3, 0.1]}


def test_bc_loss_by_hand(fc_spec):
    policy = make_policy(fc_spec, H, "attention")
    constant_heads(policy, BIAS)
    demo = make_batch(fc_spec, (3, 4), H, training=False)
    del demo["perception", "rhs"], demo["action", "rhs"]  # demos carry no hidden state
    expected = 0.0
    for g, n in fc_spec.teams.items():
        logp = log_softmax(BIAS[g])
        for i in range(n):
            acts = demo[g, "action"][..., i].flatten().tolist()
            expected += -sum(logp[a] for a in acts) / len(acts)
    out = BCLoss(policy, coef=0.5)(demo)
    assert out["loss_bc"].item() == pytest.approx(0.5 * expected, rel=1e-5)


def test_bc_loss_with_messages_by_hand():
    spec = make_spec("pp-5x5", n_predator=2, comm_size=3)
    policy = make_policy(spec, H, "none")
    constant_heads(
        policy, {"predator": [0.0, 1.0, 2.0, 3.0, 4.0, 0.5, 0.0, -0.5]}
    )  # 5 actions then 3 messages
    demo = make_batch(spec, (2, 3), H, training=False)
    la, lm = log_softmax([0.0, 1.0, 2.0, 3.0, 4.0]), log_softmax([0.5, 0.0, -0.5])
    expected = 0.0
    for i in range(2):
        a = demo["predator", "action"][..., i].flatten().tolist()
        m = demo["predator", "message"][..., i].flatten().tolist()
        expected += -sum(la[x] + lm[y] for x, y in zip(a, m)) / len(a)
    assert BCLoss(policy)(demo)["loss_bc"].item() == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("kind", ["mlp", "attention"])
def test_mim_loss_by_hand(fc_spec, kind):
    policy = make_policy(fc_spec, H, "attention")
    decoder = make_mim_decoder(fc_spec, H, kind)
    last = decoder.nets["perception"][-1] if kind == "mlp" else decoder.out
    with torch.no_grad():  # constant prediction c
        c = torch.linspace(-1, 1, H)
        if kind == "mlp":
            for net in decoder.nets.values():
                net[-1].weight.zero_()
                net[-1].bias.copy_(c)
        else:
            last.weight.zero_()
            last.bias.copy_(c)
    td = make_batch(fc_spec, (2, 5), H)
    with set_recurrent_mode(True):
        h = policy.evaluate(td.clone())
    expected = 0.0
    for g, n in fc_spec.teams.items():
        for i in range(n):
            expected += ((c - h[g, "embedding"][..., i, :]) ** 2).mean().item()
    out = MIMLoss(policy, decoder, coef=0.1)(td)
    assert out["loss_mim"].item() == pytest.approx(0.1 * expected, rel=1e-5)


@pytest.mark.parametrize("kind", ["decentralized", "centralized", "mixed"])
def test_discriminator_loss_by_hand(fc_spec, kind):
    d = make_discriminator(fc_spec, kind)
    b = 0.3
    with torch.no_grad():
        for net in d.nets.values():
            net[-1].weight.zero_()
            net[-1].bias.fill_(b)
    pol = make_batch(fc_spec, (6,), training=False, seed=1)
    exp = make_batch(fc_spec, (4,), training=False, seed=2)
    out = DiscriminatorLoss(d)(pol, exp)
    # -log D(expert) - log(1 - D(policy)) with D = sigmoid(b)
    expected = math.log(1 + math.exp(-b)) + math.log(1 + math.exp(b))
    assert out["loss_discriminator"].item() == pytest.approx(expected, rel=1e-6)
    assert out["d_expert"].item() == pytest.approx(1 / (1 + math.exp(-b)), rel=1e-6)


def test_discriminator_loss_pools_agents_and_reads_expert_key(fc_spec):
    d = make_discriminator(fc_spec, "decentralized")
    with torch.no_grad():  # perception D logit = 1, action D logit = -2
        for g, v in (("perception", 1.0), ("action", -2.0)):
            d.nets[g][-1].weight.zero_()
            d.nets[g][-1].bias.fill_(v)
    td = make_batch(fc_spec, (5,), training=False)
    td["expert"] = make_batch(fc_spec, (5,), training=False, seed=3)
    out = DiscriminatorLoss(d)(td)
    sp = lambda x: math.log1p(math.exp(x))  # noqa: E731  softplus
    # 3 agents pooled: 2 perception + 1 action, each mean over agents and samples
    expected = (2 * sp(-1.0) + sp(2.0)) / 3 + (2 * sp(1.0) + sp(-2.0)) / 3
    assert out["loss_discriminator"].item() == pytest.approx(expected, rel=1e-6)


def test_discriminator_diagnostics_read_only_valid_steps(fc_spec):
    """d_expert / d_policy average D over the valid steps, as loss_discriminator does. By hand first (the
    last layers' weights zeroed: D = sigmoid(1) for perception, sigmoid(-2) for action agents); then with
    the padded steps' inputs changed, the masked diagnostics equal those of the valid step 0 alone."""
    d = make_discriminator(fc_spec, "decentralized")
    with torch.no_grad():
        for g, v in (("perception", 1.0), ("action", -2.0)):
            d.nets[g][-1].weight.zero_()
            d.nets[g][-1].bias.fill_(v)
    pol = make_batch(fc_spec, (3, 4), training=False, seed=1)
    exp = make_batch(fc_spec, (3, 4), training=False, seed=2)
    mask = torch.zeros(3, 4, dtype=torch.bool)
    mask[:, 0] = True
    pol["collector", "mask"] = exp["collector", "mask"] = mask
    s = lambda x: 1 / (1 + math.exp(-x))  # noqa: E731
    want = (2 * s(1.0) + s(-2.0)) / 3  # pooled over 2 perception + 1 action agents
    out = DiscriminatorLoss(d)(pol, exp)
    assert out["d_expert"].item() == pytest.approx(want, rel=1e-6)
    for td in (pol, exp):
        for g in fc_spec.groups:
            td[g, "observation"][:, 1:] = 1e4
    with torch.no_grad():
        for net in d.nets.values():
            net[-1].weight.fill_(1.0)
    moved = DiscriminatorLoss(d)(pol, exp)
    unmasked = DiscriminatorLoss(d)(pol.exclude("collector"), exp.exclude("collector"))
    assert moved["d_expert"].item() != pytest.approx(unmasked["d_expert"].item())
    # on the valid steps alone: D of the unchanged step-0 inputs (computed on step 0 by itself)
    step0 = DiscriminatorLoss(d)(pol[:, :1].exclude("collector"), exp[:, :1].exclude("collector"))
    assert moved["d_expert"].item() == pytest.approx(step0["d_expert"].item(), rel=1e-6)
    assert moved["d_policy"].item() == pytest.approx(step0["d_policy"].item(), rel=1e-6)


def test_gradient_penalty_is_positive_and_differentiable(fc_spec):
    d = make_discriminator(fc_spec, "mixed")
    loss = DiscriminatorLoss(d, gp_coef=10.0)
    out = loss(make_batch(fc_spec, (8,), training=False), make_batch(fc_spec, (8,), training=False, seed=5))
    assert out["loss_gradient_penalty"].item() > 0
    out["loss_gradient_penalty"].backward()
    # the penalty is on d logit / d input: it reaches every weight (the last bias does not enter it)
    assert all(net[0].weight.grad.abs().sum() > 0 for net in d.nets.values())


def test_discriminator_optimizer_honours_lr(fc_spec):
    """The original's bug (docs/original.md#discriminator-learning-rate): it ignored lr, trained at 1e-3."""
    opt = DiscriminatorLoss(make_discriminator(fc_spec, "mixed")).make_optimizer(lr=1e-5)
    assert opt.param_groups[0]["lr"] == 1e-5


def test_discriminator_loss_without_expert_fails_clearly(fc_spec):
    with pytest.raises(KeyError, match="no expert data"):
        DiscriminatorLoss(make_discriminator(fc_spec))(make_batch(fc_spec, (3,), training=False))
