"""GAIL discriminators (docs/original.md#discriminators) and the reward they give.

All are MLPs ``Linear(in, 64) -> ReLU -> Linear(64, 64) -> ReLU -> Linear(64, 1)`` returning a **logit**
(``D = sigmoid(logit)``, ``D -> 1`` means "expert"), width 64 in every experiment of the paper.

==================  ==========================================  ===========================  ==============
kind                input for agent i                           output                       parameters
==================  ==========================================  ===========================  ==============
``decentralized``   ``[obs_i, onehot(a_i)]``                    one D per agent              one net / class
``centralized``     ``[obs_j, onehot(a_j)]`` for all j          one D, same for every agent  one net
``mixed`` (ours)    ``[obs_j for all j incl. i] ++ onehot(a_i)``  one D per agent              one net / class
==================  ==========================================  ===========================  ==============

In ``mixed`` the agents of each class are presented in a random within-class order, one permutation per
call shared by all receivers (docs/original.md#discriminator-inputs); the own observation is included, as in
the original. Actions are ``[onehot(message), onehot(action)]`` when the env has messages.

Keys read: ``(g, "observation")``, ``(g, "action")`` [, ``(g, "message")``]. Keys written:
``(g, "d_logit")`` ``[*B, n_g, 1]``.

``GAILReward`` turns the discriminator into a reward ``(g, "reward")`` written under ``"next"``
(``log D + eps`` by default, as the original's ``log D`` with the epsilon it lacked).

Learning rate: the original's mixed and decentralised discriminators silently ignored their ``lr``
argument and trained at Adam's default 1e-3 (a bug, docs/original.md#discriminator-learning-rate); here the
optimiser is built by the caller (``mixture.objectives.DiscriminatorLoss.make_optimizer(lr)``) and the given
``lr`` is used.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from mixture.errors import InputError
from mixture.modules.critic import encode_actions, mlp, read_observation
from mixture.modules.shuffle import ClassGather
from mixture.modules.spec import AgentGroups, ensure_group

KINDS = ("decentralized", "centralized", "mixed")
_JOINT = "_joint"


class Discriminator(TensorDictModuleBase):
    """Per-class (or one joint) discriminator; see the module docstring for the three ``kind``s."""

    def __init__(
        self,
        spec: AgentGroups,
        kind: str = "mixed",
        width: int = 64,
        *,
        shuffle: bool = True,
        validate: bool = True,
        logit_key: str = "d_logit",
    ) -> None:
        super().__init__()
        if kind not in KINDS:
            raise InputError(f"unknown discriminator kind {kind!r}; choose one of {KINDS}")
        self.spec, self.kind, self.width, self.validate, self.logit_key = (
            spec,
            kind,
            width,
            validate,
            logit_key,
        )
        obs_dims = {g: spec.obs_dims[g] for g in spec.groups}
        if kind == "decentralized":
            self.nets = nn.ModuleDict(
                {g: mlp(obs_dims[g] + spec.action_dim(g), width, 1) for g in spec.groups}
            )
        elif kind == "centralized":
            joint = sum(n * (obs_dims[g] + spec.action_dim(g)) for g, n in spec.teams.items())
            self.nets = nn.ModuleDict({_JOINT: mlp(joint, width, 1)})
        else:
            self.gather = nn.ModuleDict(
                {
                    g: ClassGather(spec.teams, g, include_self=True, shuffle=shuffle, shared=True)
                    for g in spec.groups
                }
            )
            self.nets = nn.ModuleDict(
                {
                    g: mlp(self.gather[g].in_features(obs_dims) + spec.action_dim(g), width, 1)
                    for g in spec.groups
                }
            )
        self.in_keys = [(g, "observation") for g in spec.groups] + [(g, "action") for g in spec.groups]
        if spec.comm_size:
            self.in_keys += [(g, "message") for g in spec.groups]
        self.out_keys = [(g, logit_key) for g in spec.groups]

    def features(self, td: TensorDictBase) -> dict[str, torch.Tensor]:
        """Network inputs: ``{g: [*B, n_g, F_g]}`` (``{"_joint": [*B, 1, F]}`` for ``centralized``)."""
        what = f"Discriminator({self.kind})"
        dtype = next(self.parameters()).dtype
        obs = {
            g: read_observation(td, self.spec, g, what=what, validate=self.validate, dtype=dtype)
            for g in self.spec.groups
        }
        act = {
            g: encode_actions(td, self.spec, g, what=what, validate=self.validate, dtype=dtype)
            for g in self.spec.groups
        }
        if self.kind == "decentralized":
            return {g: torch.cat([obs[g], act[g]], -1) for g in self.spec.groups}
        if self.kind == "centralized":
            flat = [torch.cat([obs[g], act[g]], -1).flatten(-2) for g in self.spec.groups]
            return {_JOINT: torch.cat(flat, -1).unsqueeze(-2)}
        return {g: torch.cat([self.gather[g](obs), act[g]], -1) for g in self.spec.groups}

    def logits(self, features: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """``{g: logit [*B, n_g, 1]}`` from ``features``."""
        if self.kind == "centralized":
            z = self.nets[_JOINT](features[_JOINT])  # [*B, 1, 1]
            return {g: z.expand(*z.shape[:-2], n, 1) for g, n in self.spec.teams.items()}
        return {g: self.nets[g](features[g]) for g in self.spec.groups}

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        for g, z in self.logits(self.features(td)).items():
            td.set((g, self.logit_key), z)
        return td


REWARD_FORMS = ("log_d", "neg_log_1m_d", "logit")


def gail_reward(logit: torch.Tensor, form: str = "log_d", eps: float = 1e-8) -> torch.Tensor:
    """Reward from a discriminator logit: ``log(D + eps)`` (original, r <= 0), ``-log(1 - D + eps)``
    (r >= 0, TorchRL's GAIL) or the raw ``logit = log D - log(1 - D)``."""
    if form == "log_d":
        return torch.log(torch.sigmoid(logit) + eps)
    if form == "neg_log_1m_d":
        return -torch.log(1 - torch.sigmoid(logit) + eps)
    if form == "logit":
        return logit
    raise InputError(f"unknown reward form {form!r}; choose one of {REWARD_FORMS}")


class GAILReward(TensorDictModuleBase):
    """Write the GAIL reward of every agent, computed without gradient.

    Reads the discriminator's in_keys (the transition ``o_t, a_t`` at the root); writes
    ``(*prefix, g, "reward")`` ``[*B, n_g, 1]`` with ``prefix = ("next",)`` by default (TorchRL's place for
    the reward of a transition).
    """

    def __init__(
        self,
        discriminator: Discriminator,
        form: str = "log_d",
        eps: float = 1e-8,
        reward_key: str = "reward",
        prefix: tuple[str, ...] = ("next",),
    ) -> None:
        super().__init__()
        if form not in REWARD_FORMS:
            raise InputError(f"unknown reward form {form!r}; choose one of {REWARD_FORMS}")
        self.discriminator, self.form, self.eps, self.prefix = discriminator, form, eps, tuple(prefix)
        self.reward_key = reward_key
        self.in_keys = list(discriminator.in_keys)
        self.out_keys = [(*self.prefix, g, reward_key) for g in discriminator.spec.groups]

    @torch.no_grad()
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        for g, z in self.discriminator.logits(self.discriminator.features(td)).items():
            ensure_group(td, self.prefix, g, self.discriminator.spec.teams[g])
            td.set((*self.prefix, g, self.reward_key), gail_reward(z, self.form, self.eps))
        return td


def make_discriminator(
    spec, kind: str = "mixed", width: int = 64, *, shuffle: bool = True, validate: bool = True
) -> Discriminator:
    """``kind`` in ``"decentralized" | "centralized" | "mixed"``; width 64 as in every experiment."""
    return Discriminator(AgentGroups.coerce(spec), kind, width, shuffle=shuffle, validate=validate)
