"""MixTURELoss: composition, which parameters each term reaches, coefficients at zero."""

from __future__ import annotations

import pytest
import torch
from batches import make_batch, make_spec

from mixture.modules import make_critic, make_discriminator, make_mim_decoder, make_policy
from mixture.objectives import BCLoss, DiscriminatorLoss, MIMLoss, MixTURELoss, PPOLoss

H = 8


def _build(spec, comm="attention", mim="attention", **kw):
    policy = make_policy(spec, H, comm)
    critic = make_critic(spec, H)
    disc = make_discriminator(spec, "mixed")
    dec = make_mim_decoder(spec, H, mim)
    return MixTURELoss(policy, critic, disc, dec, **kw), policy, critic, disc, dec


def _data(spec):
    return make_batch(spec, (3, 4), H, seed=0), make_batch(spec, (2, 4), H, seed=1, training=False)


def _grads(module):
    return {n: p.grad for n, p in module.named_parameters()}


def _touched(module):
    return {n for n, g in _grads(module).items() if g is not None and g.abs().sum() > 0}


@pytest.mark.parametrize("comm,mim", [("attention", "attention"), ("concat", "mlp")])
def test_every_parameter_gets_a_gradient_in_one_step(comm, mim):
    """The original's bug fixed (docs/original.md#untrained-modules): attention, LayerNorm, MIM decoder and
    discriminator all train."""
    spec = make_spec("fc-10x10")
    loss, *_ = _build(spec, comm, mim, bc_coef=0.1, mim_coef=0.01)
    td, demo = _data(spec)
    out = loss(td, demo)
    assert {"loss_objective", "loss_critic", "loss_bc", "loss_mim", "loss_discriminator"} <= set(out.keys())
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    untouched = [n for n, g in _grads(loss).items() if g is None or g.abs().sum() == 0]
    assert untouched == []


def test_each_term_equals_its_standalone_loss(fc_spec):
    loss, policy, critic, disc, dec = _build(
        fc_spec, shuffle_free := "none", "mlp", bc_coef=0.3, mim_coef=0.2
    )
    del shuffle_free
    for m in (critic.gather, dec.gather, disc.gather):
        for gather in m.values():
            gather.shuffle = False
    td, demo = _data(fc_spec)
    out = loss(td, demo)
    torch.testing.assert_close(out["loss_objective"], PPOLoss(policy, critic)(td)["loss_objective"])
    torch.testing.assert_close(out["loss_critic"], PPOLoss(policy, critic)(td)["loss_critic"])
    torch.testing.assert_close(out["loss_bc"], BCLoss(policy, 0.3)(demo)["loss_bc"])
    torch.testing.assert_close(out["loss_mim"], MIMLoss(policy, dec, 0.2)(td)["loss_mim"])
    torch.testing.assert_close(
        out["loss_discriminator"], DiscriminatorLoss(disc)(td, demo)["loss_discriminator"]
    )


def test_discriminator_loss_touches_no_policy_parameter(fc_spec):
    loss, policy, critic, disc, dec = _build(fc_spec)
    td, demo = _data(fc_spec)
    loss(td, demo)["loss_discriminator"].backward()
    assert _touched(policy) == set() and _touched(critic) == set() and _touched(dec) == set()
    assert _touched(disc) == {n for n, _ in disc.named_parameters()}


def test_mim_loss_reaches_encoders_grus_and_decoder(fc_spec):
    loss, policy, critic, disc, dec = _build(fc_spec, mim_coef=0.5)
    td, demo = _data(fc_spec)
    loss(td, demo)["loss_mim"].backward()
    touched = _touched(policy)
    for g in fc_spec.groups:
        assert {f"module.0.nets.{g}.encoder.weight", f"module.0.nets.{g}.gru.weight_ih_l0"} <= touched
    assert _touched(dec) == {n for n, _ in dec.named_parameters()}
    assert _touched(critic) == set() and _touched(disc) == set()


def test_bc_loss_does_not_touch_the_critic(fc_spec):
    loss, policy, critic, disc, dec = _build(fc_spec, bc_coef=1.0)
    td, demo = _data(fc_spec)
    loss(td, demo)["loss_bc"].backward()
    assert _touched(critic) == set() and _touched(disc) == set() and _touched(dec) == set()
    assert f"module.2.heads.{fc_spec.groups[0]}.weight" in _touched(policy)


def test_zero_coefficients_remove_terms_and_their_cost(fc_spec):
    loss, policy, critic, disc, dec = _build(fc_spec, bc_coef=0.0, mim_coef=0.0, discriminator_coef=0.0)
    calls = {"encoder_rows": [], "decoder": 0, "disc": 0}
    policy.encoder.register_forward_pre_hook(lambda m, a: calls["encoder_rows"].append(a[0].batch_size[0]))
    dec.register_forward_pre_hook(lambda m, a: calls.__setitem__("decoder", calls["decoder"] + 1))
    disc.nets["perception"].register_forward_pre_hook(
        lambda m, a: calls.__setitem__("disc", calls["disc"] + 1)
    )
    td, demo = _data(fc_spec)
    out = loss(td, demo)
    assert not {"loss_bc", "loss_mim", "loss_discriminator"} & set(out.keys())
    assert calls == {"encoder_rows": [3], "decoder": 0, "disc": 0}  # the demos were never run
    loss.bc_coef = 0.5  # one copy: the BC term reads it
    calls["encoder_rows"].clear()
    out = loss(td, demo)
    assert "loss_bc" in out.keys() and calls["encoder_rows"] == [5]  # one forward over 3 + 2 segments


def test_expert_under_key_and_optimizers(fc_spec):
    loss, *_ = _build(fc_spec)
    td, _ = _data(fc_spec)
    td["expert"] = make_batch(fc_spec, (3, 4), H, seed=7, training=False)
    out = loss(td)
    assert "loss_bc" in out.keys() and "loss_discriminator" in out.keys()
    pol_opt, dis_opt = loss.make_optimizers(lr=1e-3, discriminator_lr=1e-5)
    assert dis_opt.param_groups[0]["lr"] == 1e-5
    n_pol = sum(p.numel() for g in pol_opt.param_groups for p in g["params"])
    n_dis = sum(p.numel() for g in dis_opt.param_groups for p in g["params"])
    assert n_pol + n_dis == sum(p.numel() for p in loss.parameters())


def test_nan_and_missing_inputs_fail_clearly(fc_spec):
    loss, *_ = _build(fc_spec)
    td, demo = _data(fc_spec)
    bad = demo.clone()
    bad["action", "observation"][0, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        loss(td, bad)
    del td["perception", "value_target"]
    with pytest.raises(KeyError, match="value_target"):
        loss(td, demo)
