"""Training configuration: one dataclass, per-difficulty defaults of the original
(docs/original.md#experiments).

``make_config(env, algo, **overrides)`` sets the fields given (literally: ``max_grad_norm=None`` is "no
clipping"), fills every field still ``None`` from the preset's difficulty and the algorithm, validates every
value (errors name the field and the allowed values) and returns a :class:`TrainConfig`, which is saved as
``config.json`` with every run.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field

from mixture.algorithms import get_algorithm
from mixture.envs.presets import resolve
from mixture.errors import InputError

DIFFICULTIES = ("easy", "medium", "hard", "human")

# Best learning rates (log10) per (env family, difficulty, algorithm), docs/original.md#learning-rates;
# bc-dc uses 1e-3 (the original BC+DC's policy lr, docs/original.md#training-on-human-data) and the
# human-study presets 1e-3 for every method.
_LOG_LR = {
    ("pp", "easy"): {"marl": -3.5, "nc-ma-gail": -4, "ma-gail": -3, "mixture": -3},
    ("pcp", "easy"): {"marl": -3.5, "nc-ma-gail": -4, "ma-gail": -3, "mixture": -3},
    ("fc", "easy"): {"marl": -4, "nc-ma-gail": -4, "ma-gail": -3, "mixture": -3},
    ("pp", "medium"): {"marl": -3, "nc-ma-gail": -3.5, "ma-gail": -3, "mixture": -3},
    ("pcp", "medium"): {"marl": -3, "nc-ma-gail": -3, "ma-gail": -3, "mixture": -3.5},
    ("fc", "medium"): {"marl": -3, "nc-ma-gail": -3, "ma-gail": -3, "mixture": -3},
    ("pp", "hard"): {"marl": -3.5, "nc-ma-gail": -3.5, "ma-gail": -3, "mixture": -3},
    ("pcp", "hard"): {"marl": -3, "nc-ma-gail": -3, "ma-gail": -3, "mixture": -3.5},
    ("fc", "hard"): {"marl": -3, "nc-ma-gail": -3, "ma-gail": -3, "mixture": -3},
}
# Best BC weights (log10), medium/hard (docs/original.md#bc-weights); easy has no BC in the original
# (we use 10^-1 for the paper's MixTURE, which has online BC on every difficulty).
_LOG_BC = {
    ("pp", "medium"): {"marl": -0.5, "nc-ma-gail": -1, "ma-gail": -0.5, "mixture": -0.5},
    ("pcp", "medium"): {"marl": -1, "nc-ma-gail": -1, "ma-gail": -1, "mixture": -0.5},
    ("fc", "medium"): {"marl": -1, "nc-ma-gail": -1, "ma-gail": -1, "mixture": -0.5},
    ("pp", "hard"): {"marl": -0.5, "nc-ma-gail": -1, "ma-gail": -1, "mixture": -0.5},
    ("pcp", "hard"): {"marl": -1, "nc-ma-gail": -1, "ma-gail": -1, "mixture": -0.5},
    ("fc", "hard"): {"marl": -1, "nc-ma-gail": -1, "ma-gail": -1, "mixture": -0.5},
}

_CHOICES = {
    "discriminator": ("mixed", "decentralized", "centralized", "none"),
    "comm": ("attention", "concat", "none"),
    "bc": ("online", "offline", "none"),
    "logger": ("csv", "tensorboard", "wandb"),
    "reward_form": ("log_d", "neg_log_1m_d", "logit"),
}


@dataclass
class TrainConfig:
    """Everything a run needs; ``None`` fields are filled by :func:`make_config`."""

    env: str = "fc-5x5"
    algo: str = "mixture"
    seed: int = 0
    # budget
    iterations: int | None = None  # 500 easy, 200 medium/hard, 250 human (docs/original.md#hyper-parameters)
    frames: int | None = None  # total env frames; overrides iterations when set
    frames_per_batch: int = 4096
    num_envs: int = 64
    # model
    width: int | None = None  # 64 easy, 256 otherwise
    discriminator_width: int = 64
    comm: str | None = None
    discriminator: str | None = None
    # optimisation
    lr: float | None = None
    weight_decay: float | None = None  # 0, or 1e-5 on the human-study presets
    segments_per_minibatch: int | None = None  # 8 easy, 32 otherwise
    segment_len: int = 8
    # BC's demo segments (None: segment_len). Demos store no GRU state, so every BC segment starts from zeros:
    # one at least as long as the longest demo episode clones whole episodes from their true start state.
    bc_segment_len: int | None = None
    ppo_epochs: int = 3
    clip_epsilon: float = 0.2
    gamma: float = 0.99
    lmbda: float = 0.5
    critic_coef: float = 1.0
    entropy_coef: float = 0.0
    max_grad_norm: float | None = 5.0
    # GAIL
    discriminator_lr: float = 1e-3  # what the original used; Table 4: 1e-5 (docs/original.md#discriminators)
    discriminator_batch: int = 128
    reward_form: str = "log_d"
    normalize_reward: bool = True
    # auxiliary terms
    bc: str | None = None
    bc_coef: float | None = None
    bc_pretrain_epochs: int | None = None  # BC epochs before PPO: 50 with bc="offline", else 0
    # not the paper's: the first N PPO iterations fit only the critic (policy, channel and MIM decoder
    # frozen; the discriminator trains as usual), so a BC-pretrained policy meets a critic fit to its returns
    critic_warmup_iterations: int = 0
    mim_coef: float | None = None  # 0.1 easy, 0.01 otherwise
    # not the paper's: each action agent predicts whether its own cell burns (FireCommander; the env writes
    # the label with own_cell_fire_label=True, set automatically); mixture.objectives.own_fire
    own_fire_coef: float = 0.0
    # not the paper's: a per-class GRU after the channel, so an agent remembers what it was told
    # (mixture.modules.policy, docs/training.md#memory-of-the-channel---comm-memory-not-the-papers)
    comm_memory: bool = False
    # data
    demos: str | None = None
    demo_timesteps: int = 10_000
    # not the paper's: at every evaluation, the BC loss on this many fresh expert steps (never trained on)
    # and on as many training segments, ``bc_heldout_loss`` / ``bc_train_loss`` in metrics.csv (0: off)
    bc_heldout_steps: int = 0
    # evaluation / logging / checkpoints
    eval_every: int = 10
    eval_episodes: int = 100
    greedy_eval: bool = False
    checkpoint_every: int = 10
    logger: str = "csv"
    threads: int = 1
    out: str | None = None
    env_overrides: dict = field(default_factory=dict)

    @property
    def difficulty(self) -> str:
        return difficulty_of(self.env)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> TrainConfig:
        data = json.loads(text)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(f"unknown config fields {unknown}; allowed: {sorted(known)}")
        return cls(**data)


def difficulty_of(preset: str) -> str:
    cfg = resolve(preset)
    if cfg.family == "simple_fc":
        return "human"
    return {5: "easy", 10: "medium", 20: "hard"}.get(cfg.map_size, "medium")


def make_config(env: str = "fc-5x5", algo: str = "mixture", **overrides) -> TrainConfig:
    """A validated :class:`TrainConfig` for ``env`` / ``algo`` with the original's per-difficulty
    defaults; ``overrides`` set any field, literally (``None`` leaves a field that defaults to ``None`` to
    :func:`fill_defaults`, and is a value where one is allowed: ``max_grad_norm=None`` turns clipping off).
    Unknown fields and bad values raise ``ValueError``."""
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    for k in overrides:
        if k not in known:
            raise InputError(f"unknown config field {k!r}; allowed: {', '.join(sorted(known))}")
    return fill_defaults(TrainConfig(env=env, algo=algo, **overrides))


def fill_defaults(cfg: TrainConfig) -> TrainConfig:
    algo = get_algorithm(cfg.algo)
    if not isinstance(cfg.env_overrides, dict):
        raise InputError(f"env_overrides must be a dict of env overrides (see mixture.envs.make); got "
                         f"{cfg.env_overrides!r}")
    env_cfg = resolve(cfg.env, **cfg.env_overrides)  # validates the preset and overrides
    diff = difficulty_of(cfg.env)
    family = "fc" if env_cfg.family == "simple_fc" else env_cfg.family
    easy = diff == "easy"
    c = dataclasses.replace(cfg)
    if c.iterations is None:
        c.iterations = {"easy": 500, "medium": 200, "hard": 200, "human": 250}[diff]
    if c.width is None:
        c.width = 64 if easy else 256
    if c.segments_per_minibatch is None:
        c.segments_per_minibatch = 8 if easy else 32
    if c.comm is None:
        c.comm = algo.comm
    if c.discriminator is None:
        c.discriminator = algo.discriminator
    if c.bc is None:
        c.bc = ("none" if easy else "online") if algo.bc == "auto" else algo.bc
    if c.bc_pretrain_epochs is None:
        c.bc_pretrain_epochs = 50 if c.bc == "offline" and algo.ppo else 0  # bc-dc: BC epochs only
    if c.mim_coef is None:
        c.mim_coef = (0.1 if easy else 0.01) if algo.mim and c.comm != "none" else 0.0
    table_algo = algo.name if algo.name in ("marl", "nc-ma-gail", "ma-gail", "mixture") else "mixture"
    if c.lr is None:
        c.lr = 1e-3 if diff == "human" or algo.name == "bc-dc" else 10 ** _LOG_LR[(family, diff)][table_algo]
    if c.bc_coef is None:
        c.bc_coef = 0.1 if diff in ("easy", "human") else 10 ** _LOG_BC[(family, diff)][table_algo]
    if c.weight_decay is None:  # the user-study optimiser (docs/original.md#training-on-human-data)
        c.weight_decay = 1e-5 if diff == "human" else 0.0
    validate(c)
    return c


def validate(c: TrainConfig) -> None:
    """Raise ``ValueError`` naming the first bad field and its allowed values."""
    get_algorithm(c.algo)
    if not isinstance(c.env_overrides, dict):
        raise InputError(f"env_overrides must be a dict of env overrides (see mixture.envs.make); got "
                         f"{c.env_overrides!r}")
    resolve(c.env, **c.env_overrides)
    if isinstance(c.seed, bool) or not isinstance(c.seed, int) or c.seed < 0:
        raise InputError(f"seed must be a non-negative integer; got {c.seed!r}")
    for name in ("normalize_reward", "greedy_eval", "comm_memory"):
        if not isinstance(getattr(c, name), bool):
            raise InputError(f"{name} must be true or false; got {getattr(c, name)!r}")
    for name, allowed in _CHOICES.items():
        if getattr(c, name) not in allowed:
            raise InputError(f"{name} must be one of {', '.join(allowed)}; got {getattr(c, name)!r}")
    positive_ints = ("iterations", "frames_per_batch", "num_envs", "width", "discriminator_width",
                     "segments_per_minibatch", "segment_len", "ppo_epochs", "discriminator_batch",
                     "eval_every", "eval_episodes", "checkpoint_every", "threads", "demo_timesteps")
    for name in positive_ints:
        v = getattr(c, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise InputError(f"{name} must be a positive integer; got {v!r}")
    if c.bc_segment_len is not None and (isinstance(c.bc_segment_len, bool) or not isinstance(
            c.bc_segment_len, int) or c.bc_segment_len < 1):
        raise InputError(f"bc_segment_len must be a positive integer or None; got {c.bc_segment_len!r}")
    if isinstance(c.bc_pretrain_epochs, bool) or not isinstance(c.bc_pretrain_epochs, int) or (
            c.bc_pretrain_epochs < 0):
        raise InputError(f"bc_pretrain_epochs must be a non-negative integer; got {c.bc_pretrain_epochs!r}")
    if c.bc_pretrain_epochs and (c.bc == "none" or not get_algorithm(c.algo).ppo):
        raise InputError(f"bc_pretrain_epochs > 0 pretrains the policy by BC before PPO: it needs bc online "
                         f"or offline and a PPO method; got bc {c.bc!r}, algorithm {c.algo!r}")
    v = c.critic_warmup_iterations
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise InputError(f"critic_warmup_iterations must be a non-negative integer; got {v!r}")
    if v and not get_algorithm(c.algo).ppo:
        raise InputError(f"critic_warmup_iterations > 0 freezes the policy for the first PPO iterations: it "
                         f"needs a PPO method, not algorithm {c.algo!r}")
    if v and not c.critic_coef > 0:
        raise InputError(f"critic_warmup_iterations > 0 trains only the critic: it needs critic_coef > 0; "
                         f"got {c.critic_coef!r}")
    v = c.bc_heldout_steps
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise InputError(f"bc_heldout_steps must be a non-negative integer; got {c.bc_heldout_steps!r}")
    if c.bc_heldout_steps and c.demos:
        raise InputError(f"bc_heldout_steps > 0 scores the policy on fresh expert demonstrations of the "
                         f"preset: it needs the generated expert set, not demos={c.demos!r} (leave out "
                         f"--demos, or --bc-heldout-steps 0)")
    if c.frames is not None and (isinstance(c.frames, bool) or not isinstance(c.frames, int) or c.frames < 1):
        raise InputError(f"frames must be a positive integer; got {c.frames!r}")
    if c.frames_per_batch % c.num_envs:
        raise InputError(f"frames_per_batch ({c.frames_per_batch}) must be a multiple of num_envs "
                         f"({c.num_envs})")
    if (c.frames_per_batch // c.num_envs) % c.segment_len:
        raise InputError(f"frames_per_batch / num_envs ({c.frames_per_batch // c.num_envs}) must be a "
                         f"multiple of segment_len ({c.segment_len})")
    algo = get_algorithm(c.algo)
    if algo.ppo and c.frames_per_batch // c.segment_len < c.segments_per_minibatch:
        raise InputError(f"segments_per_minibatch ({c.segments_per_minibatch}) is more than the "
                         f"{c.frames_per_batch // c.segment_len} segments of a batch (frames_per_batch "
                         f"{c.frames_per_batch} / segment_len {c.segment_len}): no PPO step would run; raise "
                         f"--frames-per-batch or lower --segments-per-minibatch")
    if algo.ppo and algo.reward == "gail" and c.frames_per_batch < c.discriminator_batch:
        raise InputError(f"discriminator_batch ({c.discriminator_batch}) is more than frames_per_batch "
                         f"({c.frames_per_batch}): no discriminator step would run; raise --frames-per-batch "
                         f"or lower --discriminator-batch")
    for name in ("lr", "discriminator_lr", "bc_coef", "mim_coef", "gamma", "lmbda", "clip_epsilon",
                 "critic_coef", "entropy_coef", "weight_decay", "own_fire_coef"):
        v = getattr(c, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise InputError(f"{name} must be a non-negative number (finite, not a bool); got {v!r}")
    if c.mim_coef > 0 and c.comm == "none":
        raise InputError(f"mim_coef ({c.mim_coef}) > 0 reconstructs the messages of the policy's channel: it "
                         f"needs comm attention or concat, not comm 'none' (pass --mim-coef 0)")
    if not 0 < c.gamma <= 1 or not 0 <= c.lmbda <= 1:
        raise InputError(f"gamma must be in (0, 1] and lmbda in [0, 1]; got {c.gamma}, {c.lmbda}")
    v = c.max_grad_norm
    if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                          or v <= 0):
        raise InputError(f"max_grad_norm must be a positive finite number or None; got {v!r}")
    if c.own_fire_coef > 0 and resolve(c.env).family != "fc":
        raise InputError(f"own_fire_coef > 0 predicts the action agents' own burning cell: it needs a "
                         f"FireCommander preset (fc-*), not {c.env!r}")
    if c.comm_memory and c.comm == "none":
        raise InputError(f"comm_memory remembers the channel's messages: it needs comm 'attention' or "
                         f"'concat', and {c.algo!r} runs with comm 'none'")
    algo = get_algorithm(c.algo)
    if algo.reward == "gail" and c.discriminator == "none":
        raise InputError(f"algorithm {c.algo!r} needs a discriminator: mixed, decentralized or centralized")


#: ``--fast``: more envs, 4x larger iterations, larger minibatches, 2 threads (large matmuls gain from the
#: second core; the paper's tiny minibatches do not), and on the 5x5 presets one PPO epoch instead of three.
#: Measured in docs/training.md: the paper profile's final episode length on the 5x5 presets and on fc-10x10.
FAST_PROFILE = {"num_envs": 256, "frames_per_batch": 16384, "threads": 2}
#: ``--fast`` PPO epochs per difficulty: one epoch reaches the paper profile's result on the 5x5 presets and
#: on fc-10x10 but not on pp-10x10 (19.8 vs 13.2; three epochs: 13.7).
FAST_PPO_EPOCHS = {"easy": 1, "medium": 3, "hard": 3, "human": 3}
#: ``--fast`` minibatches as a multiple of the paper's (8 segments easy, 32 otherwise): 128 segments on every
#: preset. 16x everywhere (512 segments at width 256: 4 gradient steps an iteration) learned too little on
#: fc-10x10 (62.5 vs the paper profile's 43.4 after the medium budget, 43.2 with 4x) and took 5.4 GiB on
#: fc-20x20 (3.1 GiB with 4x).
FAST_MINIBATCH_FACTOR = {"easy": 16, "medium": 4, "hard": 4, "human": 4}
#: ... and a 3x learning rate (fewer gradient steps per frame; best of {1x, 3x} on fc-5x5, with 3 epochs).
FAST_LR_FACTOR = 3.0


def fast_validated(cfg: TrainConfig) -> bool:
    """Whether ``--fast`` is known to end where the paper profile does for a run like ``cfg``: methods trained
    with online BC (MixTURE: docs/training.md), and offline methods, which ``--fast`` leaves unchanged. A
    method that learns from its reward alone (GAIL or the env reward, no online BC) is not: MixTURE without
    BC on fc-5x5 ends at 77.4 steps under ``--fast`` (3 seeds) and at 20.99 under the paper profile (seed 0)
    (docs/investigations/gail-firecommander.md). ``--fast`` takes 48x fewer gradient steps per frame on the
    5x5 presets, which BC's supervised signal survives and RL from scratch does not."""
    return not get_algorithm(cfg.algo).ppo or cfg.bc == "online"


