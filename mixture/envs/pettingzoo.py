"""A :class:`pettingzoo.ParallelEnv` view of one grid-world env (numpy in, numpy out), and PettingZoo-style
constructors.

Agents are the env's ``group_map`` in env order (``predator_0``, ``action_2``, …), so torchrl's
``PettingZooWrapper`` groups them back into the env's groups. Use the batched :class:`GridEnv` for
training; this view is for interoperability (one env, one step at a time).

>>> from mixture.envs import pettingzoo as mpz
>>> par = mpz.parallel_env("fc-5x5", max_cycles=40, seed=0)   # pettingzoo.ParallelEnv
>>> aec = mpz.env("fc-5x5", max_cycles=40, seed=0)            # pettingzoo.AECEnv (parallel_to_aec)
>>> mod = mpz.preset_module("fc-5x5", seed=0)                 # for pettingzoo.test.max_cycles_test(mod)
"""

from __future__ import annotations

import functools
import types

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from mixture.errors import InputError

from .grid import GridEnv


class GridParallelEnv(ParallelEnv):
    """ParallelEnv over ``env`` (a :class:`GridEnv` with ``num_envs == 1``).

    Observations are ``float32`` vectors ``[obs_dim]`` in the native spec's elementwise bounds
    (:meth:`GridEnv.observation_bounds`: messages and vision in ``[0, 1]``, ``pos`` in ``[-1, 1]``);
    ``state()`` is the ``[n_groups + 1, N, N]`` float32 ``"state"`` in ``state_space``. Actions are
    ``Discrete(n_actions)``; with the comm option ``Dict(action=Discrete(n_actions),
    message=Discrete(comm_size))``, or with ``joint_action=True`` one ``Discrete(n_actions * comm_size)``
    (``joint = action * comm_size + message``, as :class:`~mixture.envs.transforms.JointMessageAction`).
    ``reset()`` and ``step()`` return the same infos for every agent: :attr:`GridEnv.info_keys`
    (``episode_len``, ``won`` and the family's counters) as Python ints / bools.

    Args:
        env: the env to view (``num_envs=1``).
        render_mode: ``None``, ``"human"`` (prints the text frame, returns ``None``), ``"ansi"`` (returns
            it) or ``"rgb_array"`` (``[16N, 16N, 3]`` uint8).
        joint_action: fold the message into the action (needs ``comm_size``).
        space_seed: seeds the spaces' samplers (agent ``k`` of ``possible_agents`` gets ``space_seed + k``),
            so that a loop of ``action_space(a).sample()`` is reproducible; ``None`` leaves them unseeded.
    """

    metadata = {"render_modes": ["human", "ansi", "rgb_array"], "name": "mixture_grid_v0",
                "is_parallelizable": True}

    def __init__(self, env: GridEnv, render_mode: str | None = None, joint_action: bool = False,
                 space_seed: int | None = None):
        if env.num_envs != 1:
            raise InputError(f"the PettingZoo view needs num_envs=1, got {env.num_envs}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InputError(f"unknown render_mode {render_mode!r}; allowed: None, 'human', 'ansi', "
                             "'rgb_array'")
        if not isinstance(joint_action, bool):
            raise InputError(f"joint_action must be True or False, got {joint_action!r}")
        if joint_action and not env.comm_size:
            raise InputError("joint_action=True needs the message channel (comm_size, e.g. comm_size=26)")
        self.env = env
        self.render_mode = render_mode
        self.joint_action = joint_action
        self.possible_agents = [a for names in env.group_map.values() for a in names]
        self._index = {a: (g, i) for g, names in env.group_map.items() for i, a in enumerate(names)}
        self.agents: list[str] = []
        self._td = None
        self.state_space = spaces.Box(0.0, env.state_high().numpy(), dtype=np.float32)
        # One space object per agent, built once (PettingZoo's tests require ``space(a) is space(a)``).
        self._observation_spaces, self._action_spaces = {}, {}
        M = env.comm_size
        for k, a in enumerate(self.possible_agents):
            g, _ = self._index[a]
            low, high = env.observation_bounds(g)
            obs = spaces.Box(low.numpy(), high.numpy(), dtype=np.float32)
            n_act = env.config.n_actions(g)
            if joint_action:
                act = spaces.Discrete(n_act * M)
            elif M:
                act = spaces.Dict({"action": spaces.Discrete(n_act), "message": spaces.Discrete(M)})
            else:
                act = spaces.Discrete(n_act)
            if space_seed is not None:
                obs.seed(space_seed + k)
                act.seed(space_seed + k)
            self._observation_spaces[a], self._action_spaces[a] = obs, act

    def observation_space(self, agent: str) -> spaces.Space:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self._action_spaces[agent]

    def _obs(self, td) -> dict[str, np.ndarray]:
        out = {}
        for a in self.agents:
            g, i = self._index[a]
            out[a] = td[g, "observation"][0, i].numpy().astype(np.float32)
        return out

    def _infos(self, td) -> dict[str, dict]:
        """``{agent: {key: value}}`` of :attr:`GridEnv.info_keys` (the same dict content for every agent)."""
        info = {k: td[k].item() for k in self.env.info_keys}
        return {a: dict(info) for a in self.agents}

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.env.set_seed(seed)
        self._td = self.env.reset()
        self.agents = list(self.possible_agents)
        return self._obs(self._td), self._infos(self._td)

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise KeyError(f"missing actions for agents {missing}")
        td = self._td
        M = self.env.comm_size
        for g, names in self.env.group_map.items():
            if self.joint_action:
                joint = torch.tensor([[self._index_of(a, actions[a]) for a in names]])
                if joint.min() < 0 or joint.max() >= self.env.config.n_actions(g) * M:
                    raise InputError(f"joint actions of group {g!r} must be in [0, "
                                     f"{self.env.config.n_actions(g) * M - 1}], got {joint[0].tolist()}")
                td[g, "action"], td[g, "message"] = joint // M, joint % M
            elif M:
                pairs = [self._pair_of(a, actions[a]) for a in names]
                td[g, "action"] = torch.tensor([[p[0] for p in pairs]])
                td[g, "message"] = torch.tensor([[p[1] for p in pairs]])
            else:
                td[g, "action"] = torch.tensor([[self._index_of(a, actions[a]) for a in names]])
        nxt = self.env.step(td)["next"]
        obs = self._obs(nxt)
        rew, term, trunc = {}, {}, {}
        terminated, truncated = bool(nxt["terminated"]), bool(nxt["truncated"])
        for a in self.agents:
            g, i = self._index[a]
            rew[a] = float(nxt[g, "reward"][0, i])
            term[a], trunc[a] = terminated, truncated
        infos = self._infos(nxt)
        self._td = nxt
        if terminated or truncated:
            self.agents = []
        return obs, rew, term, trunc, infos

    def _index_of(self, agent: str, value, field: str = "action") -> int:
        """``value`` as an action index: a Python or numpy integer (or a 0-d integer array), never a float
        or a bool (which ``int()`` would silently cut), else ``InputError`` naming the agent and its space."""
        if isinstance(value, np.ndarray) and value.ndim == 0:
            value = value[()]
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise InputError(f"{field} of agent {agent!r} must be an integer index (its action space: "
                             f"{self.action_space(agent)}), got {value!r} ({type(value).__name__})")
        return int(value)

    def _pair_of(self, agent: str, value) -> tuple[int, int]:
        """A message view's action ``{"action": int, "message": int}`` as its two indices."""
        if not isinstance(value, dict) or set(value) != {"action", "message"}:
            raise InputError(f"action of agent {agent!r} must be a dict {{'action': int, 'message': int}} "
                             f"(its action space: {self.action_space(agent)}; joint_action=True takes one "
                             f"index instead), got {value!r}")
        return self._index_of(agent, value["action"]), self._index_of(agent, value["message"], "message")

    def state(self) -> np.ndarray:
        return self.env.global_state()[0].numpy()

    def render(self):
        if self.render_mode is None:
            return None
        if self.render_mode == "human":
            print(self.env.render(0, mode="ansi"))
            return None
        return self.env.render(0, mode=self.render_mode)

    def close(self):
        pass


