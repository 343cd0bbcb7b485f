"""Within-class permutation of the "other agents" a network consumes
(docs/original.md#within-class-shuffling).

Whenever a network reads a list of agents (critic, concatenation channel, MIM decoder, mixed
discriminator), the agents of each class are presented in a random order, redrawn at every call, while
the class slots stay fixed. The network therefore cannot rely on teammate identity inside a class.

``ClassGather`` builds, for every receiver agent of one group, the index of the agents it reads in each
class and gathers their features in one indexing op per class (no Python loop over agents).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Mapping

import torch
from torch import nn

from mixture.modules.noise import uniform


class ClassGather(nn.Module):
    """Gather per-agent features of every class for each receiver agent of group ``receiver``.

    Args:
        teams: group -> number of agents, in env order.
        receiver: the group whose agents read the others.
        include_self: if ``False`` the receiver itself is left out of its own class block.
        shuffle: draw a random within-class order at every call (the original's
            ``permute_within_classes=True``); ``False`` keeps the env order.
        shared: one permutation for all receivers of the call (the mixed discriminator,
            docs/original.md#discriminator-inputs) instead of one per receiver (critic, channel, MIM).

    ``forward(features)`` takes ``{g: Tensor[*B, n_g, D_g]}`` and returns ``Tensor[*B, n_r, K]`` with
    ``K = sum_g k_g * D_g`` (``k_g`` agents read from class ``g``), class blocks in env order.
    """

    def __init__(
        self,
        teams: Mapping[str, int],
        receiver: str,
        *,
        include_self: bool,
        shuffle: bool = True,
        shared: bool = False,
    ) -> None:
        super().__init__()
        self.teams = dict(teams)
        self.receiver = receiver
        self.include_self = include_self
        self.shuffle = shuffle
        self.shared = shared
        self.fixed_index: dict[str, torch.Tensor] | None = None  # set by tests to force one order
        n_r = self.teams[receiver]
        for g, n in self.teams.items():
            if g == receiver and not include_self:
                base = torch.tensor([[j for j in range(n) if j != i] for i in range(n)], dtype=torch.long)
                base = base.reshape(n_r, n - 1)
            else:
                base = torch.arange(n).expand(n_r, n).clone()
            self.register_buffer(f"_base_{g}", base, persistent=False)

    def counts(self) -> dict[str, int]:
        """Number of agents read from each class."""
        return {g: getattr(self, f"_base_{g}").shape[1] for g in self.teams}

    def in_features(self, dims: Mapping[str, int]) -> int:
        return sum(k * dims[g] for g, k in self.counts().items())

    def index(self) -> dict[str, torch.Tensor]:
        """The ``[n_r, k_g]`` index of each class for this call (random if ``shuffle``)."""
        if self.fixed_index is not None:
            return self.fixed_index
        out = {}
        for g in self.teams:
            base = getattr(self, f"_base_{g}")
            n_r, k = base.shape
            if self.shuffle and k > 1:
                keys = uniform(1 if self.shared else n_r, k, device=base.device).expand(n_r, k)
                base = base.gather(1, keys.argsort(dim=1))
            out[g] = base
        return out

    def all_indices(self) -> Iterator[dict[str, torch.Tensor]]:
        """Every index this module can draw (for tests; exponential in the class sizes)."""
        per_class = []
        for g in self.teams:
            base = getattr(self, f"_base_{g}")
            n_r, k = base.shape
            perms = list(itertools.permutations(range(k)))
            if self.shared or n_r == 1:
                options = [base[:, list(p)] for p in perms]
            else:
                options = [
                    torch.stack([base[i, list(p)] for i, p in enumerate(ps)])
                    for ps in itertools.product(perms, repeat=n_r)
                ]
            per_class.append(options)
        for combo in itertools.product(*per_class):
            yield dict(zip(self.teams, combo))

    def forward(self, features: Mapping[str, torch.Tensor]) -> torch.Tensor:
        idx = self.index()
        n_r = self.teams[self.receiver]
        parts = []
        for g in self.teams:
            x = features[g]
            k = idx[g].shape[1]
            if k == 0:
                continue
            picked = x.index_select(-2, idx[g].reshape(-1))  # [*B, n_r * k, D]
            parts.append(picked.reshape(*x.shape[:-2], n_r, k * x.shape[-1]))
        return torch.cat(parts, dim=-1)
