"""The experts on the real batched envs: smoke-level performance, rollout / collector compatibility."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import InitTracker, TransformedEnv

from mixture.envs import make
from mixture.experts import make_expert
from mixture.experts.evaluate import episode_lengths

#: Paper Table 3 means (steps) and the episodes this test spends on each (the FC expert is ~20x slower).
#: benchmarks/expert_table.py measures all nine presets on 1000 episodes (every one within 2 %).
TABLE3_5X5 = {"pp-5x5": (8.573, 1000), "pcp-5x5": (9.677, 1000), "fc-5x5": (14.439, 300)}


@pytest.mark.parametrize("preset", list(TABLE3_5X5))
def test_experts_reproduce_table3_on_5x5(preset):
    """The ±4 % bar of docs/experts.md, widened only by the sampling error of the mean (3 standard
    errors: fc-5x5's episode lengths have a std of ~9 steps)."""
    ref, n = TABLE3_5X5[preset]
    lengths, won = episode_lengths(preset, n, seed=123, return_won=True)
    assert len(lengths) == n
    assert won.mean() >= 0.95
    sem = lengths.std() / len(lengths) ** 0.5
    assert abs(lengths.mean() - ref) < 0.04 * ref + 3 * sem, (lengths.mean(), ref, sem)


def test_rollout_with_auto_reset_and_no_break():
    env = make("pcp-5x5", num_envs=8, seed=0)
    td = env.rollout(60, make_expert(env, seed=0), break_when_any_done=False)
    assert td.batch_size == torch.Size([8, 60])
    for g in env.config.groups:
        a = td[g, "action"]
        assert a.dtype == torch.int64 and a.shape == (8, 60, env.config.teams[g])
    # many episodes finished and were restarted inside the rollout
    assert td["next", "done"].sum() > 16


def test_rollout_breaking_on_done():
    env = make("fc-5x5", num_envs=4, seed=1)
    td = env.rollout(80, make_expert(env, seed=1), break_when_any_done=True)
    assert td["next", "done"][:, -1].any()


def test_collector_with_init_tracker_and_comm_env():
    from torchrl.collectors import Collector

    env = TransformedEnv(make("pp-10x10", num_envs=4, seed=0, comm_size=26), InitTracker())
    policy = make_expert(env, seed=0)
    collector = Collector(env, policy, frames_per_batch=4 * 40, total_frames=4 * 80)
    n_done, lengths = 0, []
    for batch in collector:
        done = batch["next", "done"][..., 0]
        n_done += int(done.sum())
        lengths += batch["next", "episode_len"][..., 0][done].tolist()
        assert (batch["predator", "message"] == 0).all()  # the expert does not talk
    collector.shutdown()
    assert n_done >= 8
    assert sum(lengths) / len(lengths) < 30


def test_expert_ignores_the_global_state():
    env = make("fc-10x10", num_envs=6, seed=3)
    td = env.reset()
    a = make_expert(env, seed=5)(td.clone())
    scrambled = td.clone()
    if "state" in scrambled.keys():
        scrambled["state"] = torch.rand_like(scrambled["state"])
    b = make_expert(env, seed=5)(scrambled)
    for g in env.config.groups:
        assert torch.equal(a[g, "action"], b[g, "action"])


def test_simple_fire_commander_preset():
    lengths, won = episode_lengths("fc-human-easy", 40, seed=0, return_won=True)
    assert won.mean() >= 0.9


@pytest.mark.parametrize("preset", ["pp-5x5", "fc-5x5"])
def test_expert_under_joint_message_action_plays_as_in_the_plain_comm_env(preset):
    """Under JointMessageAction a group's action is ``move * comm_size + message``: the expert writes its
    moves that way (with the silent message), so the team plays exactly the episodes of the plain comm env."""
    from mixture.envs import JointMessageAction

    M = 26
    plain = make(preset, num_envs=16, seed=3, comm_size=M)
    folded = TransformedEnv(make(preset, num_envs=16, seed=3, comm_size=M), JointMessageAction())
    a = plain.rollout(25, make_expert(plain, seed=0), break_when_any_done=False)
    b = folded.rollout(25, make_expert(folded, seed=0), break_when_any_done=False)
    for g in plain.config.groups:
        assert "message" not in b[g].keys()
        torch.testing.assert_close(b[g, "action"] // M, a[g, "action"])
        assert (b[g, "action"] % M == 0).all()  # 0: the "no message" of an env without a null message
    torch.testing.assert_close(b["next", "done"], a["next", "done"])
    assert a["next", "won"].sum() > 0


def test_expert_refuses_an_env_whose_action_size_it_does_not_know():
    from torchrl.data import Categorical, Composite

    from mixture.errors import InputError

    class Wrapped:  # an env whose predator action has 7 values (neither 5 moves nor 5 x 26 joint indices)
        config = make("pp-5x5").config
        full_action_spec = Composite({"predator": Composite({"action": Categorical(7, shape=(3,))})})

    with pytest.raises(InputError, match=r"group 'predator' has 7 actions in this env; the expert writes 5"):
        make_expert(Wrapped())
