"""Registry of the paper's methods. An algorithm is a configuration of shared parts, not a subclass.

Each entry says which reward drives PPO (a GAIL discriminator of some kind, or the env reward), which
communication the policy uses, whether the env carries the discrete heuristic messages, whether the MIM
term and behaviour cloning are on, and whether PPO runs at all (``bc-dc`` is offline BC only).
Adding an ablation is adding an entry.
"""

from __future__ import annotations

from dataclasses import dataclass

from mixture.errors import InputError


@dataclass(frozen=True)
class Algorithm:
    """One method of the paper, as a choice of parts.

    Attributes:
        name: registry key.
        label: the paper's name for it (figure legends).
        reward: ``"gail"`` (discriminator reward ``log D``) or ``"env"`` (the env reward).
        discriminator: ``"mixed"``, ``"decentralized"`` or ``"centralized"`` (GAIL only).
        comm: policy communication: ``"attention"``, ``"concat"`` or ``"none"``.
        env_messages: the env has 26 discrete messages and the demos carry K-means messages
            (docs/original.md#k-means-messages).
        mim: MIM message-reconstruction term on.
        bc: ``"online"`` (auxiliary loss with PPO), ``"offline"`` (pretraining, then PPO) or ``"none"``.
            ``"auto"`` follows the original's per-difficulty use: none on 5x5, online otherwise.
        ppo: whether PPO runs (``False``: offline BC only).
    """

    name: str
    label: str
    reward: str = "gail"
    discriminator: str = "mixed"
    comm: str = "attention"
    env_messages: bool = False
    mim: bool = True
    bc: str = "online"
    ppo: bool = True


ALGORITHMS: dict[str, Algorithm] = {
    # The paper's method on every difficulty: mixed discriminator + attention comm + MIM + online BC.
    "mixture": Algorithm("mixture", "MixTURE"),
    # The original's baselines (docs/original.md#methods).
    "nc-ma-gail": Algorithm("nc-ma-gail", "NC MA-GAIL", discriminator="decentralized", comm="none",
                            mim=False, bc="auto"),
    "ma-gail": Algorithm("ma-gail", "MA-GAIL", discriminator="decentralized", comm="none",
                         env_messages=True, mim=False, bc="auto"),
    "marl": Algorithm("marl", "MARL", reward="env", discriminator="none", comm="none", env_messages=True,
                      mim=False, bc="none"),
    "bc-dc": Algorithm("bc-dc", "BC+DC", reward="none", discriminator="none", comm="attention", mim=False,
                       bc="offline", ppo=False),
}


def get_algorithm(name: str) -> Algorithm:
    if name not in ALGORITHMS:
        raise InputError(f"unknown algorithm {name!r}; allowed: {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]


def list_algorithms() -> list[str]:
    return list(ALGORITHMS)
