"""The trainer's TorchRL replay buffers (mixture.data.replay.ReplaySampler): draws without replacement from
a persistent pool, as the original sampled its experts."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import TensorDictReplayBuffer

from mixture.data.replay import ReplaySampler


def _data(n):
    return TensorDict({"x": torch.arange(n) * 10, ("g", "y"): torch.arange(n).float().unsqueeze(-1)}, [n])


def test_draws_are_a_permutation_until_fewer_than_k_remain():
    gen = torch.Generator().manual_seed(0)
    s = ReplaySampler(_data(10), gen, batch_size=3)
    assert isinstance(s.buffer, TensorDictReplayBuffer)
    first = torch.cat([s.next(3) for _ in range(3)])
    assert first.unique().numel() == 9  # three draws of a pass: no repeat
    nxt = s.next(3)  # one index left in the pass: a fresh permutation
    assert nxt.unique().numel() == 3
    # the first draw is the first permutation drawn from the generator when the sampler was made
    assert torch.equal(first, torch.randperm(10, generator=torch.Generator().manual_seed(0))[:9])


def test_a_pool_smaller_than_the_draw_is_covered_evenly():
    s = ReplaySampler(_data(10), torch.Generator().manual_seed(1), batch_size=10)
    big = s.next(25)  # whole passes, then the remainder
    counts = torch.bincount(big, minlength=10)
    assert set(counts.tolist()) <= {2, 3} and counts.sum() == 25
    assert sorted(big[:10].tolist()) == list(range(10))
    assert torch.bincount(s.next(20), minlength=10).tolist() == [2] * 10  # a multiple of the pool
    assert s.next(0).numel() == 0


def test_samples_are_the_stored_items_and_the_pointer_survives_a_checkpoint():
    data = _data(12)
    a = ReplaySampler(data, torch.Generator().manual_seed(2), batch_size=4)
    idx = a.next(4)
    got = a.get(idx)
    assert set(got.keys(True, True)) == set(data.keys(True, True))  # no "index" entry added
    assert torch.equal(got["x"], data["x"][idx]) and torch.equal(got["g", "y"], data["g", "y"][idx])
    state = a.state_dict()
    b = ReplaySampler(data, torch.Generator().manual_seed(99), batch_size=4)
    b.load_state_dict(state)
    assert torch.equal(a.next_many(4, 2), b.next_many(4, 2))  # the rest of the same pass


def test_a_legacy_pointer_loads_and_bad_input_is_refused():
    s = ReplaySampler(_data(5), torch.Generator().manual_seed(0), batch_size=2)
    s.load_state_dict({"perm": torch.tensor([4, 3, 2, 1, 0]), "pos": 2})  # mixture <= 2026-12-15 checkpoints
    assert s.next(2).tolist() == [2, 1]
    with pytest.raises(ValueError, match="non-empty"):
        ReplaySampler(_data(0), torch.Generator(), batch_size=1)
    with pytest.raises(ValueError, match="3 items for a buffer of 5"):
        s.fill(_data(3))
