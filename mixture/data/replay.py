"""TorchRL replay buffers on the trainer's data path: demonstrations and rollout segments drawn without
replacement from a persistent shuffled pool.

``ReplaySampler(data, generator)`` puts ``data`` (a ``[N, ...]`` TensorDict: demo transitions, demo
segments, or one iteration's rollout segments) in a ``TensorDictReplayBuffer`` over a ``LazyTensorStorage``
and draws with TorchRL's ``SamplerWithoutReplacement(drop_last=True)`` on ``generator``: a draw of ``k``
items takes the next ``k`` of a random permutation, and a new permutation is drawn when fewer than ``k``
remain (the original's expert sampling, docs/original.md#discriminator-training). The pointer persists
across iterations and is in the checkpoint (:meth:`state_dict`). The first permutation is drawn when the
sampler is made.

The trainer draws a whole update's indices at once (:meth:`next_many`) and gathers them in one
:meth:`get` (the same items in the same order as one ``buffer.sample()`` per minibatch, at a fraction of
the cost: a ``sample()`` per 8-segment minibatch cost ~0.5 ms, ~2-5 % of a paper-profile step).
"""

from __future__ import annotations

import logging

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement

from mixture.errors import InputError


class ReplaySampler:
    """Draws without replacement from a TorchRL replay buffer holding ``data``; see the module docstring.

    Args:
        data: ``[N, ...]`` TensorDict (``N >= 1``); a ``[N, T]`` segment set is ``N`` items.
        generator: the ``torch.Generator`` every permutation is drawn from.
        batch_size: the usual draw (``buffer.sample()``'s; TorchRL wants it with ``drop_last``).
    """

    def __init__(self, data: TensorDictBase, generator: torch.Generator, batch_size: int = 1):
        n = data.shape[0] if data.batch_dims else 0
        if n < 1:
            raise InputError(f"ReplaySampler needs a non-empty dataset; got batch size "
                             f"{list(data.batch_size)}")
        self.n, self.gen = n, generator
        self.buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(n, ndim=1),
                                             sampler=SamplerWithoutReplacement(drop_last=True),
                                             batch_size=batch_size, generator=generator)
        self.fill(data)

    def fill(self, data: TensorDictBase) -> None:
        """Replace the buffer's contents with ``data`` (same size) and draw a fresh permutation."""
        if data.shape[0] != self.n:
            raise InputError(f"ReplaySampler.fill: {data.shape[0]} items for a buffer of {self.n}")
        self.buffer.empty()
        logger = logging.getLogger("torchrl")  # its storage logs one INFO line per buffer made: not for users
        level = logger.level
        logger.setLevel(max(level, logging.WARNING))
        try:
            self.buffer.extend(data)
        finally:
            logger.setLevel(level)
        self._reshuffle()

    def _reshuffle(self) -> None:
        """A fresh permutation, drawn as the sampler draws its own (``randperm`` on the generator)."""
        first = torch.randperm(self.n, generator=self.gen)
        self.load_state_dict({"len_storage": self.n, "_sample_list": first, "drop_last": True,
                              "_ran_out": False})

    def _take(self, k: int) -> torch.Tensor:
        # TorchRL's sampler reshuffles after a draw that leaves fewer items than that draw's size, and returns
        # a short batch when a larger draw follows: reshuffle first then, so a draw never crosses passes.
        remaining = self.buffer.sampler.state_dict()["_sample_list"]
        if remaining is None or remaining.numel() < k:
            self._reshuffle()
        return self.buffer.sampler.sample(self.buffer.storage, k)[0]

    def next(self, k: int) -> torch.Tensor:
        """``k`` indices ``[k]``. A draw of ``k <= n`` never repeats one; ``k > n`` (a dataset smaller than
        one batch) is ``k // n`` whole permutations and a ``k % n`` draw: every index appears ``k // n`` or
        ``k // n + 1`` times."""
        parts = [self._take(self.n) for _ in range(k // self.n)] if k > self.n else []
        rest = k % self.n if k > self.n else k
        if rest:
            parts.append(self._take(rest))
        return torch.cat(parts) if parts else torch.zeros(0, dtype=torch.long)

    def next_many(self, k: int, n: int) -> torch.Tensor:
        """``n`` successive :meth:`next` draws of ``k`` concatenated, ``[n * k]`` (one gather per update)."""
        return torch.cat([self.next(k) for _ in range(n)]) if n else torch.zeros(0, dtype=torch.long)

    def get(self, index: torch.Tensor) -> TensorDictBase:
        """The stored items at ``index`` (one gather from the buffer's storage, without the ``"index"`` entry
        ``buffer.sample()`` adds)."""
        return self.buffer.storage[index].exclude("index")

    def sample(self, k: int, n: int = 1) -> TensorDictBase:
        """``n`` successive draws of ``k`` items, gathered: ``[n * k, ...]``."""
        return self.get(self.next_many(k, n))

    def state_dict(self) -> dict:
        """The sampler's pointer (the remaining permutation), for checkpoints."""
        state = self.buffer.sampler.state_dict()
        return {k: v.clone() if torch.is_tensor(v) else v for k, v in state.items()}

    def load_state_dict(self, state: dict) -> None:
        if "perm" in state:  # a checkpoint of mixture <= 2026-12-15 (its own pool: permutation + pointer)
            state = {"len_storage": self.n, "_sample_list": state["perm"][int(state["pos"]):].clone(),
                     "drop_last": True, "_ran_out": False}
        self.buffer.sampler.load_state_dict(state)
