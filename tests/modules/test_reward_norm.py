"""Reward normalisation by the running std of the discounted reward sum, against a hand loop."""

from __future__ import annotations

import math

import pytest
import torch
from batches import make_spec
from tensordict import TensorDict

from mixture.modules import RewardNormalizer


def _td(spec, rewards):  # rewards[g]: [E, T, n, 1]
    E, T = next(iter(rewards.values())).shape[:2]
    nxt = TensorDict(
        {g: TensorDict({"reward": r.clone()}, [E, T, r.shape[2]]) for g, r in rewards.items()}, [E, T]
    )
    return TensorDict({"next": nxt}, [E, T])


def test_single_stream_by_hand():
    spec = make_spec("pp-5x5", n_predator=1)
    rewards = [1.0, 0.0, 2.0, -1.0]
    norm = RewardNormalizer(spec, gamma=0.5)
    out = norm(_td(spec, {"predator": torch.tensor(rewards).reshape(1, 4, 1, 1)}))[
        "next", "predator", "reward"
    ]
    # G: 1, 0.5, 2.25, 0.125 ; population std of the G seen so far (1 before two samples)
    gs, expected = [], []
    g = 0.0
    for r in rewards:
        g = 0.5 * g + r
        gs.append(g)
        if len(gs) < 2:
            std = 1.0
        else:
            m = sum(gs) / len(gs)
            std = math.sqrt(sum((x - m) ** 2 for x in gs) / len(gs))
        expected.append(r / (std + 1e-8))
    torch.testing.assert_close(out.flatten(), torch.tensor(expected))


def test_state_carries_over_between_calls_and_agents_are_separate():
    spec = make_spec("fc-5x5")
    gen = torch.Generator().manual_seed(0)
    r = {
        g: torch.randn(3, 10, n, 1, generator=gen) * (1 + torch.arange(n).view(1, 1, n, 1))
        for g, n in spec.teams.items()
    }
    whole = RewardNormalizer(spec)(_td(spec, r))
    split = RewardNormalizer(spec)
    a = split(_td(spec, {g: x[:, :4] for g, x in r.items()}))
    b = split(_td(spec, {g: x[:, 4:] for g, x in r.items()}))
    for g in spec.groups:
        joined = torch.cat([a["next", g, "reward"], b["next", g, "reward"]], 1)
        torch.testing.assert_close(joined, whole["next", g, "reward"])
    # perception agents have different reward scales: their std differs
    s = split.std("perception")
    assert s[1] > s[0]


def test_statistics_pool_every_parallel_env():
    """The std at step t >= 1 is the population std of the discounted sums G of *all* envs up to t (a second
    formula: keep every G and call ``statistics.pstdev``), not of one env's stream; 1 at the first step."""
    import statistics

    spec = make_spec("pp-5x5", n_predator=1)
    gen = torch.Generator().manual_seed(1)
    E, T = 3, 5
    scale = torch.tensor([1.0, 10.0, 0.1]).reshape(E, 1, 1, 1)  # envs on very different scales
    r = torch.randn(E, T, 1, 1, generator=gen) * scale
    out = RewardNormalizer(spec, gamma=0.9)(_td(spec, {"predator": r}))["next", "predator", "reward"]
    seen, g = [], [0.0] * E
    expected = torch.zeros(E, T)
    for t in range(T):
        for e in range(E):
            g[e] = 0.9 * g[e] + r[e, t, 0, 0].item()
        seen += g
        std = statistics.pstdev(seen) if t >= 1 else 1.0
        for e in range(E):
            expected[e, t] = r[e, t, 0, 0].item() / (std + 1e-8)
    torch.testing.assert_close(out[..., 0, 0], expected)


def test_first_step_of_many_envs_with_one_reward_is_not_divided_by_zero():
    """At the first step every env's G is its first reward: 8 envs paying the same -0.05 step penalty have a
    spread of 0 there. The std is 1 at that step (as for one stream), then the pooled std of both steps: by
    hand, G_0 = -0.05 and G_1 = 0.9 * -0.05 - 0.05 = -0.095 in every env, so std = (0.095 - 0.05) / 2."""
    spec = make_spec("pp-5x5", n_predator=1)
    r = torch.full((8, 3, 1, 1), -0.05)
    out = RewardNormalizer(spec, gamma=0.9)(_td(spec, {"predator": r}))["next", "predator", "reward"]
    torch.testing.assert_close(out[:, 0, 0, 0], torch.full((8,), -0.05 / (1 + 1e-8)))
    torch.testing.assert_close(out[:, 1, 0, 0], torch.full((8,), -0.05 / (0.0225 + 1e-8)))


def test_state_dict_loads_into_a_fresh_normaliser_and_continues_the_same_way():
    spec = make_spec("fc-5x5")
    gen = torch.Generator().manual_seed(2)
    r = {g: torch.randn(4, 6, n, 1, generator=gen) for g, n in spec.teams.items()}
    first = {g: x[:, :3] for g, x in r.items()}
    rest = {g: x[:, 3:] for g, x in r.items()}
    trained = RewardNormalizer(spec)
    trained(_td(spec, first))
    fresh = RewardNormalizer(spec)
    fresh.load_state_dict(trained.state_dict())
    a, b = trained(_td(spec, rest)), fresh(_td(spec, rest))
    for g in spec.groups:
        torch.testing.assert_close(a["next", g, "reward"], b["next", g, "reward"])
    # a state saved before the time-step counter existed (it had seen data) resumes with the std in use
    old = {k: v for k, v in trained.state_dict().items() if not k.startswith("steps_")}
    again = RewardNormalizer(spec)
    again.load_state_dict(old)
    assert all(int(getattr(again, f"steps_{g}")) >= 2 for g in spec.groups)


@pytest.mark.filterwarnings("ignore:.*meta parameter")
def test_load_state_dict_keeps_the_running_return_on_the_module_device():
    """The running return ``ret_g`` is resized at load: it must land where the module is, not where the
    checkpoint was (``meta`` stands in for a GPU here)."""
    spec = make_spec("pp-5x5", n_predator=2)
    saved = RewardNormalizer(spec, gamma=0.5)
    saved(_td(spec, {"predator": torch.ones(3, 4, 2, 1)}))  # ret_predator becomes [3, 2, 1]
    norm = RewardNormalizer(spec, gamma=0.5).to("meta")
    norm.load_state_dict(saved.state_dict())
    assert norm.ret_predator.shape == (3, 2, 1)
    assert {b.device.type for b in norm.buffers()} == {"meta"}
