"""8-step segments of demonstrations for recurrent BC."""

from __future__ import annotations

import pytest
import torch

from mixture.data import EPISODE_KEY, episode_lengths, load_demos, save_demos
from mixture.data.segments import MASK_KEY, SEGMENT_KEY, iter_segments, segment_buffer, split_segments


def test_split_segments_shape_mask_is_init(pp_demos):
    segs = split_segments(pp_demos)
    lengths = episode_lengths(pp_demos)
    n_seg = int(((lengths + 7) // 8).sum())
    assert segs.batch_size == (n_seg, 8)
    mask = segs[MASK_KEY]
    assert int(mask.sum()) == pp_demos.shape[0]
    # real steps, in row order, are exactly the dataset in its order
    real = segs[mask]
    assert (real.exclude("collector") == pp_demos.exclude("collector")).all()
    assert torch.equal(real[EPISODE_KEY], pp_demos[EPISODE_KEY])
    # padding only at the end of a segment; a segment never crosses episodes
    assert torch.equal(mask, mask.cummin(1).values)
    ids = segs[EPISODE_KEY]
    assert (ids == ids[:, :1]).all()
    # is_init: only at position 0, exactly for the first segment of each episode
    is_init = segs["is_init"].squeeze(-1)
    assert not is_init[:, 1:].any()
    assert torch.equal(is_init[:, 0], segs[SEGMENT_KEY][:, 0] == 0)
    assert int(is_init.sum()) == lengths.numel()
    # only the last segment of an episode can be short; padded steps repeat the last real transition
    short = mask.sum(1) < 8
    last_of_ep = torch.ones(n_seg, dtype=torch.bool)
    last_of_ep[:-1] = ids[1:, 0] != ids[:-1, 0]
    assert not (short & ~last_of_ep).any()
    for r in short.nonzero().squeeze(-1)[:10].tolist():
        k = int(mask[r].sum())
        obs = segs["predator", "observation"][r]
        assert (obs[k:] == obs[k - 1]).all()
        assert segs["next", "done"][r, k - 1].all()  # the episode ends on the last real step


def test_segment_buffer_epoch_covers_every_segment_once(pp_demos):
    rb = segment_buffer(pp_demos, batch_size=8, seed=0)
    segs = split_segments(pp_demos)
    seen = []
    for mb in rb:
        assert mb.batch_size[1:] == (8,) and mb.shape[0] <= 8
        seen.append(mb["index"][:, 0])  # the buffer's item index (one item = one segment)
        assert mb[MASK_KEY].shape == mb.batch_size
    idx = torch.cat(seen)
    assert torch.equal(idx.sort().values, torch.arange(segs.shape[0]))
    # seeded: same order again
    rb2 = segment_buffer(pp_demos, batch_size=8, seed=0)
    assert torch.equal(torch.cat([mb["index"][:, 0] for mb in rb2]), idx)


def test_iter_segments_from_a_loaded_dataset(tmp_path, pp_demos):
    td = load_demos(save_demos(pp_demos, tmp_path / "d"))
    n = sum(mb.shape[0] for mb in iter_segments(td, batch_size=16, shuffle=False))
    assert n == split_segments(pp_demos).shape[0]


@pytest.mark.parametrize("fixture", ["pp_demos", "pcp_comm_demos"])
def test_slice_sampler_segments(fixture, request):
    demos = request.getfixturevalue(fixture)
    rb = segment_buffer(demos, batch_size=32, aligned=False, seed=0)
    mb = rb.sample()
    assert mb.batch_size == (32, 8)
    mask = mb[MASK_KEY]
    assert torch.equal(mask, mask.cummin(1).values) and mask[:, 0].all()
    ids = mb[EPISODE_KEY]
    idx = mb["index"].reshape(32, 8)  # storage index of every transition
    for r in range(32):
        k = int(mask[r].sum())
        assert (ids[r, :k] == ids[r, 0]).all()  # one episode per row
        assert torch.equal(idx[r, :k], idx[r, 0] + torch.arange(k))  # consecutive transitions
        # is_init is the dataset's episode start flag, not a slice-start marker
        assert torch.equal(mb["is_init"][r, :k], demos["is_init"][idx[r, :k]])
    for g in ("predator",):
        assert mb[g, "observation"].shape[:3] == (32, 8, demos[g, "observation"].shape[1])


@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_bad_segment_length_or_batch_is_named(pp_demos, bad):
    with pytest.raises(ValueError, match=rf"seg_len must be a positive integer, got {bad!r}"):
        split_segments(pp_demos, bad)
    with pytest.raises(ValueError, match=rf"batch_size must be a positive integer, got {bad!r}"):
        segment_buffer(pp_demos, 8, bad)
