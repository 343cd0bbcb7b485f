"""The policy inside a real env rollout: primer carries the state, recompute matches the collection."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import Compose, InitTracker, TransformedEnv
from torchrl.modules import set_recurrent_mode

from mixture.modules import make_critic, make_policy

envs = pytest.importorskip("mixture.envs")
if not hasattr(envs, "make"):
    pytest.skip("mixture.envs.make not available yet", allow_module_level=True)

H = 16


@pytest.mark.parametrize("preset,overrides", [("fc-5x5", {}), ("pcp-5x5", {"comm_size": 4})])
def test_rollout_carries_hidden_state_and_recomputes_exactly(preset, overrides):
    base = envs.make(preset, num_envs=3, seed=0, **overrides)
    policy = make_policy(envs.resolve(preset, **overrides), H, "attention")
    env = TransformedEnv(base, Compose(InitTracker(), policy.make_tensordict_primer()))
    with torch.no_grad():
        data = env.rollout(12, policy, break_when_any_done=False)  # [num_envs, T]
    assert data.batch_size == (3, 12)
    done = data["next", "done"][:, :-1, 0]
    for g in policy.agent_groups.groups:
        rhs, nxt = data[g, "rhs"], data["next", g, "rhs"]
        # the primer carried the state: next rhs of t is the rhs of t+1 inside an episode ...
        torch.testing.assert_close(nxt[:, :-1][~done], rhs[:, 1:][~done])
        # ... and it is zero at the first step
        assert rhs[:, 0].abs().max() == 0
        assert nxt.abs().max() > 0
    with set_recurrent_mode(True):
        evaluated = policy.evaluate(data.clone())
    for g, (lp, _) in policy.log_prob(evaluated, data).items():
        torch.testing.assert_close(lp, data[g, "action_log_prob"], atol=1e-5, rtol=1e-5)
    v = make_critic(envs.resolve(preset, **overrides), H)(data.clone())
    assert all(v[g, "state_value"].shape == (3, 12, n, 1) for g, n in policy.agent_groups.teams.items())


def test_policy_runs_inside_a_torchrl_collector():
    from torchrl.collectors import Collector
    from torchrl.envs import Compose, InitTracker, TransformedEnv

    from mixture.envs import make
    from mixture.modules import make_policy

    policy = make_policy("pcp-5x5", width=16, comm="attention")
    env = TransformedEnv(
        make("pcp-5x5", num_envs=4, seed=0), Compose(InitTracker(), policy.make_tensordict_primer())
    )
    collector = Collector(
        env, policy, frames_per_batch=32, total_frames=-1, auto_register_policy_transforms=False
    )
    data = collector.rollout()
    assert data.shape == (4, 8)
    rhs, nxt = data["predator", "rhs"], data["next", "predator", "rhs"]
    carried = ~data["next", "done"][:, :-1, 0]
    assert (rhs[:, 1:][carried] == nxt[:, :-1][carried]).all()  # hidden state carried between steps
    assert rhs[:, 1:].abs().sum() > 0
    collector.shutdown()
