"""The losses' contracts that mutation testing (docs/testing.md) found untested: error messages that name
the loss and the key, the [B, T] requirement, masked diagnostics, advantage layouts and eps, the
documented defaults, TorchRL's value-estimator defaults, MixTURELoss's forwarding and its expert paths,
the gradient penalty at interpolated points, and the helpers' edge cases. Expected values are computed by
hand or by a second formula."""

from __future__ import annotations

import math
import re

import pytest
import torch
from batches import make_batch, make_spec
from loss_helpers import constant_critic, constant_heads, log_softmax, ppo_by_hand
from tensordict import TensorDict

from mixture.errors import InputError
from mixture.modules import make_critic, make_discriminator, make_mim_decoder, make_policy
from mixture.objectives import BCLoss, DiscriminatorLoss, MIMLoss, MixTURELoss, PPOLoss
from mixture.objectives._utils import agent_mean, agent_standardize, make_adam, read_mask, require

H = 8
BIAS = {"perception": [0.0, 1.0, -1.0, 0.5, 2.0], "action": [1.0, 0.0, 0.0, -2.0, 0.3, 0.1]}


# ------------------------------------------------------------------ messages and input checks
@pytest.mark.parametrize("key", [("action", "advantage"), ("perception", "action_log_prob"),
                                 ("action", "value_target")])
def test_missing_keys_are_named_by_the_loss(fc_spec, key):
    """(Observations and actions are read first by the policy, whose error names it and the key.)"""
    policy, critic = make_policy(fc_spec, H, "none"), make_critic(fc_spec, H, validate=False)
    td = make_batch(fc_spec, (2, 3), H)
    del td[key]
    with pytest.raises(KeyError, match=rf"^['\"]?PPOLoss: missing key {re.escape(repr(key))}"):
        PPOLoss(policy, critic)(td)


@pytest.mark.parametrize("key", [("next", "action", "reward"), ("action", "action"), ("predator", "message"),
                                 ("perception", "observation")])
def test_missing_keys_of_the_advantage_are_named(key):
    spec = make_spec("pp-5x5", comm_size=3) if key[0] == "predator" else make_spec("fc-5x5")
    policy, critic = make_policy(spec, H, "none"), make_critic(spec, H, validate=False)
    td = make_batch(spec, (2, 3), H)
    del td[key]
    pattern = rf"^['\"]?PPOLoss\.compute_advantage: missing key {re.escape(repr(key))}"
    with pytest.raises(KeyError, match=pattern):
        PPOLoss(policy, critic).compute_advantage(td)


def test_missing_done_everywhere_is_named(fc_spec):
    policy, critic = make_policy(fc_spec, H, "none"), make_critic(fc_spec, H)
    td = make_batch(fc_spec, (2, 3), H)
    for g in fc_spec.groups:
        del td["next", g, "done"]
    del td["next", "done"]
    with pytest.raises(KeyError, match=r"^['\"]?PPOLoss\.compute_advantage: missing key \('next', 'done'\)"):
        PPOLoss(policy, critic).compute_advantage(td)


def test_value_target_of_the_wrong_shape_is_refused(fc_spec):
    policy, critic = make_policy(fc_spec, H, "none"), make_critic(fc_spec, H)
    td = make_batch(fc_spec, (2, 3), H)
    td["action", "value_target"] = torch.zeros(2, 3, 1, 2)
    pattern = r"group 'action': value \(2, 3, 1, 1\) vs value_target \(2, 3, 1, 2\)"
    with pytest.raises(InputError, match=pattern):
        PPOLoss(policy, critic)(td)


@pytest.mark.parametrize("name", ["ppo", "bc", "mim", "mixture"])
def test_a_batch_without_time_is_refused(fc_spec, name):
    policy, critic = make_policy(fc_spec, H, "attention"), make_critic(fc_spec, H)
    loss = {"ppo": lambda: PPOLoss(policy, critic), "bc": lambda: BCLoss(policy),
            "mim": lambda: MIMLoss(policy, make_mim_decoder(fc_spec, H, "mlp")),
            "mixture": lambda: MixTURELoss(policy, critic)}[name]()
    label = {"ppo": "PPOLoss", "bc": "BCLoss", "mim": "MIMLoss", "mixture": "MixTURELoss"}[name]
    flat = make_batch(fc_spec, (2, 3), H)[:, 0]  # [B]: no time dim
    pattern = rf"^{label} needs \[B, T\] .*segments \(time last\); got batch \[2\]"
    with pytest.raises(InputError, match=pattern):
        loss(flat)
    loss(make_batch(fc_spec, (2, 3), H, training=name in ("ppo", "mixture")))  # [B, T] is fine


