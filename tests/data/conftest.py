"""Shared helpers of the dataset tests: small demo sets and env rollouts with recorded messages."""

from __future__ import annotations

import pytest
import torch

from mixture.data import generate_demos


def _rollout_with_messages(env, steps: int, seed: int = 0):
    """Random actions and messages on a comm env; returns ``(rollout [E, T], {g: messages [E, T, n_g]})``.

    The messages are recorded on the policy side (a copy), so the comparison does not depend on what the env
    does to the tensors it was given."""
    cfg = env.config
    gen = torch.Generator().manual_seed(seed)
    sent = {g: [] for g in cfg.groups}

    def policy(td):
        for g in cfg.groups:
            shape = (env.batch_size[0], cfg.teams[g])
            td.set((g, "action"), torch.randint(cfg.n_actions(g), shape, generator=gen))
            m = torch.randint(cfg.comm_size, shape, generator=gen)
            sent[g].append(m.clone())
            td.set((g, "message"), m)
        return td

    r = env.rollout(steps, policy, break_when_any_done=False)
    return r, {g: torch.stack(v, 1) for g, v in sent.items()}


@pytest.fixture(scope="session")
def pp_demos():
    """A small pp-5x5 demo set (expert if available, else random), without comm."""
    return generate_demos("pp-5x5", 300, seed=0, num_envs=16)


@pytest.fixture(scope="session")
def pcp_comm_demos():
    """A small pcp-5x5 demo set with K-means messages (comm size 26)."""
    return generate_demos("pcp-5x5", 300, seed=0, comm_size=26, num_envs=16)


@pytest.fixture(scope="session")
def rollout_with_messages():
    """The helper :func:`_rollout_with_messages` (random actions and recorded messages on a comm env)."""
    return _rollout_with_messages
