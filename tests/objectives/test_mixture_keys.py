"""MixTURELoss as a TorchRL ``LossModule``: ``set_keys`` reaches every term, one copy of each coefficient,
TorchRL's coefficient spellings, ``in_keys`` / ``out_keys``, and the MIM ``detach_target`` option."""

from __future__ import annotations

import warnings

import pytest
import torch
from batches import make_batch, make_spec
from torchrl.modules import set_recurrent_mode

from mixture.modules import make_critic, make_discriminator, make_mim_decoder, make_policy
from mixture.objectives import MIMLoss, MixTURELoss, PPOLoss

H = 8


def _loss(spec, **kw):
    policy, critic = make_policy(spec, H, "attention"), make_critic(spec, H, shuffle=False)
    disc = make_discriminator(spec, "mixed", shuffle=False)
    dec = make_mim_decoder(spec, H, "attention")
    return MixTURELoss(policy, critic, disc, dec, bc_coef=0.3, mim_coef=0.2, **kw)


def _renamed(td, leaves):
    out = td.clone()
    for g in td.keys():
        if g in ("next", "is_init", "collector"):
            continue
        for old, new in leaves.items():
            if (g, old) in out.keys(True):
                out.set((g, new), out.get((g, old)))
                del out[g, old]
    return out


def test_set_keys_reaches_every_term():
    """Renamed leaves + set_keys give exactly the losses of the default layout (PPO incl. the critic's
    inputs, BC, MIM and the discriminator's mask, and the expert sub-TensorDict)."""
    spec = make_spec("pp-5x5", comm_size=3)
    torch.manual_seed(0)
    loss = _loss(spec)
    td = make_batch(spec, (3, 4), H, seed=0)
    demo = make_batch(spec, (3, 4), H, seed=1, training=False)  # under td["expert"]: the same batch
    mask = torch.ones(3, 4, dtype=torch.bool)
    mask[:, -1] = False
    td["collector", "mask"] = mask
    td["expert"] = demo
    torch.manual_seed(1)
    expected = loss(td)

    leaves = {"action": "act", "message": "msg", "action_log_prob": "old_lp", "advantage": "adv",
              "value_target": "vt"}
    other = _renamed(td.exclude("expert"), leaves)
    other["demo"] = _renamed(demo, {"action": "act", "message": "msg"})
    other["valid"] = other.pop(("collector", "mask"))
    loss.set_keys(action="act", message="msg", sample_log_prob="old_lp", advantage="adv",
                  value_target="vt", mask="valid", expert="demo")
    assert loss.ppo.tensor_keys.action == loss.bc.tensor_keys.action == "act"
    assert loss.mim.tensor_keys.mask == loss.disc.tensor_keys.mask == "valid"
    assert {("predator", "act"), ("predator", "msg"), "valid", "demo"} <= set(loss.in_keys)
    assert ("predator", "action") not in loss.in_keys
    torch.manual_seed(1)
    got = loss(other)
    for key in expected.keys():
        torch.testing.assert_close(got[key], expected[key], msg=key)
    # the renamed GAE reads the renamed actions too
    traj = make_batch(spec, (2, 5), H, seed=3)
    ref = loss.ppo.__class__(loss.policy, loss.critic).compute_advantage(traj.clone())
    loss.compute_advantage(renamed := _renamed(traj, {"action": "act", "message": "msg"}))
    torch.testing.assert_close(renamed["predator", "adv"], ref["predator", "advantage"])


def test_each_coefficient_is_stored_once(fc_spec):
    loss = _loss(fc_spec)
    assert (loss.bc_coef, loss.mim_coef) == (0.3, 0.2) == (loss.bc.coef, loss.mim.coef)
    loss.bc_coef, loss.mim_coef = 0.7, 0.0
    assert (loss.bc.coef, loss.mim.coef) == (0.7, 0.0)
    td = make_batch(fc_spec, (3, 4), H)
    demo = make_batch(fc_spec, (2, 4), H, seed=1, training=False)
    out = loss(td, demo)
    assert "loss_mim" not in out.keys()
    loss.bc.coef = 0.0  # setting the sub-loss is the same thing
    assert loss.bc_coef == 0.0 and "loss_bc" not in loss(td, demo).keys()
    no_mim = MixTURELoss(loss.policy, loss.critic)  # no decoder: the default is no MIM term
    assert no_mim.mim_coef == 0.0
    with pytest.raises(ValueError, match="mim_coef=0.01 needs a MIM decoder"):  # it used to be dropped
        MixTURELoss(loss.policy, loss.critic, mim_coef=0.01)
    with pytest.raises(ValueError, match="needs a MIM decoder"):
        no_mim.mim_coef = 0.1


