"""PPOLoss paths the first-level tests miss: the diagnostics, GAE with a critic that reads the other agents'
actions, the root-level ``done`` fallback, bootstrapping through a truncation, and TorchRL's value-estimator
API. Expected values come from plain-Python loops, not from the code under test."""

from __future__ import annotations

import math

import pytest
import torch
from batches import make_batch, make_spec
from loss_helpers import constant_critic, constant_heads, log_softmax
from tensordict import TensorDict

from mixture.modules import make_critic, make_policy
from mixture.objectives import PPOLoss

H = 8
BIAS = {"perception": [0.0, 1.0, -1.0, 0.5, 2.0], "action": [1.0, 0.0, 0.0, -2.0, 0.3, 0.1]}


def test_clip_fraction_and_kl_by_hand(fc_spec):
    policy, critic = make_policy(fc_spec, H, "none"), make_critic(fc_spec, H)
    constant_heads(policy, BIAS)
    td = make_batch(fc_spec, (2, 5), H)  # stored log-probs uniform in (-2, 0]: ratios on both sides of 1
    out = PPOLoss(policy, critic)(td)
    clip = kl = 0.0
    n_agents = 0
    for g, n in fc_spec.teams.items():
        logp = log_softmax(BIAS[g])
        for i in range(n):
            a = td[g, "action"][..., i].flatten().tolist()
            old = td[g, "action_log_prob"][..., i].flatten().tolist()
            ratios = [math.exp(logp[x] - o) for x, o in zip(a, old)]
            clip += sum(abs(r - 1) > 0.2 for r in ratios) / len(ratios)
            kl += sum((r - 1) - math.log(r) for r in ratios) / len(ratios)
            n_agents += 1
    assert 0 < clip / n_agents < 1
    assert out["clip_fraction"].item() == pytest.approx(clip / n_agents, rel=1e-6)
    assert out["kl_approx"].item() == pytest.approx(kl / n_agents, rel=1e-5)


def _action_sensitive_critic(spec):
    critic = make_critic(spec, H, shuffle=False)
    with torch.no_grad():  # undo the x0.01 head scale: the other agents' actions move V visibly
        for net in critic.nets.values():
            net[-1].weight.mul_(100.0)
    return critic


def _values(critic, spec, obs, actions):
    """``{g: V [E, T, n_g]}`` of the critic on the given observations and actions."""
    td = TensorDict({g: TensorDict({"observation": obs[g], "action": actions[g]}, obs[g].shape[:-1])
                     for g in spec.groups}, obs[spec.groups[0]].shape[:2])
    out = critic(td)
    return {g: out[g, "state_value"][..., 0] for g in spec.groups}


def _gae_loop(r, v, v_next, done, terminated, gamma, lmbda):
    """Textbook GAE over one row (lists over t)."""
    adv, last = [0.0] * len(r), 0.0
    for t in reversed(range(len(r))):
        delta = r[t] + gamma * (1 - terminated[t]) * v_next[t] - v[t]
        last = delta + gamma * lmbda * (1 - done[t]) * last
        adv[t] = last
    return adv


def _expected_gae(td, spec, critic, next_actions, gamma, lmbda, done_key="done", term_key="terminated"):
    obs = {g: td[g, "observation"] for g in spec.groups}
    nobs = {g: td["next", g, "observation"] for g in spec.groups}
    v = _values(critic, spec, obs, {g: td[g, "action"] for g in spec.groups})
    vn = _values(critic, spec, nobs, next_actions)
    out = {}
    for g, n in spec.teams.items():
        adv = torch.zeros(*td.shape, n)
        for e in range(td.shape[0]):
            for i in range(n):
                done = td["next", done_key][e, :, 0].float().tolist()
                term = td["next", term_key][e, :, 0].float().tolist()
                r = td["next", g, "reward"][e, :, i, 0].tolist()
                adv[e, :, i] = torch.tensor(_gae_loop(r, v[g][e, :, i].tolist(), vn[g][e, :, i].tolist(),
                                                      done, term, gamma, lmbda))
        out[g] = adv
    return out


