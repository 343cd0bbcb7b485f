"""OwnCellFireLoss (not the paper's): the value by hand, where its gradient goes, its place in MixTURELoss."""

from __future__ import annotations

import math

import pytest
import torch
from batches import make_batch, make_spec
from torchrl.modules import set_recurrent_mode

from mixture.errors import InputError
from mixture.modules import make_critic, make_policy
from mixture.modules.spec import MissingKeyError
from mixture.objectives import BCLoss, MixTURELoss, OwnCellFireLoss

H = 8


def _labelled(spec, batch, seed):
    td = make_batch(spec, batch, H, seed=seed)
    gen = torch.Generator().manual_seed(seed + 100)
    n = spec.teams["action"]
    td["action", "own_cell_fire"] = torch.randint(0, 2, (*batch, n, 1), generator=gen).float()
    return td


def test_value_is_the_masked_per_agent_mean_cross_entropy_summed_over_agents():
    """A tiny case by hand: logits z = w.c + b from the evaluated comm embedding, loss = coef * sum_i of the
    mean over valid steps of -(y log s(z) + (1-y) log(1-s(z))), written with math.log on Python floats."""
    spec = make_spec("fc-5x5")
    policy = make_policy(spec, H, "attention")
    loss = OwnCellFireLoss(policy, coef=0.7)
    td = _labelled(spec, (2, 3), seed=0)
    td["collector", "mask"] = torch.tensor([[True, True, False], [True, False, False]])
    out = loss(td)
    with torch.no_grad(), set_recurrent_mode(True):  # what a LossModule's forward runs the policy in
        ev = policy.evaluate(td.copy())
    c = ev["action", "comm_embedding"]  # [2, 3, n, F]
    w, b = loss.head.weight[0].tolist(), loss.head.bias.item()
    y = td["action", "own_cell_fire"]
    mask = td["collector", "mask"].tolist()
    n = spec.teams["action"]
    expected, hits, cells = 0.0, 0, 0
    for i in range(n):
        total, count = 0.0, 0
        for bi in range(2):
            for t in range(3):
                if not mask[bi][t]:
                    continue
                z = sum(wk * ck for wk, ck in zip(w, c[bi, t, i].tolist())) + b
                s = 1 / (1 + math.exp(-z))
                label = float(y[bi, t, i, 0])
                total += -(label * math.log(s) + (1 - label) * math.log(1 - s))
                count += 1
                hits += (z > 0) == (label > 0.5)
                cells += 1
        expected += total / count
    assert out["loss_own_fire"].item() == pytest.approx(0.7 * expected, rel=1e-5)
    assert out["own_fire_accuracy"].item() == pytest.approx(hits / cells, abs=1e-6)


def test_its_gradient_reaches_the_perception_agents_through_the_messages():
    """The point of the term: the action agents' prediction is trained through the attention channel into
    the perception agents' encoder (what they say), not only into the action agents' own weights."""
    spec = make_spec("fc-5x5")
    policy = make_policy(spec, H, "attention")
    loss = OwnCellFireLoss(policy, coef=1.0)
    loss(_labelled(spec, (2, 4), seed=1))["loss_own_fire"].backward()
    enc = policy.encoder.nets["perception"].encoder.weight
    assert enc.grad is not None and enc.grad.abs().sum() > 0
    assert loss.head.weight.grad.abs().sum() > 0
    # without communication the perception agents get nothing from it
    policy_nc = make_policy(spec, H, "none")
    loss_nc = OwnCellFireLoss(policy_nc, coef=1.0)
    loss_nc(_labelled(spec, (2, 4), seed=1))["loss_own_fire"].backward()
    g = policy_nc.encoder.nets["perception"].encoder.weight.grad
    assert g is None or g.abs().sum() == 0


