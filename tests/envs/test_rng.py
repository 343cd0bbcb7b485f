"""The per-env random streams: the look-ahead of all-env ``randint`` draws changes no value."""

import pytest
import torch

from mixture.envs import rng as rng_mod
from mixture.envs.rng import StreamRNG


def _script(r: StreamRNG) -> list[torch.Tensor]:
    """A mix of all-env randint draws (look-ahead), subset draws, reseeding and state round trips."""
    out = []
    r.seed(torch.arange(3) * 11 + 5)
    for _ in range(9):
        out.append(r.randint(None, 2, 10).clone())
    out.append(r.uniform(torch.tensor([1]), 3))  # moves env 1's counter only
    for _ in range(5):
        out.append(r.randint(None, 2, 10).clone())
    out.append(r.randint(None, 3, 7).clone())  # another shape
    saved = r.state_dict()
    for _ in range(3):
        out.append(r.randint(None, 2, 10).clone())
    r.load_state_dict(saved)
    for _ in range(3):
        out.append(r.randint(None, 2, 10).clone())
    r.counters[0] += 100  # a direct write to the state
    out.append(r.randint(None, 2, 10).clone())
    r.seed(torch.arange(3))
    out.append(r.randint(None, 2, 10).clone())
    out.append(r.counters.clone())
    return out


def test_lookahead_draws_equal_one_by_one_draws(monkeypatch):
    ahead = _script(StreamRNG(3))
    monkeypatch.setattr(rng_mod, "AHEAD_CALLS", 1)  # n < 4: every call hashes its own values
    plain = _script(StreamRNG(3))
    assert len(ahead) == len(plain)
    for a, b in zip(ahead, plain):
        assert torch.equal(a, b)


@pytest.mark.parametrize("num_envs", [1, 5, 4096])
def test_randint_is_in_range_and_advances_every_counter(num_envs):
    r = StreamRNG(num_envs)
    r.seed(torch.arange(num_envs))
    draws = torch.stack([r.randint(None, 2, 6) for _ in range(70)])  # crosses a look-ahead block
    assert draws.min() >= 0 and draws.max() <= 5
    assert (r.counters == 70).all()
    assert len(set(draws[:, 0, 0].tolist())) > 1