def test_read_mask_and_require_messages():
    td = TensorDict({"m": torch.ones(3, dtype=torch.bool)}, [3, ])
    td2 = TensorDict({"m": torch.ones(2, dtype=torch.bool)}, [2])
    assert read_mask(td, "m").tolist() == [True] * 3 and read_mask(td, "other") is None
    assert read_mask(td, None) is None
    big = TensorDict({"m": torch.ones(2, 2, dtype=torch.bool)}, [2])
    with pytest.raises(ValueError, match=r"^mask 'm' has shape \(2, 2\), expected the batch \(2,\)$"):
        read_mask(big, "m")
    assert require(td2, "m", "X").shape == (2,)
    with pytest.raises(KeyError, match="^['\"]?Y: no input TensorDict"):
        require(None, "m", "Y")


# ------------------------------------------------------------------ PPO details
def test_masked_diagnostics_by_hand(fc_spec):
    policy, critic = make_policy(fc_spec, H, "none"), make_critic(fc_spec, H)
    constant_heads(policy, BIAS)
    td = make_batch(fc_spec, (2, 4), H)
    mask = torch.tensor([[True, True, False, False], [True, True, True, False]])
    td["collector", "mask"] = mask
    out = PPOLoss(policy, critic, entropy_coeff=0.3)(td)
    clip = kl = 0.0
    n = 0
    for g, k in fc_spec.teams.items():
        logp = log_softmax(BIAS[g])
        for i in range(k):
            a = td[g, "action"][..., i][mask].tolist()
            old = td[g, "action_log_prob"][..., i][mask].tolist()
            r = [math.exp(logp[x] - o) for x, o in zip(a, old)]
            clip += sum(abs(x - 1) > 0.2 for x in r) / len(r)
            kl += sum((x - 1) - math.log(x) for x in r) / len(r)
            n += 1
    assert out["clip_fraction"].item() == pytest.approx(clip / n, rel=1e-6)
    assert out["kl_approx"].item() == pytest.approx(kl / n, rel=1e-5)
    ent = {g: -sum(math.exp(x) * x for x in log_softmax(b)) for g, b in BIAS.items()}
    expected = -0.3 * (2 * ent["perception"] + ent["action"])
    assert out["loss_entropy"].item() == pytest.approx(expected, rel=1e-5)


def test_advantage_eps_is_honoured_and_both_advantage_layouts_work(fc_spec):
    policy, critic = make_policy(fc_spec, H, "none"), make_critic(fc_spec, H)
    constant_heads(policy, BIAS)
    td = make_batch(fc_spec, (2, 3), H)
    out = PPOLoss(policy, critic, advantage_eps=1.0)(td)
    assert out["loss_objective"].item() == pytest.approx(ppo_by_hand(td, fc_spec, BIAS, eps=1.0)[0], rel=1e-5)
    spec = make_spec("pp-5x5", n_predator=1)  # one agent: [B, T, 1] is both layouts' shape
    policy, critic = make_policy(spec, H, "none"), make_critic(spec, H)
    td = make_batch(spec, (2, 3), H)
    a = PPOLoss(policy, critic)(td)["loss_objective"]
    td["predator", "advantage"] = td["predator", "advantage"].squeeze(-1)  # [B, T, n] layout
    torch.testing.assert_close(PPOLoss(policy, critic)(td)["loss_objective"], a)


def test_critic_coeff_zero_removes_the_critic_term(fc_spec):
    policy, critic = make_policy(fc_spec, H, "none"), make_critic(fc_spec, H)
    calls = []
    critic.register_forward_pre_hook(lambda m, a: calls.append(1))
    td = make_batch(fc_spec, (2, 3), H)
    del td["perception", "value_target"], td["action", "value_target"]  # not needed without the term
    out = PPOLoss(policy, critic, critic_coeff=0.0)(td)
    assert "loss_critic" not in out.keys() and calls == []


