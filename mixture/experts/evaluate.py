"""Measuring the experts: episode lengths (Table 3) and demonstration throughput."""

from __future__ import annotations

import time

import numpy as np
import torch

from mixture.envs.episodes import first_episodes
from mixture.errors import InputError

#: Envs simulated together when measuring episode lengths.
DEFAULT_CHUNK = 500


def episode_lengths(preset: str, episodes: int, *, seed: int = 0, variant: str = "original",
                    num_envs: int | None = None, return_won: bool = False, **overrides):
    """Lengths of ``episodes`` expert episodes of ``preset`` (first episode of each of ``episodes`` envs,
    simulated ``num_envs`` at a time; env ``i`` uses stream ``seed + i``).

    The length counts the final step; an episode that hits the time limit counts ``max_steps``. Taking each
    env's first episode only (instead of every episode finished in a fixed window) keeps the sample unbiased.
    With ``return_won=True`` returns ``(lengths, won)`` (``won``: success flags).
    """
    from mixture.envs import make

    from . import make_expert

    if episodes < 1:
        raise InputError(f"episodes must be >= 1, got {episodes}")
    chunk = min(episodes, num_envs or DEFAULT_CHUNK)
    out, wins = [], []
    done_eps = 0
    while done_eps < episodes:
        b = min(chunk, episodes - done_eps)
        env = make(preset, num_envs=b, seed=seed + done_eps, **overrides)
        policy = make_expert(env, variant=variant, seed=seed + done_eps)
        lengths, won = _first_episode_lengths(env, policy)
        out.append(lengths)
        wins.append(won)
        done_eps += b
    lengths = np.concatenate(out)
    return (lengths, np.concatenate(wins)) if return_won else lengths


def _first_episode_lengths(env, policy) -> tuple[np.ndarray, np.ndarray]:
    lengths, won = first_episodes(env, policy)
    return lengths.cpu().numpy(), won.cpu().numpy()


@torch.no_grad()
def throughput(preset: str, timesteps: int = 10_000, *, num_envs: int = 64, seed: int = 0,
               variant: str = "original", **overrides) -> dict:
    """Time ``timesteps`` demonstration steps (env steps summed over ``num_envs`` envs, expert + env).

    Returns ``{"timesteps", "seconds", "timesteps_per_s", "expert_seconds"}`` (``expert_seconds`` = time spent
    inside the policy).
    """
    from mixture.envs import make

    from . import make_expert

    env = make(preset, num_envs=num_envs, seed=seed, **overrides)
    policy = make_expert(env, variant=variant, seed=seed)
    steps = -(-timesteps // num_envs)
    t0 = time.perf_counter()
    expert = 0.0
    td = env.reset()
    for _ in range(steps):
        t1 = time.perf_counter()
        td = policy(td)
        expert += time.perf_counter() - t1
        _, td = env.step_and_maybe_reset(td)
    seconds = time.perf_counter() - t0
    n = steps * num_envs
    return {"timesteps": n, "seconds": seconds, "timesteps_per_s": n / seconds, "expert_seconds": expert}