def test_gae_critic_of_the_next_state_reads_the_next_actions():
    """V(s_{t+1}) is evaluated with a_{t+1} (the last step of a row: a_T stands in)."""
    spec = make_spec("pp-5x5", n_predator=3)
    policy, critic = make_policy(spec, H, "none"), _action_sensitive_critic(spec)
    td = make_batch(spec, (2, 5), H)
    loss = PPOLoss(policy, critic, gamma=0.9, lmbda=0.7)
    a = td["predator", "action"]
    nxt = {"predator": torch.cat([a[:, 1:], a[:, -1:]], 1)}
    expected = _expected_gae(td, spec, critic, nxt, 0.9, 0.7)
    loss.compute_advantage(td)
    got = td["predator", "advantage"][..., 0]
    torch.testing.assert_close(got, expected["predator"], rtol=1e-5, atol=1e-5)
    # control: with a_t in place of a_{t+1} the advantages are measurably different
    wrong = _expected_gae(td, spec, critic, {"predator": a}, 0.9, 0.7)
    assert (wrong["predator"] - expected["predator"]).abs().max() > 1e-3


@pytest.mark.parametrize("lead", [(1,), (2, 1)])  # [E, T] and [A, E, T] batches
def test_root_done_is_used_when_groups_carry_none(lead):
    """Envs that only write the root ``("next", "done")`` (TorchRL's single-group layout) still cut GAE."""
    spec = make_spec("pp-5x5", n_predator=1)
    policy, critic = make_policy(spec, H, "none"), make_critic(spec, H)
    constant_critic(critic, {"predator": 0.5})
    td = make_batch(spec, (*lead, 3), H)
    td["next", "predator", "reward"] = torch.tensor([1.0, 0.0, 2.0]).expand(*lead, 3).reshape(*lead, 3, 1, 1)
    del td["next", "predator", "done"], td["next", "predator", "terminated"]
    td["next", "done"] = torch.tensor([False, True, False]).expand(*lead, 3).reshape(*lead, 3, 1).clone()
    td["next", "terminated"] = torch.zeros(*lead, 3, 1, dtype=torch.bool)
    PPOLoss(policy, critic, gamma=0.9, lmbda=0.5).compute_advantage(td)
    # same numbers as test_ppo_loss.test_gae_by_hand: A = .725, -.5, 1.95
    expected = torch.tensor([0.725, -0.5, 1.95]).expand(*lead, 3)
    torch.testing.assert_close(td["predator", "advantage"][..., 0, 0], expected)


def test_truncation_bootstraps_with_this_episodes_actions_not_the_next_ones():
    """At a truncated step the next episode's first actions are unrelated to s_{t+1}: a_t stands in."""
    spec = make_spec("pp-5x5", n_predator=3)
    policy, critic = make_policy(spec, H, "none"), _action_sensitive_critic(spec)
    td = make_batch(spec, (1, 4), H)
    td["next", "done"][0, 1] = True  # time limit after step 1, the next episode starts at step 2
    td["next", "predator", "done"][0, 1] = True
    loss = PPOLoss(policy, critic, gamma=0.9, lmbda=0.7)
    loss.set_keys(terminated="terminated")  # bootstrap through truncations
    a = td["predator", "action"]
    nxt = torch.cat([a[:, 1:], a[:, -1:]], 1)
    nxt[:, 1] = a[:, 1]
    expected = _expected_gae(td, spec, critic, {"predator": nxt}, 0.9, 0.7)
    loss.compute_advantage(td)
    got = td["predator", "advantage"][..., 0]
    torch.testing.assert_close(got, expected["predator"], rtol=1e-5, atol=1e-5)
    # and the first actions of the next episode do not reach step 1's advantage
    before = td["predator", "advantage"][0, 1].clone()
    td["predator", "action"][0, 2] = (td["predator", "action"][0, 2] + 1) % spec.n_actions["predator"]
    loss.compute_advantage(td)
    torch.testing.assert_close(td["predator", "advantage"][0, 1], before)


