"""Run every env of a batch to the end of its first episode: the one loop behind the expert tables and the
training evaluations."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase


@torch.no_grad()
def first_episodes(env, policy) -> tuple[torch.Tensor, torch.Tensor]:
    """``(lengths, won)`` of the first episode of each of the ``B`` envs of ``env`` under ``policy``.

    ``env``: a batched mixture env, or a ``TransformedEnv`` around one (e.g. with ``InitTracker`` and a
    policy's primers); ``policy``: any TensorDict callable writing the actions. ``lengths`` ``[B]`` int64
    counts the final step, and an episode still running at the time limit counts ``max_steps``; ``won``
    ``[B]`` bool. Taking each env's first episode only keeps the sample unbiased (short episodes are not
    over-represented). The exploration mode is the caller's (``set_exploration_type``).
    """
    base = getattr(env, "base_env", env)
    B, T = base.num_envs, base.config.max_steps
    lengths = torch.full((B,), T, dtype=torch.long)
    won = torch.zeros(B, dtype=torch.bool)
    finished = torch.zeros(B, dtype=torch.bool)
    td: TensorDictBase = env.reset()
    for t in range(T):
        td = policy(td)
        td, td_next = env.step_and_maybe_reset(td)
        done = td["next", "done"].view(B) & ~finished
        lengths = torch.where(done, torch.full_like(lengths, t + 1), lengths)
        won |= done & td["next", "won"].view(B)
        finished |= done
        if finished.all():
            break
        td = td_next
    return lengths, won