def test_in_mixture_loss_it_adds_the_expert_segments_term_and_nothing_else_changes():
    spec = make_spec("fc-5x5")
    torch.manual_seed(0)
    policy, critic = make_policy(spec, H, "attention"), make_critic(spec, H)
    base = MixTURELoss(policy, critic, bc_coef=0.3, mim_coef=0.0)
    torch.manual_seed(0)
    policy2, critic2 = make_policy(spec, H, "attention"), make_critic(spec, H)
    with_aux = MixTURELoss(policy2, critic2, bc_coef=0.3, mim_coef=0.0, own_fire_coef=0.5)
    td, demo = _labelled(spec, (3, 4), seed=0), _labelled(spec, (2, 4), seed=1)
    torch.manual_seed(1)  # the critic's within-class shuffle draws from the global RNG: the same draws
    out = base(td, demo)
    torch.manual_seed(1)
    out_aux = with_aux(td, demo)
    for key in ("loss_objective", "loss_critic", "loss_bc"):
        torch.testing.assert_close(out[key], out_aux[key])
    term = with_aux.own_fire
    expected = term(td)["loss_own_fire"] + term(demo)["loss_own_fire"]
    torch.testing.assert_close(out_aux["loss_own_fire"], expected)
    assert "loss_own_fire" not in out.keys()
    assert {"loss_own_fire", "own_fire_accuracy"} <= set(with_aux.out_keys)
    # the head is a policy parameter (the policy optimiser steps it), built after the other modules
    assert any(p is term.head.weight for p in with_aux.policy_parameters())
    # BCLoss with the same term: the BC value is unchanged, the term is the expert segments' one
    bc = BCLoss(policy2, 0.3, own_fire=term)(demo)
    torch.testing.assert_close(bc["loss_bc"], out_aux["loss_bc"])
    torch.testing.assert_close(bc["loss_own_fire"], term(demo)["loss_own_fire"])


def test_bad_input_is_named():
    spec = make_spec("fc-5x5")
    policy = make_policy(spec, H, "attention")
    loss = OwnCellFireLoss(policy)
    with pytest.raises(MissingKeyError, match="own_cell_fire"):
        loss(make_batch(spec, (2, 3), H))
    td = make_batch(spec, (2, 3), H)
    td["action", "own_cell_fire"] = torch.zeros(2, 3, spec.teams["action"], 2)
    with pytest.raises(InputError, match=r"own_cell_fire.*expected"):
        loss(td)
    with pytest.raises(InputError, match="no group 'action'"):
        OwnCellFireLoss(make_policy(make_spec("pp-5x5"), H, "attention"))


def test_set_keys_reaches_the_own_fire_term_and_a_nested_expert_key_is_found():
    """MixTURELoss.set_keys(mask=..., label=...) renames the own-fire term's keys too (it kept the default
    mask: its loss averaged over padded steps), and an expert batch under a nested key is read (it was
    looked up among the top-level keys only: BC and the discriminator silently dropped out)."""
    spec = make_spec("fc-5x5")
    torch.manual_seed(0)
    policy, critic = make_policy(spec, H, "attention"), make_critic(spec, H, shuffle=False)
    loss = MixTURELoss(policy, critic, bc_coef=0.3, mim_coef=0.0, own_fire_coef=0.5)
    td, demo = _labelled(spec, (3, 4), seed=0), _labelled(spec, (3, 4), seed=1)  # a nested td: same batch
    mask = torch.ones(3, 4, dtype=torch.bool)
    mask[:, 2:] = False  # padded steps, whose labels the loss must not read
    td["collector", "mask"] = mask
    expected = loss(td, demo)

    other = td.clone()
    other["valid"] = other.pop(("collector", "mask"))
    other["action", "fire_here"] = other.pop(("action", "own_cell_fire"))
    other["action", "fire_here"][:, 2:] = 1 - other["action", "fire_here"][:, 2:]  # flipped where padded
    other["data", "expert"] = demo.clone()
    other["data", "expert", "action", "fire_here"] = other["data", "expert"].pop(("action", "own_cell_fire"))
    loss.set_keys(mask="valid", label="fire_here", expert=("data", "expert"))
    assert loss.own_fire.tensor_keys.mask == "valid" and loss.own_fire.tensor_keys.label == "fire_here"
    assert ("action", "fire_here") in loss.in_keys
    got = loss(other)
    assert {"loss_bc", "loss_own_fire"} <= set(got.keys())
    for key in expected.keys():
        torch.testing.assert_close(got[key], expected[key], msg=key)
