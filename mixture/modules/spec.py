"""Sizes of the agent groups a module is built for, and input validation shared by the modules.

``AgentGroups`` is the only thing a module needs to know about an environment: the groups (agent classes)
in env order, the number of agents of each, their observation size, their number of discrete actions and
the size of the discrete message (``comm_size``, ``None`` without communication). It is built from an
``mixture.envs.presets.EnvConfig`` (``AgentGroups.from_config(resolve("fc-5x5"))``) or by hand.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from mixture.errors import InputError
from mixture.modules.noise import in_vmap


@dataclass(frozen=True)
class AgentGroups:
    """Groups of agents, in env order (sensing class first).

    Attributes:
        teams: group name -> number of agents ``n_g``.
        obs_dims: group name -> size of ``(g, "observation")``'s last dim.
        n_actions: group name -> number of discrete env actions of ``(g, "action")``.
        comm_size: number of discrete messages of ``(g, "message")`` (``None``: no message head).
    """

    teams: Mapping[str, int]
    obs_dims: Mapping[str, int]
    n_actions: Mapping[str, int]
    comm_size: int | None = None

    def __post_init__(self) -> None:
        if not self.teams:
            raise InputError("AgentGroups needs at least one group")
        for name, table in (("obs_dims", self.obs_dims), ("n_actions", self.n_actions)):
            missing = [g for g in self.teams if g not in table]
            if missing:
                raise InputError(f"AgentGroups.{name} lacks groups {missing}")
        for g, n in self.teams.items():
            if int(n) < 1:
                raise InputError(f"group {g!r} has {n} agents; need at least 1")

    @classmethod
    def from_config(cls, cfg) -> AgentGroups:
        """Build from a ``mixture.envs.presets.EnvConfig`` (``cfg.teams``, ``cfg.obs_dim(g)``, ...)."""
        return cls(
            teams=dict(cfg.teams),
            obs_dims={g: int(cfg.obs_dim(g)) for g in cfg.teams},
            n_actions={g: int(cfg.n_actions(g)) for g in cfg.teams},
            comm_size=cfg.comm_size or None,
        )

    @classmethod
    def coerce(cls, spec) -> AgentGroups:
        """Accept an ``AgentGroups``, an ``EnvConfig`` or a preset name."""
        if isinstance(spec, AgentGroups):
            return spec
        if isinstance(spec, str):
            from mixture.envs.presets import resolve

            return cls.from_config(resolve(spec))
        if hasattr(spec, "teams") and hasattr(spec, "obs_dim"):
            return cls.from_config(spec)
        raise TypeError(f"expected AgentGroups, EnvConfig or preset name, got {type(spec).__name__}")

    @property
    def groups(self) -> tuple[str, ...]:
        return tuple(self.teams)

    @property
    def n_agents(self) -> int:
        return sum(self.teams.values())

    def n_logits(self, g: str) -> int:
        """Width of the joint head of group ``g``: env actions plus messages (if any)."""
        return self.n_actions[g] + (self.comm_size or 0)

    def action_dim(self, g: str) -> int:
        """Width of the one-hot action encoding ``[onehot(message), onehot(action)]``
        (docs/original.md#observation-encoding)."""
        return self.n_actions[g] + (self.comm_size or 0)


class MissingKeyError(KeyError):
    """A ``KeyError`` whose message prints as written (no repr quoting)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def check_tensor(
    td: TensorDictBase,
    key: NestedKey,
    trailing: Iterable[int] | None,
    *,
    what: str,
    dtype_float: bool | None = None,
    finite: bool = True,
    dtype: torch.dtype | None = None,
) -> torch.Tensor:
    """Read ``td[key]`` and raise a clear error if it is missing, badly shaped or not finite.

    ``trailing`` are the expected last dims (``None`` skips the shape check); ``dtype`` (e.g. the reading
    module's parameter dtype) the exact floating dtype expected.
    """
    value = td.get(key, None)
    if value is None:
        present = sorted(str(k) for k in td.keys(True, True) if not (isinstance(k, tuple) and k[0] == "next"))
        raise MissingKeyError(
            f"{what}: missing key {key!r} in the input TensorDict (present: {', '.join(present[:24])})"
        )
    if trailing is not None:
        trailing = tuple(int(t) for t in trailing)
        k = len(trailing)
        if value.dim() < k or tuple(value.shape[value.dim() - k :]) != trailing:
            raise InputError(
                f"{what}: {key!r} has shape {tuple(value.shape)}, expected [*B, "
                f"{', '.join(map(str, trailing))}]"
            )
    if dtype_float is True and not value.is_floating_point():
        raise TypeError(f"{what}: {key!r} must be floating point, got {value.dtype}")
    if dtype_float is False and value.is_floating_point():
        raise TypeError(f"{what}: {key!r} must hold integer indices, got {value.dtype}")
    if dtype is not None and value.is_floating_point() and value.dtype != dtype:
        raise TypeError(f"{what}: {key!r} is {value.dtype} but the module's parameters are {dtype} (cast "
                        f"the input, e.g. td[{key!r}] = td[{key!r}].to({dtype}), or the module with "
                        f".to({dtype}))")
    # Inside torch.vmap (a group of seeds) a tensor's contents cannot be read on the host: the value checks
    # are skipped there; the group trainer feeds env and dataset tensors checked where they were made.
    if finite and value.is_floating_point() and not in_vmap() and not bool(torch.isfinite(value).all()):
        raise InputError(f"{what}: {key!r} contains NaN or infinite values")
    return value


def check_index(
    td: TensorDictBase, key: NestedKey, n_agents: int, n_values: int, *, what: str
) -> torch.Tensor:
    """Read an integer action / message ``[*B, n_agents]`` and check its range."""
    value = check_tensor(td, key, (n_agents,), what=what, dtype_float=False)
    if value.numel() and not in_vmap() and (int(value.min()) < 0 or int(value.max()) >= n_values):
        raise InputError(
            f"{what}: {key!r} holds values outside [0, {n_values - 1}] "
            f"(min {int(value.min())}, max {int(value.max())})"
        )
    return value


def ensure_group(td: TensorDictBase, prefix: tuple[str, ...], g: str, n: int) -> None:
    """Create ``td[(*prefix, g)]`` with the agent batch dim if absent
    (docs/torchrl_notes.md#nested-groups-under-next)."""
    from tensordict import TensorDict

    key: tuple[str, ...] = ()
    for part in (*prefix, g):
        key = (*key, part)
        if key not in td.keys(True):
            size = (*td.batch_size, n) if part == g and key == (*prefix, g) else td.batch_size
            td.set(key, TensorDict(batch_size=size, device=td.device))