def test_mixture_forwards_every_ppo_setting():
    spec = make_spec("pp-5x5", n_predator=2)
    policy, critic = make_policy(spec, H, "none"), make_critic(spec, H, shuffle=False)
    kw = dict(clip_epsilon=0.05, critic_coeff=0.5, entropy_coeff=0.2, gamma=0.8, lmbda=0.3)
    mix = MixTURELoss(policy, critic, **kw)
    ref = PPOLoss(policy, critic, **kw)
    td = make_batch(spec, (2, 4), H)
    a, b = mix(td), ref(td)
    for key in ("loss_objective", "loss_critic", "loss_entropy", "clip_fraction"):
        torch.testing.assert_close(a[key], b[key])
    torch.testing.assert_close(mix.compute_advantage(td.clone())["predator", "advantage"],
                               ref.compute_advantage(td.clone())["predator", "advantage"])
    assert PPOLoss(policy, critic, clip_epsilon=0.05)(td)["clip_fraction"] != PPOLoss(policy, critic)(td)[
        "clip_fraction"]


def test_documented_defaults():
    """The paper's values (Table 4) are the defaults a user gets."""
    spec = make_spec("fc-5x5")
    policy, critic = make_policy(spec, H, "attention"), make_critic(spec, H)
    disc, dec = make_discriminator(spec), make_mim_decoder(spec, H, "mlp")
    ppo = PPOLoss(policy, critic)
    got = (ppo.clip_epsilon, ppo.critic_coeff, ppo.entropy_coeff, ppo.gamma, ppo.lmbda, ppo.advantage_eps)
    assert got == (0.2, 1.0, 0.0, 0.99, 0.5, 1e-8)
    mix = MixTURELoss(policy, critic, disc, dec)
    assert (mix.bc_coef, mix.mim_coef, mix.discriminator_coef, mix.disc.gp_coef) == (0.1, 0.01, 1.0, 0.0)
    got = (mix.ppo.clip_epsilon, mix.ppo.critic_coeff, mix.ppo.entropy_coeff, mix.ppo.gamma)
    assert got == (0.2, 1.0, 0.0, 0.99)
    mim = MIMLoss(policy, dec)
    assert (mim.coef, mim.detach_target) == (0.01, False)
    assert BCLoss(policy).coef == 1.0 and DiscriminatorLoss(disc).gp_coef == 0.0
    pol_opt, dis_opt = mix.make_optimizers()
    assert pol_opt.param_groups[0]["lr"] == 1e-3 and dis_opt.param_groups[0]["lr"] == 1e-3
    assert DiscriminatorLoss(disc).make_optimizer().param_groups[0]["lr"] == 1e-3
    x = torch.tensor([[1.0], [1.0]])  # std 0: only eps keeps the division finite
    assert agent_standardize(x, None, 1).abs().max() == 0


def test_value_estimator_defaults_follow_torchrl():
    from torchrl.objectives import ValueEstimators

    spec = make_spec("pp-5x5", n_predator=1)
    policy, critic = make_policy(spec, H, "none"), make_critic(spec, H)
    constant_critic(critic, {"predator": 0.5})
    td = make_batch(spec, (1, 3), H)
    td["next", "predator", "reward"] = torch.tensor([1.0, 0.0, 2.0]).reshape(1, 3, 1, 1)
    td["next", "predator", "done"][0, 1] = True
    fresh = PPOLoss(policy, critic, gamma=0.9, lmbda=0.5)
    fresh.value_estimator(td)  # no make_value_estimator call: TorchRL builds the default (GAE, device=...)
    torch.testing.assert_close(td["predator", "advantage"].flatten(), torch.tensor([0.725, -0.5, 1.95]))
    loss = PPOLoss(policy, critic, gamma=0.9, lmbda=0.9)
    loss.make_value_estimator(lmbda=0.5)  # no value type: GAE; gamma unchanged
    assert (loss.value_type, loss.gamma, loss.lmbda) == (ValueEstimators.GAE, 0.9, 0.5)
    with pytest.raises(TypeError, match=r"unknown hyper-parameters \['tau'\]; allowed: gamma, lmbda"):
        loss.make_value_estimator(tau=0.1)
    mix = MixTURELoss(policy, critic)
    mix.make_value_estimator(ValueEstimators.GAE, gamma=0.7)
    assert mix.value_type == ValueEstimators.GAE and mix.value_estimator.gamma == 0.7