def test_torchrl_coefficient_spellings_and_deprecated_aliases(fc_spec):
    policy, critic = make_policy(fc_spec, H, "none"), make_critic(fc_spec, H)
    new = PPOLoss(policy, critic, critic_coeff=0.5, entropy_coeff=0.1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        old = PPOLoss(policy, critic, critic_coef=0.5, entropy_coef=0.1)
    assert [w.category for w in caught] == [DeprecationWarning, DeprecationWarning]
    assert (old.critic_coeff, old.entropy_coeff) == (new.critic_coeff, new.entropy_coeff) == (0.5, 0.1)
    with pytest.raises(TypeError, match="not both"):
        PPOLoss(policy, critic, critic_coeff=0.5, critic_coef=0.5)
    with pytest.raises(TypeError, match="unexpected keyword"):
        PPOLoss(policy, critic, critic_coefficient=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mixed = MixTURELoss(policy, critic, entropy_coef=0.2)
    assert mixed.ppo.entropy_coeff == 0.2


def test_in_and_out_keys_say_what_flows(fc_spec):
    loss = _loss(fc_spec)
    td = make_batch(fc_spec, (3, 4), H)
    demo = make_batch(fc_spec, (2, 4), H, seed=1, training=False)
    out = loss(td, demo)
    assert set(out.keys()) == set(loss.out_keys)
    for key in [("perception", "observation"), ("action", "action"), ("action", "advantage"),
                ("perception", "action_log_prob"), ("perception", "value_target"), "is_init", "expert"]:
        assert key in loss.in_keys, key
    loss.mim_coef = 0.0
    assert "loss_mim" not in loss.out_keys


def test_mixture_value_estimator_is_the_ppo_gae():
    from torchrl.objectives import ValueEstimators

    spec = make_spec("pp-5x5", n_predator=2)
    loss = _loss(spec)
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.5, lmbda=0.0)
    assert (loss.ppo.gamma, loss.ppo.lmbda) == (0.5, 0.0)
    td = make_batch(spec, (1, 3), H)
    a = loss.value_estimator(td.clone())
    b = PPOLoss(loss.policy, loss.critic, gamma=0.5, lmbda=0.0).compute_advantage(td.clone())
    torch.testing.assert_close(a["predator", "advantage"], b["predator", "advantage"])


def test_mim_detach_target_stops_only_the_target_gradient(fc_spec):
    """With ``detach_target`` the gradient equals that of ``mean((pred - h.detach())^2)`` written by hand;
    without it, it equals the gradient of ``mean((pred - h)^2)``; the two differ."""
    policy = make_policy(fc_spec, H, "attention")
    decoder = make_mim_decoder(fc_spec, H, "mlp", shuffle=False)
    td = make_batch(fc_spec, (2, 4), H)
    params = [p for p in policy.parameters()]

    def grads(loss_value):
        g = torch.autograd.grad(loss_value, params, allow_unused=True)
        return [torch.zeros_like(p) if x is None else x for p, x in zip(params, g)]

    def by_hand(detach):
        with set_recurrent_mode(True):
            ev = policy.evaluate(td.clone())
        pred = decoder(ev)
        total = 0.0
        for g in fc_spec.groups:
            h = ev[g, "embedding"].detach() if detach else ev[g, "embedding"]
            total = total + ((pred[g, "mim_prediction"] - h) ** 2).mean(dim=(0, 1, 3)).sum()
        return total

    for detach in (True, False):
        got = grads(MIMLoss(policy, decoder, coef=1.0, detach_target=detach)(td)["loss_mim"])
        want = grads(by_hand(detach))
        for a, b in zip(got, want):
            torch.testing.assert_close(a, b)
    on, off = (grads(MIMLoss(policy, decoder, 1.0, detach_target=d)(td)["loss_mim"]) for d in (True, False))
    assert any((a - b).abs().max() > 1e-6 for a, b in zip(on, off))


def test_every_sub_loss_says_what_it_reads_and_writes():
    """BCLoss, MIMLoss, DiscriminatorLoss and OwnCellFireLoss have TorchRL's in_keys / out_keys: each loss
    computed from ``td.select(*in_keys)`` equals the loss of the whole td, and emits exactly ``out_keys``."""
    from mixture.objectives import BCLoss, DiscriminatorLoss, OwnCellFireLoss

    spec = make_spec("fc-5x5", comm_size=3)
    torch.manual_seed(0)
    policy, dec = make_policy(spec, H, "attention"), make_mim_decoder(spec, H, "attention")
    td = make_batch(spec, (3, 4), H, seed=0)
    td["action", "own_cell_fire"] = torch.randint(0, 2, (3, 4, spec.teams["action"], 1)).float()
    td["expert"] = make_batch(spec, (3, 4), H, seed=1, training=False)
    mask = torch.ones(3, 4, dtype=torch.bool)
    mask[:, -1] = False
    td["collector", "mask"] = td["expert", "collector", "mask"] = mask
    losses = {"bc": BCLoss(policy, own_fire=OwnCellFireLoss(policy)), "mim": MIMLoss(policy, dec),
              "own_fire": OwnCellFireLoss(policy),
              "disc": DiscriminatorLoss(make_discriminator(spec, "mixed", shuffle=False), gp_coef=1.0)}
    for name, loss in losses.items():
        torch.manual_seed(1)
        whole = loss(td.clone())
        assert set(whole.keys()) == set(loss.out_keys), name
        torch.manual_seed(1)
        part = loss(td.select(*loss.in_keys))  # every in_key is there
        for key in loss.out_keys:
            torch.testing.assert_close(part[key], whole[key], msg=f"{name}: {key}")
