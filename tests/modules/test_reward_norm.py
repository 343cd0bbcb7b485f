"""Reward normalisation by the running std of the discounted reward sum, against a hand loop."""

from __future__ import annotations

import math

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
    """The std at step t is the population std of the discounted sums G of *all* envs up to t (a second
    formula: keep every G and call ``statistics.pstdev``), not of one env's stream."""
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
        std = statistics.pstdev(seen)
        for e in range(E):
            expected[e, t] = r[e, t, 0, 0].item() / (std + 1e-8)
    torch.testing.assert_close(out[..., 0, 0], expected)
