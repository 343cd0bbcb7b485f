"""8-step segments of demonstrations for recurrent (T-BPTT) behaviour cloning (docs/original.md#bctrainer).

Two ways to cut a flat demo set (``[T]``, whole episodes, ``("collector", "traj_ids")`` episode ids):

* :func:`split_segments` / ``segment_buffer(aligned=True)`` (default): MixTURE's segments, a new segment at
  every episode start and then every 8 steps, so segments never cross episodes. Every segment is one
  item of a ``TensorDictReplayBuffer``; minibatches are ``[batch, 8]``.
* ``segment_buffer(aligned=False)``: TorchRL's ``SliceSampler`` (``traj_key=("collector", "traj_ids")``,
  ``slice_len=8``, ``strict_length=False``, ``output_layout="batch_time"``) drawing 8-step windows at
  random offsets inside episodes (with replacement).

Either way a segment batch is ``[n_seg, 8]`` with

* ``("collector", "mask")`` ``[n_seg, 8]`` bool: True on real steps. A segment shorter than 8 (the tail of
  an episode) is padded by repeating its last real transition; losses built on ``LossModule`` drop the
  padded steps automatically (``("collector", "mask")`` is one of TorchRL's automatic loss-mask keys).
* ``"is_init"`` ``[n_seg, 8, 1]`` bool: True exactly at the episode starts (so at position 0 of the
  segments that start an episode), False elsewhere, padding included.

Hidden state: demonstrations store none, so a recurrent module (``GRUModule`` in recurrent mode uses the
stored ``rhs`` at position 0, zeros when absent) starts *every* segment from zeros, episode start or not.
A segment that does not start an episode keeps ``is_init=False`` so that a trainer can tell it apart and
carry the hidden state from the previous segment of the same episode instead, as the original BC does:
aligned segments carry ``("collector", "traj_ids")`` (episode) and ``("collector", "segment")`` (index of
the segment within its episode; consecutive segments of an episode are consecutive rows of
:func:`split_segments`).
"""

from __future__ import annotations

import numbers

import torch
from tensordict import TensorDictBase
from torchrl.data import (
    LazyTensorStorage,
    SamplerWithoutReplacement,
    SliceSampler,
    TensorDictReplayBuffer,
)

from mixture.errors import InputError

from .demos import EPISODE_KEY, episode_lengths

SEG_LEN = 8
MASK_KEY = ("collector", "mask")
SEGMENT_KEY = ("collector", "segment")

__all__ = ["MASK_KEY", "SEGMENT_KEY", "SEG_LEN", "iter_segments", "segment_buffer", "split_segments"]


def _positive_int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise InputError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def split_segments(demos: TensorDictBase, seg_len: int = SEG_LEN) -> TensorDictBase:
    """Cut a flat demo set ``[T]`` into MixTURE's segments ``[n_seg, seg_len]``.

    A segment starts at every episode start and after every ``seg_len`` steps inside an episode. Adds
    ``("collector", "mask")`` (real steps), ``("collector", "segment")`` (segment index within its
    episode, ``[n_seg, seg_len]``) and rewrites ``"is_init"`` to True only at real episode starts.
    """
    if demos.batch_dims != 1:
        raise InputError(f"split_segments needs a flat [T] demo set, got batch {tuple(demos.batch_size)}")
    seg_len = _positive_int(seg_len, "seg_len")
    lengths = episode_lengths(demos)
    ep_start = torch.cumsum(lengths, 0) - lengths
    n_seg_ep = (lengths + seg_len - 1) // seg_len  # segments per episode
    seg_ep = torch.repeat_interleave(torch.arange(lengths.numel()), n_seg_ep)
    first_seg = torch.cumsum(n_seg_ep, 0) - n_seg_ep
    seg_in_ep = torch.arange(seg_ep.numel()) - first_seg[seg_ep]
    start = ep_start[seg_ep] + seg_in_ep * seg_len  # [n_seg]
    seg_n = torch.minimum(lengths[seg_ep] - seg_in_ep * seg_len, torch.tensor(seg_len))
    offs = torch.arange(seg_len)
    mask = offs.unsqueeze(0) < seg_n.unsqueeze(1)  # [n_seg, seg_len]
    idx = start.unsqueeze(1) + torch.minimum(offs.unsqueeze(0), (seg_n - 1).unsqueeze(1))
    segs = demos[idx.reshape(-1)].reshape(idx.shape)
    segs = segs.clone() if segs.is_memmap() else segs
    is_init = torch.zeros(*idx.shape, 1, dtype=torch.bool)
    is_init[:, 0, 0] = seg_in_ep == 0
    segs.set("is_init", is_init)
    segs.set(MASK_KEY, mask)
    segs.set(SEGMENT_KEY, seg_in_ep.unsqueeze(1).expand(idx.shape).clone())
    return segs


def segment_buffer(demos: TensorDictBase, seg_len: int = SEG_LEN, batch_size: int = 32, *,
                   aligned: bool = True, drop_last: bool = False, shuffle: bool = True,
                   seed: int | None = None) -> TensorDictReplayBuffer:
    """A ``TensorDictReplayBuffer`` whose samples are ``[batch_size, seg_len]`` segments of ``demos``.

    ``aligned=True``: the items are :func:`split_segments`, drawn without replacement (``for mb in rb:``
    walks one epoch; ``shuffle=False`` keeps dataset order). ``aligned=False``: a ``SliceSampler`` over the
    flat transitions (random 8-step windows inside episodes, with replacement; ``rb.sample()``): TorchRL's
    sampler draws an episode uniformly, then a window in it, so a transition of a short episode is drawn
    more often than one of a long episode, and the first / last steps of a long one less than its middle.
    ``seed`` seeds the sampler (``torch.Generator``).
    """
    seg_len, batch_size = _positive_int(seg_len, "seg_len"), _positive_int(batch_size, "batch_size")
    gen = torch.Generator().manual_seed(int(seed)) if seed is not None else None
    if aligned:
        segs = split_segments(demos, seg_len)
        storage = LazyTensorStorage(segs.shape[0])
        sampler = SamplerWithoutReplacement(drop_last=drop_last, shuffle=shuffle)
        rb = TensorDictReplayBuffer(storage=storage, sampler=sampler, batch_size=batch_size)
        if gen is not None:
            rb.set_rng(gen)
        rb.extend(segs)
        return rb
    sampler = SliceSampler(slice_len=seg_len, traj_key=EPISODE_KEY, strict_length=False,
                           output_layout="batch_time", init_key=None, truncated_key=None,
                           cache_values=True)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(demos.shape[0]), sampler=sampler,
                                batch_size=batch_size * seg_len)
    if gen is not None:
        rb.set_rng(gen)
    rb.extend(demos)
    return rb


def iter_segments(demos: TensorDictBase, seg_len: int = SEG_LEN, batch_size: int = 32, *,
                  shuffle: bool = True, drop_last: bool = False, seed: int | None = None):
    """Yield one epoch of aligned segment minibatches ``[batch_size, seg_len]`` (the last may be smaller
    unless ``drop_last``)."""
    yield from segment_buffer(demos, seg_len, batch_size, aligned=True, drop_last=drop_last,
                              shuffle=shuffle, seed=seed)