# ------------------------------------------------------------------ MixTURELoss: expert paths, optimisers
def test_expert_segments_without_state_or_of_another_length(fc_spec):
    """The expert rows run in the same forward as the policy rows: demos without rhs / is_init start from
    zeros (what BCLoss alone does), and expert segments of another length run separately."""
    policy, critic = make_policy(fc_spec, H, "attention"), make_critic(fc_spec, H)
    loss = MixTURELoss(policy, critic, bc_coef=1.0)
    td = make_batch(fc_spec, (3, 4), H)
    for g in fc_spec.groups:
        td[g, "rhs"] = torch.randn(3, 4, fc_spec.teams[g], 1, H)  # the policy rows carry a state
    demo = make_batch(fc_spec, (2, 4), H, seed=1, training=False).exclude("is_init")
    for g in fc_spec.groups:
        del demo[g, "rhs"]
    expected = BCLoss(policy)(demo.clone())["loss_bc"]
    torch.testing.assert_close(loss(td, demo)["loss_bc"], expected)
    short = make_batch(fc_spec, (2, 3), H, seed=2, training=False)
    torch.testing.assert_close(loss(td, short)["loss_bc"], BCLoss(policy)(short.clone())["loss_bc"])
    # an explicit expert argument wins over td["expert"]
    td["expert"] = make_batch(fc_spec, (3, 4), H, seed=5, training=False)
    torch.testing.assert_close(loss(td, demo)["loss_bc"], expected)


def test_bc_mask_is_forwarded_by_set_keys(fc_spec):
    policy, critic = make_policy(fc_spec, H, "none"), make_critic(fc_spec, H)
    constant_heads(policy, BIAS)
    loss = MixTURELoss(policy, critic, bc_coef=1.0)
    loss.set_keys(mask="valid")
    td = make_batch(fc_spec, (2, 4), H)
    demo = make_batch(fc_spec, (2, 4), H, seed=1, training=False)
    demo["valid"] = torch.tensor([[True, True, True, False], [True, False, False, False]])
    only = BCLoss(policy)
    only.set_keys(mask="valid")
    torch.testing.assert_close(loss(td, demo)["loss_bc"], only(demo)["loss_bc"])
    assert loss(td, demo)["loss_bc"] != BCLoss(policy)(demo.exclude("valid"))["loss_bc"]


def test_without_a_discriminator_parameters_and_optimisers_still_work(fc_spec):
    policy, critic = make_policy(fc_spec, H, "none"), make_critic(fc_spec, H)
    loss = MixTURELoss(policy, critic)
    assert loss.discriminator is None and loss.discriminator_parameters() == []
    params = loss.policy_parameters()
    assert {id(p) for p in params} == {id(p) for p in [*policy.parameters(), *critic.parameters()]}
    assert len(params) == len({id(p) for p in params})
    pol, dis = loss.make_optimizers(lr=2e-4, weight_decay=1e-5)
    assert dis is None
    assert pol.param_groups[0]["lr"] == 2e-4 and pol.param_groups[0]["weight_decay"] == 1e-5
    with_d = MixTURELoss(policy, critic, make_discriminator(fc_spec))
    _, dis = with_d.make_optimizers(discriminator_lr=3e-5)
    assert dis.param_groups[0]["lr"] == 3e-5


def test_make_adam_keeps_its_arguments_and_does_not_hide_mistakes():
    w = torch.nn.Parameter(torch.zeros(3))
    opt = make_adam([w], lr=0.25, weight_decay=0.5)
    assert (opt.param_groups[0]["lr"], opt.param_groups[0]["weight_decay"]) == (0.25, 0.5)
    assert opt.param_groups[0]["params"][0] is w
    with pytest.raises(TypeError):
        make_adam([w], learning_rate=0.1)


# ------------------------------------------------------------------ discriminator
def test_gradient_penalty_at_the_interpolated_points_by_a_second_formula(fc_spec):
    """Non-linear nets: the penalty equals mean((||grad D(x_hat)|| - 1)^2) with x_hat = e a + (1 - e) b,
    the per-sample e drawn as the loss draws them (same seed), the gradient taken net by net."""
    d = make_discriminator(fc_spec, "decentralized")
    pol = make_batch(fc_spec, (7,), training=False, seed=1)  # batches of different sizes: the first
    exp = make_batch(fc_spec, (4,), training=False, seed=2)  # min(4, 7) samples are paired
    loss = DiscriminatorLoss(d, gp_coef=0.5)
    torch.manual_seed(3)
    got = loss(pol, exp)["loss_gradient_penalty"]
    torch.manual_seed(3)
    f_exp, f_pol = d.features(exp), d.features(pol)
    sq = []
    e = torch.rand(4, 1, 1)  # one e per pair of samples, shared by the classes
    for g in f_exp:
        a, b = f_exp[g][:4], f_pol[g][:4]
        x = (e * a + (1 - e) * b).requires_grad_(True)
        (grad,) = torch.autograd.grad(d.nets[g](x).sum(), x)
        sq += ((grad.norm(dim=-1) - 1) ** 2).flatten().tolist()
    assert got.item() == pytest.approx(0.5 * sum(sq) / len(sq), rel=1e-5)


