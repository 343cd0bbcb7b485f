"""The TensorDict policy that runs an expert core on a batched env."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from mixture.envs.presets import SENSING_GROUPS, EnvConfig
from mixture.errors import InputError

from ._grid import decode_pos
from .fire import FireExpert
from .predator import PredatorExpert


class ExpertPolicy(TensorDictModuleBase):
    """Scripted expert as a TensorDict policy.

    Reads ``(g, "observation")`` of every group (the env part: the last ``cfg.env_obs_dim(g)`` features, so
    incoming messages are ignored) and the episode-start marker (``"is_init"`` if present, else
    ``"episode_len" == 0``), writes ``(g, "action")`` int64 ``[*B, n_g]``. The team memory lives in the
    numpy ``core`` (one slot per env of the flattened batch) and is cleared for an env when its episode
    starts. The global ``"state"`` is never read.

    With a comm-enabled env (``cfg.comm_size``) the expert does not communicate: it also writes
    ``(g, "message")`` = the env's "no message" convention (index ``comm_size - 1`` = null with
    ``null_message``, else 0), so that it can run in such envs; demonstration messages come from the K-means
    heuristic applied to a dataset afterwards (docs/original.md#k-means-messages). In an env whose
    ``JointMessageAction`` folds a group's message into its action (``joint_groups``), that group's
    ``(g, "action")`` is the joint index ``move * comm_size + silent message`` and no message is written.
    """

    def __init__(self, config: EnvConfig, core, name: str, variant: str, *,
                 joint_groups: tuple[str, ...] = ()):
        super().__init__()
        self.config = config
        self.core = core
        self.name = name
        self.variant = variant
        self.groups = tuple(config.groups)
        self.joint_groups = tuple(joint_groups)
        self.in_keys = [(g, "observation") for g in self.groups] + ["is_init", "episode_len"]
        self.out_keys = [(g, "action") for g in self.groups]
        if config.comm_size:
            self.out_keys += [(g, "message") for g in self.groups if g not in self.joint_groups]
            self.silent_message = config.comm_size - 1 if config.null_message else 0

    def _episode_start(self, td: TensorDictBase, batch: int) -> np.ndarray:
        for key in ("is_init", "episode_len"):
            value = td.get(key, None)
            if value is not None:
                value = value.reshape(batch, -1)[:, 0].cpu().numpy()
                return value.astype(bool) if key == "is_init" else value == 0
        raise KeyError("the expert needs 'is_init' (InitTracker) or 'episode_len' in the tensordict to "
                       "detect episode starts")

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        cfg = self.config
        N, v = cfg.map_size, cfg.vision
        side, channels = 2 * v + 1, cfg.n_channels()
        lead = td.batch_size
        batch = int(np.prod(lead)) if len(lead) else 1
        positions, vision = {}, None
        device = None
        for g in self.groups:
            obs = td.get((g, "observation"))
            device = obs.device
            n = cfg.teams[g]
            env_obs = obs.reshape(batch, n, obs.shape[-1])[..., -cfg.env_obs_dim(g):].cpu().numpy()
            positions[g] = decode_pos(env_obs[..., :2], N)
            if g in SENSING_GROUPS:
                vision = env_obs[..., 2:].reshape(batch, n, channels, side, side)
        actions = self.core.act(positions, vision, self._episode_start(td, batch))
        for g in self.groups:
            a = torch.as_tensor(actions[g], dtype=torch.int64, device=device).reshape(*lead, cfg.teams[g])
            if g in self.joint_groups:  # JointMessageAction: one index for the move and the (silent) message
                td.set((g, "action"), a * cfg.comm_size + self.silent_message)
                continue
            td.set((g, "action"), a)
            if cfg.comm_size:
                td.set((g, "message"), torch.full((*lead, cfg.teams[g]), self.silent_message,
                                                  dtype=torch.int64, device=device))
        return td

    def extra_repr(self) -> str:
        joint = f", joint_groups={self.joint_groups}" if self.joint_groups else ""
        return f"expert={self.name!r}, variant={self.variant!r}, groups={self.groups}{joint}"


def build_core(config: EnvConfig, variant: str, rng: np.random.Generator):
    fam, teams = config.family, config.teams
    if fam == "pp":
        return PredatorExpert(config.map_size, config.vision, teams["predator"], 0, rng=rng), "predator_prey"
    if fam == "pcp":
        core = PredatorExpert(config.map_size, config.vision, teams["predator"], teams["capture"], rng=rng)
        return core, "predator_capture"
    if fam in ("fc", "simple_fc"):
        core = FireExpert(config.map_size, config.vision, config.teams["perception"], config.teams["action"],
                          variant=variant, rng=rng)
        return core, "fire_commander"
    raise InputError(f"no expert for env family {fam!r}")
