"""PPOLoss against hand-computed values; GAE on a hand-made trajectory."""

from __future__ import annotations

import math

import pytest
import torch
from batches import make_batch, make_spec
from loss_helpers import constant_critic, constant_heads, log_softmax, ppo_by_hand

from mixture.modules import make_critic, make_policy
from mixture.objectives import PPOLoss

H = 8
BIAS = {"perception": [0.0, 1.0, -1.0, 0.5, 2.0], "action": [1.0, 0.0, 0.0, -2.0, 0.3, 0.1]}


def test_ppo_loss_by_hand(fc_spec):
    policy, critic = make_policy(fc_spec, H, "attention"), make_critic(fc_spec, H)
    constant_heads(policy, BIAS)
    values = {"perception": 0.25, "action": -0.5}
    constant_critic(critic, values)
    td = make_batch(fc_spec, (2, 3), H)
    out = PPOLoss(policy, critic)(td)
    objective, critic_loss = ppo_by_hand(td, fc_spec, BIAS, values)
    assert out["loss_objective"].item() == pytest.approx(objective, rel=1e-5, abs=1e-6)
    assert out["loss_critic"].item() == pytest.approx(critic_loss, rel=1e-5)
    assert "loss_entropy" not in out.keys()


def test_entropy_bonus_by_hand(fc_spec):
    policy, critic = make_policy(fc_spec, H, "none"), make_critic(fc_spec, H)
    constant_heads(policy, BIAS)
    out = PPOLoss(policy, critic, entropy_coeff=0.1)(make_batch(fc_spec, (2, 3), H))
    ent = {g: -sum(math.exp(x) * x for x in log_softmax(b)) for g, b in BIAS.items()}
    expected = -0.1 * (2 * ent["perception"] + 1 * ent["action"])
    assert out["loss_entropy"].item() == pytest.approx(expected, rel=1e-5)


def test_mask_drops_padded_steps(fc_spec):
    policy, critic = make_policy(fc_spec, H, "none"), make_critic(fc_spec, H)
    constant_heads(policy, BIAS)
    constant_critic(critic, {"perception": 0.0, "action": 0.0})
    td = make_batch(fc_spec, (2, 4), H)
    td["collector", "mask"] = torch.tensor([[True, True, True, False], [True, True, True, False]])
    loss = PPOLoss(policy, critic)
    valid = loss(td[:, :3].exclude("collector"))
    # padded step holds garbage: changing it must not change the loss
    td["perception", "value_target"][:, 3] = 1e3
    td["perception", "advantage"][:, 3] = -1e3
    masked = loss(td)
    torch.testing.assert_close(masked["loss_critic"], valid["loss_critic"])
    torch.testing.assert_close(masked["loss_objective"], valid["loss_objective"])
    unmasked = loss(td.exclude("collector"))  # control: without the mask the garbage counts
    assert unmasked["loss_critic"] > masked["loss_critic"] + 1.0


def _trajectory(spec, rewards, done, terminated):
    td = make_batch(spec, (1, len(rewards)), H)
    td["next", "predator", "reward"] = torch.tensor(rewards).reshape(1, -1, 1, 1)
    td["next", "predator", "done"] = torch.tensor(done).reshape(1, -1, 1, 1)
    td["next", "predator", "terminated"] = torch.tensor(terminated).reshape(1, -1, 1, 1)
    return td


def test_gae_by_hand():
    """gamma 0.9, lambda 0.5, V = 0.5 everywhere, rewards 1, 0, 2, episode ends after step 1."""
    spec = make_spec("pp-5x5", n_predator=1)
    policy, critic = make_policy(spec, H, "none"), make_critic(spec, H)
    constant_critic(critic, {"predator": 0.5})
    loss = PPOLoss(policy, critic, gamma=0.9, lmbda=0.5)
    # time limit at step 1 (done, not terminated): treated as terminal by default, as the original
    td = loss.compute_advantage(
        _trajectory(spec, [1.0, 0.0, 2.0], [False, True, False], [False, False, False])
    )
    # A2 = 2 + .9*.5 - .5 = 1.95 ; A1 = 0 - .5 = -.5 ; A0 = (1 + .45 - .5) + .45 * A1 = .725
    torch.testing.assert_close(td["predator", "advantage"].flatten(), torch.tensor([0.725, -0.5, 1.95]))
    torch.testing.assert_close(td["predator", "value_target"].flatten(), torch.tensor([1.225, 0.0, 2.45]))
    # bootstrapping through the truncation when asked: A1 = 0 + .45 - .5 = -.05 ; A0 = .95 + .45 * -.05
    loss.set_keys(terminated="terminated")
    td = loss.compute_advantage(
        _trajectory(spec, [1.0, 0.0, 2.0], [False, True, False], [False, False, False])
    )
    torch.testing.assert_close(td["predator", "advantage"].flatten(), torch.tensor([0.9275, -0.05, 1.95]))


def test_gae_heterogeneous_group_shapes():
    spec = make_spec("pcp-10x10", n_capture=2)
    policy, critic = make_policy(spec, H, "none"), make_critic(spec, H)
    td = PPOLoss(policy, critic).compute_advantage(make_batch(spec, (4, 6), H))
    assert td["predator", "advantage"].shape == (4, 6, 3, 1)
    assert td["capture", "advantage"].shape == (4, 6, 2, 1)


def test_clear_errors(fc_spec):
    policy, critic = make_policy(fc_spec, H, "none"), make_critic(fc_spec, H)
    loss = PPOLoss(policy, critic)
    td = make_batch(fc_spec, (2, 3), H)
    del td["action", "advantage"]
    with pytest.raises(KeyError, match=r"missing key \('action', 'advantage'\)"):
        loss(td)
    td = make_batch(fc_spec, (2, 3), H)
    td["action", "action_log_prob"] = torch.zeros(2, 3, 1, 5)
    with pytest.raises(ValueError, match="do not match"):
        loss(td)
    with pytest.raises(ValueError, match=r"\[B, T\]"):
        loss(make_batch(fc_spec, (3,), H)[0])