def test_make_value_estimator_gae_is_torchrl_api():
    from torchrl.objectives import ValueEstimators

    spec = make_spec("pp-5x5", n_predator=1)
    policy, critic = make_policy(spec, H, "none"), make_critic(spec, H)
    constant_critic(critic, {"predator": 0.5})
    loss = PPOLoss(policy, critic)
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.9, lmbda=0.5)
    td = make_batch(spec, (1, 3), H)
    td["next", "predator", "reward"] = torch.tensor([1.0, 0.0, 2.0]).reshape(1, 3, 1, 1)
    td["next", "predator", "done"][0, 1] = True
    loss.value_estimator(td)  # TorchRL's call: the estimator writes advantage / value_target in place
    torch.testing.assert_close(td["predator", "advantage"].flatten(), torch.tensor([0.725, -0.5, 1.95]))
    torch.testing.assert_close(td["predator", "value_target"].flatten(), torch.tensor([1.225, 0.0, 2.45]))
    with pytest.raises(NotImplementedError, match="GAE"):
        loss.make_value_estimator(ValueEstimators.TD0)
    # TorchRL's string alias and its default keyword arguments (``differentiable``) are accepted too
    from torchrl.objectives.utils import default_value_kwargs

    again = PPOLoss(policy, critic)
    again.make_value_estimator("gae", **{**default_value_kwargs(ValueEstimators.GAE), "gamma": 0.9,
                                         "lmbda": 0.5})
    assert again.value_type == ValueEstimators.GAE
    td2 = make_batch(spec, (1, 3), H)
    td2["next", "predator", "reward"] = torch.tensor([1.0, 0.0, 2.0]).reshape(1, 3, 1, 1)
    td2["next", "predator", "done"][0, 1] = True
    again.value_estimator(td2)
    torch.testing.assert_close(td2["predator", "advantage"].flatten(), torch.tensor([0.725, -0.5, 1.95]))
    with pytest.raises(NotImplementedError, match="GAE"):
        again.make_value_estimator("td0")


def test_gae_values_of_one_state_agree_under_the_critic_shuffle():
    """The critic draws one within-class order per call: V(s_{t+1}) in delta_t and the baseline V(s_{t+1}) of
    step t+1 must come from the same call, or GAE's V terms stop cancelling. Recovered from the advantages:
    delta_t = A_t - g l A_{t+1}, and V'(s_{t+1}) = (delta_t - r_t + V_t) / g must equal state_value[t+1]."""
    spec = make_spec("pp-5x5", n_predator=4)  # 4 receivers x 3! orders: two calls agree by chance < 1e-3
    policy = make_policy(spec, H, "none")
    critic = make_critic(spec, H, shuffle=True)
    with torch.no_grad():  # an order-sensitive critic: undo the x0.01 head scale
        for net in critic.nets.values():
            net[-1].weight.mul_(100.0)
    td = make_batch(spec, (2, 6), H)
    g, gamma, lmbda = "predator", 0.9, 0.7
    # a consistent rollout: within a row, s_{t+1} and a_{t+1} are the next step's
    td["next", g, "observation"][:, :-1] = td[g, "observation"][:, 1:]
    PPOLoss(policy, critic, gamma=gamma, lmbda=lmbda).compute_advantage(td)
    adv, v = td[g, "advantage"][..., 0], td[g, "state_value"][..., 0]
    r = td["next", g, "reward"][..., 0]
    delta = adv[:, :-1] - gamma * lmbda * adv[:, 1:]
    v_next_used = (delta - r[:, :-1] + v[:, :-1]) / gamma
    torch.testing.assert_close(v_next_used, v[:, 1:], rtol=1e-4, atol=1e-4)