def parallel_env(preset: str, *, max_cycles: int | None = None, seed: int | None = None,
                 render_mode: str | None = None, joint_action: bool = False, **overrides) -> GridParallelEnv:
    """PettingZoo-style constructor: a :class:`GridParallelEnv` of one env of ``preset``.

    Args:
        preset: a preset of :func:`mixture.envs.list_presets`.
        max_cycles: PettingZoo's name for the time limit: every agent is truncated after this many steps
            (the env's ``max_steps``; ``None`` keeps the preset's).
        seed: seeds the env's stream (``reset(seed=...)`` reseeds it) and the spaces' samplers.
        render_mode: ``None``, ``"human"``, ``"ansi"`` or ``"rgb_array"``.
        joint_action: with ``comm_size``, one ``Discrete(n_actions * comm_size)`` action per agent instead of
            a ``Dict``.
        **overrides: the validated overrides of :func:`mixture.envs.make` (``comm_size=26``, …).
    """
    from . import make

    if max_cycles is not None:
        if "max_steps" in overrides:
            raise InputError("give max_cycles or max_steps, not both (max_cycles is PettingZoo's name for "
                             "max_steps)")
        if isinstance(max_cycles, bool) or not isinstance(max_cycles, int) or max_cycles < 1:
            raise InputError(f"max_cycles must be a positive integer or None, got {max_cycles!r}")
        overrides["max_steps"] = max_cycles
    return GridParallelEnv(make(preset, num_envs=1, seed=seed, **overrides), render_mode=render_mode,
                           joint_action=joint_action, space_seed=seed)


def env(preset: str, **kwargs) -> AECEnv:
    """The AEC form of :func:`parallel_env` (``pettingzoo.utils.parallel_to_aec``: agents act in
    ``possible_agents`` order, the env steps once all live agents have acted). Same arguments."""
    return parallel_to_aec(parallel_env(preset, **kwargs))


def preset_module(preset: str, **kwargs) -> types.SimpleNamespace:
    """A module-like namespace with ``parallel_env(**kw)`` and ``env(**kw)`` bound to ``preset`` and
    ``kwargs``: what PettingZoo's ``max_cycles_test(mod)`` expects of an env package."""
    return types.SimpleNamespace(parallel_env=functools.partial(parallel_env, preset, **kwargs),
                                 env=functools.partial(env, preset, **kwargs))
