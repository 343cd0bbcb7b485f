"""Scripted expert demonstrators (docs/original.md#experts): Predator-Prey, Predator-Capture-Prey,
FireCommander (also SimpleFireCommander / ``fc-human-*``).

>>> from mixture.envs import make
>>> from mixture.experts import make_expert
>>> env = make("pp-10x10", num_envs=64, seed=0)
>>> td = env.rollout(80, make_expert(env, seed=0), break_when_any_done=False)

Every expert is "centralised" the way the authors' heuristics are: one team memory per env, built only
from the agents' observations (positions decoded from ``pos``, vision crops of the sensing agents;
capture agents' movement feedback), never from the global ``"state"``. The memory is cleared when an
env's episode starts (``"is_init"`` if the tensordict has it, else ``"episode_len" == 0``).

Variants: ``variant="original"`` (the default) reproduces the authors' code, including the two flagged
FireCommander bugs (transposed tie-breaker, "nearby fire" test that is always true), because that code is
what produced the paper's Table 3 and its demonstration sets (docs/original.md#expert-performance);
``variant="corrected"`` fixes both (see :mod:`mixture.experts.fire`). The Predator-Prey and
Predator-Capture-Prey experts have no flagged bug, so both variants are the same there. Exact random streams
differ from the original (numpy ``Generator`` draws, scipy's Hungarian instead of networkx's matching); the
statistics match (see ``docs/experts.md``).
"""

from __future__ import annotations

import numpy as np

from mixture.envs.presets import EnvConfig, resolve
from mixture.errors import InputError

from .explore import explore_actions
from .fire import VARIANTS, FireExpert
from .policy import ExpertPolicy, build_core
from .predator import PredatorExpert

# The version of what the experts (and the envs they act in) record: bump it whenever a change alters the
# demonstrations generated for a preset and seed. The trainer's demo cache ($MIXTURE_CACHE/demos) is keyed
# by it, so a set cached by older code is not reused after such a change.
DEMO_VERSION = 1


def _config_of(env) -> EnvConfig:
    if isinstance(env, EnvConfig):
        return env
    if isinstance(env, str):
        return resolve(env)
    seen = env
    for _ in range(8):  # unwrap TransformedEnv / wrappers
        cfg = getattr(seen, "config", None)
        if isinstance(cfg, EnvConfig):
            return cfg
        nxt = getattr(seen, "base_env", None)
        if nxt is None:
            nxt = getattr(seen, "env", None)
        if nxt is None or nxt is seen:
            break
        seen = nxt
    raise InputError(f"cannot find the EnvConfig of {type(env).__name__}; pass a mixture env, a preset name "
                     "or an EnvConfig")


def make_expert(env, *, variant: str = "original", seed: int | None = None) -> ExpertPolicy:
    """The scripted expert of ``env``'s family as a TensorDict policy.

    Args:
        env: a ``mixture.envs`` env (possibly inside a ``TransformedEnv``), its ``EnvConfig`` or a preset
            name.
        variant: ``"original"`` (default; reproduces the authors' heuristic and Table 3) or ``"corrected"``
            (FireCommander bugs fixed; identical to ``"original"`` for PP / PCP).
        seed: seed of the expert's own random draws (exploration ties, orderings, sampled joint moves);
            ``None`` for fresh entropy.

    Returns:
        an :class:`ExpertPolicy` writing ``(g, "action")`` for every group; works with ``env.rollout`` (any
        ``auto_reset`` / ``break_when_any_done``) and TorchRL collectors.
    """
    if variant not in VARIANTS:
        raise InputError(f"unknown expert variant {variant!r}; allowed: {', '.join(VARIANTS)}")
    cfg = _config_of(env)
    core, name = build_core(cfg, variant, np.random.default_rng(seed))
    return ExpertPolicy(cfg, core, name, variant, joint_groups=_joint_groups(env, cfg))


def _joint_groups(env, cfg: EnvConfig) -> tuple[str, ...]:
    """The groups whose message ``env`` folds into the action (``JointMessageAction``): their
    ``(g, "action")`` has ``n_actions * comm_size`` values and no ``(g, "message")`` beside it. Any other
    action size than the env's own is refused (the expert's moves would be read as something else)."""
    spec = getattr(env, "full_action_spec", None)
    if spec is None or isinstance(env, (str, EnvConfig)):
        return ()
    folded = []
    for g in cfg.groups:
        try:
            n = spec[g, "action"].n
            has_message = "message" in spec[g].keys()
        except (KeyError, AttributeError):
            continue
        if n == cfg.n_actions(g):
            continue
        if cfg.comm_size and not has_message and n == cfg.n_actions(g) * cfg.comm_size:
            folded.append(g)
            continue
        raise InputError(f"make_expert: group {g!r} has {n} actions in this env; the expert writes "
                         f"{cfg.n_actions(g)} moves"
                         + (f" (or {cfg.n_actions(g) * cfg.comm_size} joint move-message indices under "
                            "JointMessageAction)" if cfg.comm_size else ""))
    return tuple(folded)


__all__ = ["make_expert", "ExpertPolicy", "PredatorExpert", "FireExpert", "explore_actions", "VARIANTS",
           "DEMO_VERSION"]