def test_one_valid_sample_is_its_own_mean(fc_spec):
    d = make_discriminator(fc_spec, "decentralized")
    pol = make_batch(fc_spec, (3,), training=False, seed=1)
    exp = make_batch(fc_spec, (3,), training=False, seed=2)
    pol["collector", "mask"] = torch.tensor([False, True, False])
    out = DiscriminatorLoss(d)(pol, exp)
    valid = pol[1:2].exclude("collector").clone()
    z_pol = torch.cat([d(valid)[g, "d_logit"].flatten() for g in fc_spec.groups])
    z_exp = torch.cat([d(exp.clone())[g, "d_logit"].flatten() for g in fc_spec.groups])
    expected = torch.nn.functional.softplus(-z_exp).mean() + torch.nn.functional.softplus(z_pol).mean()
    torch.testing.assert_close(out["loss_discriminator"], expected)


# ------------------------------------------------------------------ helpers
def test_agent_mean_edge_cases():
    x = torch.tensor([[[1.0, 10.0], [3.0, 30.0]]])  # [B=1, T=2, n=2]
    torch.testing.assert_close(agent_mean(x, None, 2), torch.tensor([2.0, 20.0]))
    one = torch.tensor([[False, True]])
    torch.testing.assert_close(agent_mean(x, one, 2), torch.tensor([3.0, 30.0]))  # one valid step: itself
    torch.testing.assert_close(agent_mean(x[0, 0], None, 0), x[0, 0])  # no batch dims: unchanged
    feats = torch.arange(8.0).reshape(1, 2, 2, 2)  # [B, T, n, F]: features averaged too
    torch.testing.assert_close(agent_mean(feats, None, 2), torch.tensor([2.5, 4.5]))


def test_agent_standardize_edge_cases():
    x = torch.tensor([[[1.0], [2.0], [4.0]]])  # [B=1, T=3, n=1]
    m, s = 7 / 3, math.sqrt(((1 - 7 / 3) ** 2 + (2 - 7 / 3) ** 2 + (4 - 7 / 3) ** 2) / 2)
    torch.testing.assert_close(agent_standardize(x, None, 2).flatten(),
                               torch.tensor([(v - m) / (s + 1e-8) for v in (1.0, 2.0, 4.0)]))
    assert agent_standardize(x[:, :1], None, 2).abs().max() == 0  # one sample: no spread, zeros
    two = torch.tensor([[True, False, True]])  # masked: unbiased std over the two valid entries
    m2, s2 = 2.5, math.sqrt(((1 - 2.5) ** 2 + (4 - 2.5) ** 2) / 1)
    got = agent_standardize(x, two, 2).flatten()
    assert got[0].item() == pytest.approx((1 - m2) / s2, rel=1e-6)
    assert got[2].item() == pytest.approx((4 - m2) / s2, rel=1e-6)



# ------------------------------------------------------------------ found by a second mutation run
def test_deprecated_spellings_warn_at_the_callers_line(fc_spec):
    policy, critic = make_policy(fc_spec, H, "none"), make_critic(fc_spec, H)
    with pytest.warns(DeprecationWarning, match=r"^'critic_coef' is deprecated; use 'critic_coeff'") as rec:
        PPOLoss(policy, critic, critic_coef=0.5)
    assert "mixture/objectives" not in rec[0].filename.replace("\\", "/")  # stacklevel: the caller's line
    with pytest.warns(DeprecationWarning, match=r"^'entropy_coef' is deprecated; use 'entropy_coeff'"):
        PPOLoss(policy, critic, entropy_coef=0.5)
    with pytest.warns(DeprecationWarning, match="'critic_coef' is deprecated"):
        mix = MixTURELoss(policy, critic, critic_coef=0.25)
    assert mix.ppo.critic_coeff == 0.25
    pattern = r"^MixTURELoss got unexpected keyword arguments \['critic_coefficient'\]"
    with pytest.raises(TypeError, match=pattern):
        MixTURELoss(policy, critic, critic_coefficient=0.5)


