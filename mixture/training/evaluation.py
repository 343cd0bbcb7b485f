"""Evaluation in steps-to-finish (docs/original.md#evaluation): N episodes, sampled (or greedy) actions, a
failure counts as ``max_steps``. The N episodes run as one batched env (``num_envs = N``), each env's first
episode."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import Compose, InitTracker, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from mixture.envs import EnvConfig, make, make_from_config
from mixture.envs.episodes import first_episodes
from mixture.errors import InputError


def make_policy_env(preset: str | EnvConfig, num_envs: int, seed: int, primers=(),
                    **overrides) -> TransformedEnv:
    """The batched env of ``preset`` (a name with ``overrides``, or a resolved :class:`EnvConfig`) with
    ``InitTracker`` and the policy's primers appended."""
    if isinstance(preset, EnvConfig):
        if overrides:
            raise InputError(f"make_policy_env: an EnvConfig is already resolved; got overrides "
                             f"{sorted(overrides)}")
        env = make_from_config(preset, num_envs=num_envs, seed=seed)
    else:
        env = make(preset, num_envs=num_envs, seed=seed, **overrides)
    return TransformedEnv(env, Compose(InitTracker(), *primers))


@torch.no_grad()
def evaluate(policy: TensorDictModuleBase, env: TransformedEnv, *, greedy: bool = False) -> dict:
    """Run every env of ``env`` to the end of its first episode under ``policy``.

    Returns ``{"episode_len_mean", "episode_len_std", "success_rate", "episodes"}`` where a failed
    episode's length is the time limit (the env truncates it there).
    """
    mode = ExplorationType.DETERMINISTIC if greedy else ExplorationType.RANDOM
    with set_exploration_type(mode):
        length, won = first_episodes(env, policy)
    return episode_stats(length, won)


def episode_stats(length: torch.Tensor, won: torch.Tensor) -> dict:
    """``{"episode_len_mean", "episode_len_std", "success_rate", "episodes"}`` of first-episode lengths
    ``[B]`` and wins ``[B]`` (:func:`mixture.envs.episodes.first_episodes`)."""
    B = length.shape[0]
    length = length.float()
    return {"episode_len_mean": length.mean().item(),
            "episode_len_std": length.std(unbiased=False).item() if B > 1 else 0.0,
            "success_rate": won.float().mean().item(), "episodes": B}