def fast_overrides(env: str, algo: str, overrides: dict) -> dict:
    """``overrides`` (``TrainConfig`` fields; ``None`` = not given) with the ``--fast`` profile filled in
    where a field was not given: :data:`FAST_PROFILE`, the difficulty's PPO epochs, minibatch factor, the
    3x learning rate and, without ``frames`` or ``iterations``, the paper's frame budget. An offline method
    (``bc-dc``: BC epochs over the demos, no env frames) keeps the paper's settings."""
    out = dict(overrides)
    if not get_algorithm(algo).ppo:  # bc-dc trains offline on the demos: no env frames to batch differently
        return out
    base = make_config(env, algo)
    profile = {**FAST_PROFILE, "ppo_epochs": FAST_PPO_EPOCHS[base.difficulty]}
    for k, v in profile.items():
        out[k] = out.get(k) or v
    if out.get("segments_per_minibatch") is None:
        out["segments_per_minibatch"] = FAST_MINIBATCH_FACTOR[base.difficulty] * base.segments_per_minibatch
    if out.get("lr") is None:
        out["lr"] = FAST_LR_FACTOR * base.lr
    if out.get("frames") is None and out.get("iterations") is None:
        out["frames"] = base.iterations * base.frames_per_batch  # the paper's frame budget
    return out