def test_mixture_gradient_penalty_and_value_type_reach_their_terms(fc_spec):
    from torchrl.objectives import ValueEstimators

    policy, critic = make_policy(fc_spec, H, "none"), make_critic(fc_spec, H)
    loss = MixTURELoss(policy, critic, make_discriminator(fc_spec), gp_coef=0.5)
    out = loss(make_batch(fc_spec, (2, 3), H), make_batch(fc_spec, (2, 3), H, seed=1, training=False))
    assert out["loss_gradient_penalty"].item() > 0
    with pytest.raises(NotImplementedError, match="only ValueEstimators.GAE"):
        loss.make_value_estimator(ValueEstimators.TD0)


def test_policy_rows_without_state_next_to_expert_rows_with_it(fc_spec):
    """The zero fill works both ways: here the expert rows carry rhs and the policy rows do not."""
    policy, critic = make_policy(fc_spec, H, "attention"), make_critic(fc_spec, H)
    loss = MixTURELoss(policy, critic, bc_coef=1.0)
    td = make_batch(fc_spec, (3, 4), H)
    for g in fc_spec.groups:
        del td[g, "rhs"]
    demo = make_batch(fc_spec, (2, 4), H, seed=1, training=False)
    expected_ppo = PPOLoss(policy, critic)(td.clone())["loss_objective"]
    out = loss(td, demo)
    torch.testing.assert_close(out["loss_objective"], expected_ppo)
    torch.testing.assert_close(out["loss_bc"], BCLoss(policy)(demo.clone())["loss_bc"])


def test_masked_entropy_with_step_dependent_logits(fc_spec):
    """Entropy from the policy's own logits, averaged over valid steps only (a second formula)."""
    from torchrl.modules import set_recurrent_mode

    policy, critic = make_policy(fc_spec, H, "none"), make_critic(fc_spec, H)
    td = make_batch(fc_spec, (2, 4), H)
    mask = torch.tensor([[True, False, False, False], [True, True, True, True]])
    td["collector", "mask"] = mask
    with torch.no_grad():  # undo the heads' x0.01 init: logits (and entropies) that differ step by step
        for head in policy.heads.heads.values():
            head.weight.mul_(300.0)
    with set_recurrent_mode(True):
        ev = policy.evaluate(td.exclude("collector").clone())
    expected = 0.0
    for g, n in fc_spec.teams.items():
        logp = ev[g, "logits"].log_softmax(-1)
        h = -(logp.exp() * logp).sum(-1)  # [B, T, n]
        expected += sum(h[..., i][mask].mean().item() for i in range(n))
    out = PPOLoss(policy, critic, entropy_coeff=1.0)(td)
    assert out["loss_entropy"].item() == pytest.approx(-expected, rel=1e-5)


def test_standardize_with_one_or_two_samples_and_several_agents():
    x1 = torch.tensor([[[1.0, 5.0]]])  # [B=1, T=1, n=2]: one sample, no spread
    assert agent_standardize(x1, None, 2).abs().max() == 0
    x2 = torch.tensor([[[1.0, 5.0], [3.0, 9.0]]])  # [1, 2, 2]: the unbiased std of two samples
    s = torch.tensor([math.sqrt(2.0), math.sqrt(8.0)])
    expected = (x2 - x2.mean(1, keepdim=True)) / (s + 1e-8)
    torch.testing.assert_close(agent_standardize(x2, None, 2), expected)


def test_one_valid_transition_of_one_agent_is_the_whole_mean():
    spec = make_spec("pp-5x5", n_predator=1)
    d = make_discriminator(spec, "decentralized")
    pol = make_batch(spec, (3,), training=False, seed=1)
    exp = make_batch(spec, (3,), training=False, seed=2)
    pol["collector", "mask"] = torch.tensor([False, True, False])
    z_pol = d(pol[1:2].exclude("collector").clone())["predator", "d_logit"].flatten()
    z_exp = d(exp.clone())["predator", "d_logit"].flatten()
    expected = torch.nn.functional.softplus(-z_exp).mean() + torch.nn.functional.softplus(z_pol).mean()
    torch.testing.assert_close(DiscriminatorLoss(d)(pol, exp)["loss_discriminator"], expected)


def test_discriminator_optimizer_takes_adam_options(fc_spec):
    opt = DiscriminatorLoss(make_discriminator(fc_spec)).make_optimizer(2e-4, weight_decay=0.1)
    assert (opt.param_groups[0]["lr"], opt.param_groups[0]["weight_decay"]) == (2e-4, 0.1)
