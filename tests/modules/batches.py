"""Hand-made TensorDicts shaped like the env layout (docs/layout.md), built from the presets."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from mixture.envs.presets import resolve
from mixture.modules import AgentGroups


def make_spec(name: str = "fc-5x5", **overrides) -> AgentGroups:
    return AgentGroups.from_config(resolve(name, **overrides))


def make_batch(
    spec: AgentGroups,
    batch=(4, 8),
    hidden: int = 16,
    *,
    seed: int = 0,
    init_first: bool = True,
    reward: bool = True,
    training: bool = True,
) -> TensorDict:
    """``[*batch]`` TensorDict with observations, integer actions (and messages), stored log-probs,
    advantages / targets, zero rhs, ``is_init`` at step 0 and a ``next`` sub-td with rewards / dones."""
    gen = torch.Generator().manual_seed(seed)
    batch = tuple(batch)
    td = TensorDict({}, batch)
    nxt = TensorDict({}, batch)
    for g, n in spec.teams.items():
        sub = {
            "observation": torch.randn(*batch, n, spec.obs_dims[g], generator=gen),
            "action": torch.randint(0, spec.n_actions[g], (*batch, n), generator=gen),
            "rhs": torch.zeros(*batch, n, 1, hidden),
        }
        if spec.comm_size:
            sub["message"] = torch.randint(0, spec.comm_size, (*batch, n), generator=gen)
        if training:
            sub["action_log_prob"] = -torch.rand(*batch, n, generator=gen) * 2
            sub["advantage"] = torch.randn(*batch, n, 1, generator=gen)
            sub["value_target"] = torch.randn(*batch, n, 1, generator=gen)
        td[g] = TensorDict(sub, (*batch, n))
        nsub = {
            "observation": torch.randn(*batch, n, spec.obs_dims[g], generator=gen),
            "done": torch.zeros(*batch, n, 1, dtype=torch.bool),
            "terminated": torch.zeros(*batch, n, 1, dtype=torch.bool),
        }
        if reward:
            nsub["reward"] = torch.randn(*batch, n, 1, generator=gen)
        nxt[g] = TensorDict(nsub, (*batch, n))
    nxt["done"] = torch.zeros(*batch, 1, dtype=torch.bool)
    nxt["terminated"] = torch.zeros(*batch, 1, dtype=torch.bool)
    td["next"] = nxt
    is_init = torch.zeros(*batch, 1, dtype=torch.bool)
    if init_first and len(batch) >= 2:
        is_init[..., 0, :] = True
    td["is_init"] = is_init
    return td
