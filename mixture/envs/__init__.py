"""Batched TorchRL environments of the paper: Predator-Prey, Predator-Capture-Prey, FireCommander and
SimpleFireCommander, every preset of Tables 1–2.

>>> from mixture.envs import make
>>> env = make("fc-5x5", num_envs=64, seed=0)
>>> td = env.rollout(80, break_when_any_done=False)
"""

from __future__ import annotations

from .fire_commander import FireCommanderEnv
from .grid import GridEnv
from .predator_capture import PredatorCaptureEnv
from .predator_prey import PredatorPreyEnv
from .presets import PRESETS, EnvConfig, list_presets, resolve
from .simple_fire import SimpleFireCommanderEnv
from .transforms import JointMessageAction

ENV_CLASSES: dict[str, type[GridEnv]] = {
    "pp": PredatorPreyEnv,
    "pcp": PredatorCaptureEnv,
    "fc": FireCommanderEnv,
    "simple_fc": SimpleFireCommanderEnv,
}


def make(name: str, *, num_envs: int = 1, device="cpu", seed: int | None = None, **overrides) -> GridEnv:
    """Build the batched env of preset ``name``.

    Args:
        name: a preset from :func:`list_presets` (``pp-5x5`` … ``fc-human-hard``).
        num_envs: episodes simulated together; the env's ``batch_size`` is ``[num_envs]``.
        device: torch device.
        seed: env ``i`` draws from the random stream ``seed + i`` (so env ``i`` of a batch equals a single
            env seeded ``seed + i``); ``None`` seeds from torch's global RNG.
        **overrides: validated config changes: ``n_prey`` / ``n_fires``, ``max_steps``, ``vision``,
            ``map_size``, team sizes (``n_predator``, ``n_capture``, ``n_perception``, ``n_action``),
            ``fire_propagation_period`` (fc-human-*), ``comm_size`` and ``null_message``
            (docs/original.md#message-channel).
    """
    config = resolve(name, **overrides)
    return ENV_CLASSES[config.family](config, num_envs=num_envs, device=device, seed=seed)


def make_from_config(config: EnvConfig, *, num_envs: int = 1, device="cpu", seed: int | None = None):
    """Build an env from a resolved :class:`EnvConfig` (e.g. the one stored with a dataset)."""
    return ENV_CLASSES[config.family](config, num_envs=num_envs, device=device, seed=seed)


def to_pettingzoo(name: str, seed: int | None = None, render_mode: str | None = None, **overrides):
    """A :class:`pettingzoo.ParallelEnv` view of one env of preset ``name``: the same as
    :func:`mixture.envs.pettingzoo.parallel_env` (which also takes ``max_cycles`` and ``joint_action``)."""
    from .pettingzoo import parallel_env

    return parallel_env(name, seed=seed, render_mode=render_mode, **overrides)


__all__ = ["make", "make_from_config", "list_presets", "resolve", "to_pettingzoo", "PRESETS", "EnvConfig",
           "GridEnv", "PredatorPreyEnv", "PredatorCaptureEnv", "FireCommanderEnv",
           "SimpleFireCommanderEnv", "ENV_CLASSES", "JointMessageAction"]
