"""Environment presets: the paper's Table 1 (synthetic data) and Table 2 (human study).

A :class:`EnvConfig` holds every parameter of one environment; ``PRESETS`` maps a preset name to its
config. ``mixture.envs.make`` builds an env from a name plus validated overrides.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from mixture.errors import InputError

#: The env families and, for each, the agent groups in env order (sensing class first).
FAMILY_GROUPS: dict[str, tuple[str, ...]] = {
    "pp": ("predator",),
    "pcp": ("predator", "capture"),
    "fc": ("perception", "action"),
    "simple_fc": ("perception", "action"),
}

#: Number of discrete environment actions per group (4 moves + stay, + capture / extinguish).
GROUP_N_ACTIONS: dict[str, int] = {"predator": 5, "capture": 6, "perception": 5, "action": 6}

#: Groups that observe the grid (``pos`` + ``vision``); the others observe only ``pos``.
SENSING_GROUPS = frozenset({"predator", "perception"})

#: The paper's message count: the K-means messages of the heuristic-comm methods (26 clusters) and the
#: human-study menu (24 messages + "incorrect" + the null message).
PAPER_COMM_SIZE = 26


@dataclass(frozen=True)
class EnvConfig:
    """Every parameter of one grid-world environment.

    ``teams`` maps group name -> number of agents, in env order (sensing group first).
    ``n_targets`` is the number of prey (PP/PCP) or of initial fires (FC).
    ``fire_propagation_period`` is SimpleFireCommander's spread period (``None``: fire never spreads).
    ``own_cell_fire`` (FireCommander only, a diagnostic, not the paper's env): each action agent also
    observes whether the cell it stands on burns — one more feature after its position, so the action
    group's observation is ``[pos(2), burning(1)]``. It removes the need to be told by the perception agents
    (docs/investigations/fc-10x10.md, the oracle check).
    ``own_cell_fire_label`` (FireCommander only, not the paper's env): the same bit as a **training label**
    the policy does not observe: the action group's outputs carry ``("action", "own_cell_fire")``
    ``[n_action, 1]`` float (1 where the agent's cell burns), its observation stays ``pos``. The
    ``--own-fire-coef`` auxiliary loss (mixture.objectives.own_fire) reads it, centralised training only.
    """

    family: str
    map_size: int
    teams: dict[str, int]
    n_targets: int
    vision: int
    max_steps: int
    fire_propagation_period: int | None = None
    comm_size: int | None = None
    null_message: bool = False
    own_cell_fire: bool = False
    own_cell_fire_label: bool = False

    @property
    def groups(self) -> tuple[str, ...]:
        return tuple(self.teams)

    @property
    def n_agents(self) -> int:
        return sum(self.teams.values())

    def n_channels(self) -> int:
        """Vision channels of a sensing agent (occupancy per class, target, boundary)."""
        return len(self.teams) + 2

    def env_obs_dim(self, group: str) -> int:
        """Size of the flat env observation ``[pos(2), vision(C*(2v+1)^2)]``
        (docs/original.md#encoded-sizes)."""
        if group in SENSING_GROUPS:
            return 2 + self.n_channels() * (2 * self.vision + 1) ** 2
        return 3 if self.own_cell_fire and group == "action" else 2

    def message_dim(self) -> int:
        """Encoded size of one incoming message (``comm_size``, or ``comm_size - 1`` with a null message)."""
        if not self.comm_size:
            return 0
        return self.comm_size - 1 if self.null_message else self.comm_size

    def obs_dim(self, group: str) -> int:
        """Size of ``(group, "observation")``: incoming messages of the other agents, then env obs."""
        return (self.n_agents - 1) * self.message_dim() + self.env_obs_dim(group)

    def n_actions(self, group: str) -> int:
        return GROUP_N_ACTIONS[group]

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _pp(n, pred, v, steps):
    return EnvConfig("pp", n, {"predator": pred}, 1, v, steps)


def _pcp(n, pred, cap, v, steps):
    return EnvConfig("pcp", n, {"predator": pred, "capture": cap}, 1, v, steps)


def _fc(n, per, act, fires, v, steps, family="fc", period=None):
    return EnvConfig(family, n, {"perception": per, "action": act}, fires, v, steps, period)


PRESETS: dict[str, EnvConfig] = {
    # Table 1 (synthetic dataset); docs/original.md#presets.
    "pp-5x5": _pp(5, 3, 0, 20),
    "pp-10x10": _pp(10, 6, 1, 80),
    "pp-20x20": _pp(20, 10, 2, 80),
    "pcp-5x5": _pcp(5, 2, 1, 0, 40),
    "pcp-10x10": _pcp(10, 3, 3, 1, 80),
    "pcp-20x20": _pcp(20, 6, 4, 2, 80),
    "fc-5x5": _fc(5, 2, 1, 1, 1, 80),
    "fc-10x10": _fc(10, 3, 3, 1, 1, 80),
    "fc-20x20": _fc(20, 6, 4, 1, 2, 80),
    # Table 2 (human study): SimpleFireCommander, propagation period 12, 80-step cap
    # (docs/original.md#training-on-human-data). The paper's team sizes and fire counts; the original code's 5
    # action agents at 20x20 is the override ``make("fc-human-hard", n_action=5)``.
    "fc-human-easy": _fc(8, 3, 2, 1, 1, 80, "simple_fc", 12),
    "fc-human-moderate": _fc(10, 2, 2, 5, 1, 80, "simple_fc", 12),
    "fc-human-hard": _fc(20, 4, 6, 10, 2, 80, "simple_fc", 12),
}

#: Overrides accepted by ``make`` and the config field each one sets.
_TEAM_OVERRIDES = ("n_predator", "n_capture", "n_perception", "n_action")
OVERRIDES = ("n_prey", "n_fires", "max_steps", "vision", "map_size", "fire_propagation_period",
             "comm_size", "null_message", "own_cell_fire", "own_cell_fire_label", *_TEAM_OVERRIDES)


def list_presets() -> list[str]:
    """Names of every registered preset, in Table order."""
    return list(PRESETS)


def resolve(name: str, **overrides) -> EnvConfig:
    """Return the config of preset ``name`` with validated ``overrides`` applied.

    Raises ``ValueError`` naming the unknown preset / override / bad value and the allowed values.
    """
    if name not in PRESETS:
        raise InputError(f"unknown preset {name!r}; allowed presets: {', '.join(PRESETS)}")
    cfg = PRESETS[name]
    teams = dict(cfg.teams)
    changes: dict = {}
    for key, value in overrides.items():
        if key not in OVERRIDES:
            raise InputError(f"unknown override {key!r} for preset {name!r}; allowed overrides: "
                             f"{', '.join(OVERRIDES)}")
        if key in _TEAM_OVERRIDES:
            group = key[2:]
            if group not in teams:
                raise InputError(f"override {key!r} does not apply to preset {name!r} (groups: "
                                 f"{', '.join(teams)})")
            _check_int(key, value, 1, 10)
            teams[group] = int(value)
        elif key in ("n_prey", "n_fires"):
            wanted = "n_prey" if cfg.family in ("pp", "pcp") else "n_fires"
            if key != wanted:
                raise InputError(f"override {key!r} does not apply to preset {name!r}; use {wanted!r}")
            _check_int(key, value, 1, 10_000)
            changes["n_targets"] = int(value)
        elif key == "max_steps":
            _check_int(key, value, 1, 1_000_000)
            changes[key] = int(value)
        elif key == "vision":
            _check_int(key, value, 0, 10)
            changes[key] = int(value)
        elif key == "map_size":
            _check_int(key, value, 2, 1000)
            changes[key] = int(value)
        elif key == "fire_propagation_period":
            if cfg.family != "simple_fc":
                raise InputError(f"override 'fire_propagation_period' applies only to fc-human-* presets,"
                                 f" not {name!r}")
            if value is not None:
                _check_int(key, value, 1, 1_000_000)
            changes[key] = value
        elif key == "comm_size":
            if value is not None:
                _check_int(key, value, 2, 1024)
            changes[key] = value
        elif key in ("null_message", "own_cell_fire", "own_cell_fire_label"):
            if not isinstance(value, bool):
                raise InputError(f"{key} must be True or False, got {value!r}")
            if key.startswith("own_cell_fire") and cfg.family != "fc":
                raise InputError(f"override {key!r} applies only to the fc-* presets "
                                 f"(FireCommander), not {name!r}")
            changes[key] = value
    new = dataclasses.replace(cfg, teams=teams, **changes)
    n_cells = new.map_size**2
    if new.n_agents + new.n_targets > n_cells:
        raise InputError(f"{new.n_agents} agents + {new.n_targets} targets do not fit on a "
                         f"{new.map_size}x{new.map_size} grid (placement needs distinct cells)")
    if new.null_message and not new.comm_size:
        raise InputError("null_message=True needs comm_size (e.g. comm_size=26)")
    return new


def _check_int(key, value, lo, hi):
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise InputError(f"{key} must be an integer in [{lo}, {hi}], got {value!r}")
