"""A :class:`pettingzoo.ParallelEnv` view of one grid-world env (numpy in, numpy out).

Agents are named ``<group>_<index>`` (``predator_0``, ``action_2``, …), so torchrl's
``PettingZooWrapper`` groups them back into the env's groups. Use the batched :class:`GridEnv` for
training; this view is for interoperability (one env, one step at a time).
"""

from __future__ import annotations

import functools

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .grid import GridEnv


class GridParallelEnv(ParallelEnv):
    """ParallelEnv over ``env`` (a :class:`GridEnv` with ``num_envs == 1``).

    Observations are ``float32`` vectors ``[obs_dim]`` in ``[-1, 1]``; actions are ``Discrete(n_actions)``,
    or ``Dict(action=Discrete, message=Discrete(comm_size))`` with the comm option.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "name": "mixture_grid_v0", "is_parallelizable": True}

    def __init__(self, env: GridEnv, render_mode: str | None = None):
        if env.num_envs != 1:
            raise ValueError(f"the PettingZoo view needs num_envs=1, got {env.num_envs}")
        if render_mode not in (None, "ansi", "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}; allowed: None, 'ansi', 'rgb_array'")
        self.env = env
        self.render_mode = render_mode
        self.possible_agents = [f"{g}_{i}" for g, n in zip(env.groups, env.sizes) for i in range(n)]
        self._index = {a: (a.rsplit("_", 1)[0], int(a.rsplit("_", 1)[1])) for a in self.possible_agents}
        self.agents: list[str] = []
        self._td = None

    @functools.cache  # noqa: B019 - one space object per agent, as PettingZoo expects
    def observation_space(self, agent: str) -> spaces.Space:
        g, _ = self._index[agent]
        return spaces.Box(-1.0, 1.0, (self.env.config.obs_dim(g),), dtype=np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Space:
        g, _ = self._index[agent]
        act = spaces.Discrete(self.env.config.n_actions(g))
        if self.env.comm_size:
            return spaces.Dict({"action": act, "message": spaces.Discrete(self.env.comm_size)})
        return act

    def _obs(self, td) -> dict[str, np.ndarray]:
        out = {}
        for a in self.agents:
            g, i = self._index[a]
            out[a] = td[g, "observation"][0, i].numpy().astype(np.float32)
        return out

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.env.set_seed(seed)
        self._td = self.env.reset()
        self.agents = list(self.possible_agents)
        return self._obs(self._td), {a: {} for a in self.agents}

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise KeyError(f"missing actions for agents {missing}")
        td = self._td
        for g, n in zip(self.env.groups, self.env.sizes):
            acts = [actions[f"{g}_{i}"] for i in range(n)]
            if self.env.comm_size:
                td[g, "action"] = torch.tensor([[int(a["action"]) for a in acts]])
                td[g, "message"] = torch.tensor([[int(a["message"]) for a in acts]])
            else:
                td[g, "action"] = torch.tensor([[int(a) for a in acts]])
        nxt = self.env.step(td)["next"]
        obs = self._obs(nxt)
        rew, term, trunc = {}, {}, {}
        terminated, truncated = bool(nxt["terminated"]), bool(nxt["truncated"])
        for a in self.agents:
            g, i = self._index[a]
            rew[a] = float(nxt[g, "reward"][0, i])
            term[a], trunc[a] = terminated, truncated
        infos = {a: {"episode_len": int(nxt["episode_len"]), "won": bool(nxt["won"])} for a in self.agents}
        self._td = nxt
        if terminated or truncated:
            self.agents = []
        return obs, rew, term, trunc, infos

    def state(self) -> np.ndarray:
        return self.env.global_state()[0].numpy()

    def render(self):
        if self.render_mode is None:
            return None
        return self.env.render(0, mode=self.render_mode)

    def close(self):
        pass
