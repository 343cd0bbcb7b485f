"""The MixTURE trainer: one loop over TorchRL pieces (paper Algorithm 1,
docs/original.md#training-procedures).

Per iteration::

    data = collector.rollout()                       # [num_envs, T], T = frames_per_batch / num_envs
    GAILReward(D)(data); RewardNormalizer(data)      # r = log D(o, a) with the current D, / running std
    D update: floor(E*T / 128) steps of 128 policy + 128 expert transitions, its own Adam
    3 PPO epochs: GAE with the current critic, the batch cut into 8-step segments (stored hidden states),
        minibatches of 8 / 32 segments, each with a BC minibatch of demo segments and the MIM term:
        L = L_PPO + lambda_BC * L_BC + lambda_MIM * L_MIM, one Adam over everything but D, clip 5.0

``bc-dc`` (and ``--bc offline``) runs epochs of BC over the demo segments instead of (before) PPO.
Policy and expert samples come from TorchRL replay buffers drawn without replacement
(mixture.data.replay). Everything random draws from torch's global RNG (seeded) or the trainer's own
generator, and both are in the checkpoint together with the env's state and the collector's carrier, so a
resumed run continues exactly where the killed one stopped.

With ``seeds=[...]`` the trainer runs S seeds at once: batches carry a leading seed dimension
(``[S, num_envs, T]``), every module call is one ``torch.vmap`` over the seeds' stacked parameters
(mixture.training.ensemble), and each seed keeps its own generators, samplers, normaliser and run
directory; a solo run is ``S = 1`` of the same code (its calls are not vmapped).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
import time
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType, set_exploration_type

from mixture.algorithms import get_algorithm
from mixture.data.replay import ReplaySampler
from mixture.envs.episodes import first_episodes
from mixture.envs.presets import PAPER_COMM_SIZE, resolve
from mixture.envs.rng import stream_seed
from mixture.errors import InputError
from mixture.experts import DEMO_VERSION
from mixture.modules import (
    GAILReward,
    RewardNormalizer,
    make_critic,
    make_discriminator,
    make_mim_decoder,
    make_policy,
)
from mixture.objectives import BCLoss, DiscriminatorLoss, MixTURELoss
from mixture.objectives._utils import make_adam
from mixture.objectives.own_fire import GROUP as OWN_FIRE_GROUP
from mixture.objectives.own_fire import LABEL as OWN_FIRE_LABEL
from mixture.training.checkpoint import atomic_save, atomic_write_text, check_out_dir, load_checkpoint
from mixture.training.config import TrainConfig, fill_defaults
from mixture.training.ensemble import (
    SeedEnsemble,
    parameter_names,
    slice_optimizer_state,
    stack_optimizer_states,
)
from mixture.training.evaluation import episode_stats, evaluate, make_policy_env
from mixture.training.metrics import MetricsLog, require_backend
from mixture.training.stats import bootstrap_iqm, iqm

#: keys of :func:`~mixture.envs.rng.stream_seed`: seed ``s``'s training envs are seeded
#: ``stream_seed(TRAIN_STREAMS, s)`` and its evaluation at iteration ``it``
#: ``stream_seed(EVAL_STREAMS, s, it)``, so two seeds (or two blocks of a group) never share an env stream;
#: before 2026-12-25 they were seeded ``s`` and ``s + 1_000_003 + 7919 * it``, and an env seeded ``s`` plays
#: the streams ``s + i``: seeds ``s`` and ``s + 1`` shared all their env streams but one
TRAIN_STREAMS, EVAL_STREAMS = 1, 2
#: the held-out expert set of ``bc_heldout_steps``: env ``i`` of a set seeded ``s`` plays stream ``s + i``, so
#: the training set (seed 0, at most 256 envs) never meets these streams, and the trainer's own envs (seeded
#: with :func:`~mixture.envs.rng.stream_seed`) meet them with probability ~2**-50
HELDOUT_DEMO_SEED = 2_000_003
#: config fields a resumed run may change (``--resume``): where it writes, how many torch threads it uses and
#: its budget (``iterations`` / ``frames``: nothing else depends on the total, so a run extended on resume
#: computes what a run started with the longer budget does; the budget may not end before the checkpoint)
RESUME_MAY_CHANGE = ("out", "threads", "iterations", "frames")
#: segments per forward of the held-out BC probe
PROBE_CHUNK = 256
#: evaluation keys logged for the policy right after BC pretraining (``pretrain_<key>`` in the first
#: iteration's metrics row and in ``summary.json``), on the same episodes as iteration 0's evaluation
PRETRAIN_EVAL_KEYS = ("episode_len_mean", "success_rate")


class NonFiniteLossError(RuntimeError):
    """A loss, a gradient or a weight became NaN / inf; the run stops and keeps its last good checkpoint."""


def env_overrides(cfg: TrainConfig) -> dict:
    """The env overrides of a run: the config's plus the 26-message channel for heuristic-comm methods
    (with the null message on the human-study presets, as the original user-study runs)."""
    over = dict(cfg.env_overrides)
    if cfg.own_fire_coef > 0:  # the auxiliary loss's label, in the rollouts and the (regenerated) demos
        over.setdefault("own_cell_fire_label", True)
    if get_algorithm(cfg.algo).env_messages:
        over.setdefault("comm_size", PAPER_COMM_SIZE)
        over.setdefault("null_message", resolve(cfg.env).family == "simple_fc")
    return over


def with_demo_env(cfg: TrainConfig) -> TrainConfig:
    """``cfg`` with the env's message channel taken from the metadata of its demo set ``cfg.demos``.

    A set with messages (converted withComm recordings, expert demos with K-means messages) was recorded in
    an env with ``comm_size`` / ``null_message``, and every method trains in that env: the fields that
    ``cfg.env_overrides`` does not set are filled from the set's metadata (and so saved in config.json, for
    ``mixture eval`` and ``--resume``). Fields the user set are kept; a difference is then refused by
    ``load_demos`` with the fields that differ. A method that learns the demonstrators' messages
    (``env_messages``: ``ma-gail``) refuses a set without messages.
    """
    if not cfg.demos:
        return cfg
    from mixture.data.demos import DatasetError, demo_env

    algo = get_algorithm(cfg.algo)
    _, over = demo_env(cfg.demos)
    needs_demos = algo.reward == "gail" or cfg.bc != "none"
    if needs_demos and algo.env_messages and not over and "comm_size" not in cfg.env_overrides:
        raise DatasetError(
            f"algorithm {cfg.algo!r} learns the demonstrators' messages, but demo set {cfg.demos} has none "
            f"(comm_size: dataset None, {cfg.algo} needs {PAPER_COMM_SIZE}); use a set with messages "
            f"(mixture convert-recordings --mode withcomm, or mixture demos --comm-size {PAPER_COMM_SIZE}) "
            "or a method without env messages (mixture, nc-ma-gail, bc-dc)")
    merged = {**over, **cfg.env_overrides}
    if merged == cfg.env_overrides:
        return cfg
    resolve(cfg.env, **merged)  # validates the merged overrides
    return dataclasses.replace(cfg, env_overrides=merged)


def demo_cache_dir() -> Path:
    return Path(os.environ.get("MIXTURE_CACHE", Path.home() / ".cache" / "mixture")) / "demos"


def obtain_demos(cfg: TrainConfig, overrides: dict, progress: bool = False, log=print, *,
                 timesteps: int | None = None, seed: int = 0) -> TensorDictBase:
    """Load ``cfg.demos`` (validated against the env), or generate the expert dataset for the preset
    (``timesteps``, default ``cfg.demo_timesteps``, with expert / env seed ``seed``) and cache it
    (atomically) under ``$MIXTURE_CACHE/demos``."""
    from mixture.data import DatasetError, generate_demos, load_demos, save_demos

    env_cfg = resolve(cfg.env, **overrides)
    if cfg.demos:
        return load_demos(cfg.demos, env_cfg)
    timesteps = cfg.demo_timesteps if timesteps is None else timesteps
    comm = overrides.get("comm_size")
    base = {k: v for k, v in overrides.items() if k not in ("comm_size", "null_message")}
    tag = "_".join(f"{k}{v}" for k, v in sorted(base.items()))
    name = f"{cfg.env}{'_' + tag if tag else ''}_t{timesteps}_s{seed}"
    if comm:
        name += f"_comm{comm}{'null' if overrides.get('null_message') else ''}"
    name += f"_v{DEMO_VERSION}"  # sets cached by code that recorded other demonstrations are not reused
    path = demo_cache_dir() / name
    stale = False
    if path.exists():
        try:
            return load_demos(path, env_cfg)
        except DatasetError as err:  # written by another mixture version, or damaged: regenerate it
            log(f"cached demonstrations at {path} are unusable ({err}); regenerating")
            stale = True
    log(f"generating {timesteps} expert demonstration steps for {cfg.env} -> {path}")
    td = generate_demos(cfg.env, timesteps, seed=seed, comm_size=comm,
                        null_message=bool(overrides.get("null_message")), progress=progress, **base)
    try:
        save_demos(td, path, overwrite=stale)
    except FileExistsError:  # another run cached it meanwhile
        pass
    return load_demos(path, env_cfg)


class _GroupPolicy(TensorDictModuleBase):
    """The policies of a seed group acting in one env of ``S * E`` envs (block ``k`` = seed ``k``'s envs):
    one vmapped forward of the stacked policies over the ``[S, E]`` view, each seed sampling from its own
    generator (``generators``, swapped by the trainer for evaluation)."""

    def __init__(self, ensemble: SeedEnsemble, generators: list[torch.Generator]):
        super().__init__()
        policy = ensemble.template.policy
        self.in_keys, self.out_keys = list(policy.in_keys), list(policy.out_keys)
        self._ensemble, self.generators = ensemble, generators

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        S = self._ensemble.size
        x = td.select(*self.in_keys, strict=False).reshape(S, -1)
        out = self._ensemble.vmap(lambda m, t: m.policy(t), x, generators=self.generators)
        return td.update(out.reshape(td.batch_size))


class Trainer:
    """Train one algorithm on one preset, for one seed or a group of seeds; see the module docstring.

    Args:
        cfg: a :class:`TrainConfig` (``None`` fields are filled from the per-difficulty defaults).
        out: the run directory (``config.json``, ``metrics.csv``, ``checkpoints/``, ``summary.json``); for a
            group, the group's directory: seed ``k``'s run is ``out/seed_<k>`` (a solo run's files), and
            ``out/summary.json`` adds the IQM and 95 % bootstrap CI across seeds.
        seeds: train these seeds together (default ``[cfg.seed]``, a solo run). With more than one, every
            seed's parameters are stacked and each update is one vmapped call for all of them
            (mixture.training.ensemble); seed ``k`` is initialised, sampled and seeded as its solo run.
        demos: a demonstration TensorDict (default: ``cfg.demos`` or the cached expert dataset).
        log: a ``print``-like callable for messages (demo generation, resume).
        progress: show a tqdm progress bar (frames/s, latest evaluation).
    """

    def __init__(self, cfg: TrainConfig, out: str | os.PathLike, *, seeds=None,
                 demos: TensorDictBase | None = None, log=print, progress: bool = False):
        cfg = with_demo_env(fill_defaults(cfg))
        seeds = [cfg.seed] if seeds is None else list(seeds)
        bad = [s for s in seeds if isinstance(s, bool) or not isinstance(s, numbers.Integral) or s < 0]
        if bad:
            raise InputError(f"seeds must be non-negative integers; got {bad[0]!r} in {seeds}")
        self.seeds = [int(s) for s in seeds]
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise InputError(f"seeds must be distinct integers, at least one; got {self.seeds}")
        self.S = S = len(self.seeds)
        self.out = Path(out)
        self.dirs = [self.out] if S == 1 else [self.out / f"seed_{s}" for s in self.seeds]
        self.cfgs = ([cfg if cfg.seed == self.seeds[0] else dataclasses.replace(cfg, seed=self.seeds[0])]
                     if S == 1 else [dataclasses.replace(cfg, seed=s, out=str(d))
                                     for s, d in zip(self.seeds, self.dirs)])
        self.cfg = self.cfgs[0]
        self.log = log
        self.progress = progress
        require_backend(cfg.logger)  # before the demonstrations are generated, not at the first logged row
        torch.set_num_threads(cfg.threads)
        self.algo = get_algorithm(cfg.algo)
        self.overrides = env_overrides(cfg)
        self.env_cfg = resolve(cfg.env, **self.overrides)  # resolved once; every env below is built from it
        self.demos = self._load_demos(demos)
        self._build_losses()
        self._build_data()
        self._build_envs()
        self.iteration = 0
        self.frames = 0  # per seed
        self.train_time = 0.0
        # BC pretraining (iteration 0 -> 1) is checkpointed after each epoch: epochs done, last epoch stats
        self.pretrain_epochs_done = 0
        self.pretrain_stats: dict = {}
        # the pretrained policy's evaluation (before any PPO update), one dict a seed; None until it ran
        self.pretrain_evals: list[dict] | None = None
        self.bests = [math.inf] * S
        self.last_evals: list[dict] = [{} for _ in range(S)]
        self.timings = {"collect": 0.0, "discriminator": 0.0, "policy": 0.0, "evaluate": 0.0}
        self.metrics_logs = [MetricsLog(d / "metrics.csv", backend=c.logger, config=c,
                                        exp_name=f"{c.algo}_{c.env}_s{c.seed}")
                             for c, d in zip(self.cfgs, self.dirs)]

    # A solo run's attributes (the first seed's, for a group).
    best = property(lambda self: self.bests[0], lambda self, v: self.bests.__setitem__(0, v))
    last_eval = property(lambda self: self.last_evals[0], lambda self, v: self.last_evals.__setitem__(0, v))
    metrics = property(lambda self: self.metrics_logs[0])
    gen = property(lambda self: self.gens[0])
    normalizer = property(lambda self: self.normalizers[0])

    def _load_demos(self, demos: TensorDictBase | None) -> TensorDictBase | None:
        """The demonstrations (given, ``cfg.demos`` or the cached expert set), checked against the env."""
        cfg = self.cfg
        if not (self.algo.reward == "gail" or cfg.bc != "none"):
            return None
        demos = demos if demos is not None else obtain_demos(cfg, self.overrides, self.progress, self.log)
        from mixture.data.demos import check_compatible, check_layout, demo_metadata
        meta = demo_metadata(demos)
        if meta is not None:
            check_compatible(meta, demos, self.env_cfg)
        check_layout(demos, self.env_cfg)  # also without metadata (a hand-built set or a clone)
        if cfg.own_fire_coef > 0 and (OWN_FIRE_GROUP, OWN_FIRE_LABEL) not in demos.keys(True):
            from mixture.data.demos import DatasetError
            raise DatasetError(
                f"own_fire_coef > 0 needs the label {(OWN_FIRE_GROUP, OWN_FIRE_LABEL)!r} in the "
                f"demonstrations, and demo set {cfg.demos or '(given)'} has none: leave out --demos (the "
                f"expert set is generated with it), or train with --own-fire-coef 0")
        return demos

    def _make_loss(self) -> MixTURELoss:
        """One seed's modules and loss, initialised from torch's global RNG (seeded by the caller)."""
        cfg, algo, env_cfg = self.cfg, self.algo, self.env_cfg
        policy = make_policy(env_cfg, cfg.width, cfg.comm, validate=False, comm_memory=cfg.comm_memory)
        critic = make_critic(env_cfg, cfg.width, validate=False)
        disc = None
        if algo.reward == "gail":
            disc = make_discriminator(env_cfg, cfg.discriminator, cfg.discriminator_width, validate=False)
        mim = None
        if cfg.mim_coef > 0 and cfg.comm != "none":
            mim = make_mim_decoder(env_cfg, cfg.width, "attention" if cfg.comm == "attention" else "mlp")
        return MixTURELoss(
            policy, critic, disc, mim,
            bc_coef=cfg.bc_coef if cfg.bc == "online" else 0.0, mim_coef=cfg.mim_coef, discriminator_coef=0.0,
            clip_epsilon=cfg.clip_epsilon, critic_coeff=cfg.critic_coef, entropy_coeff=cfg.entropy_coef,
            gamma=cfg.gamma, lmbda=cfg.lmbda, own_fire_coef=cfg.own_fire_coef,
        )

    def _build_losses(self) -> None:
        """Modules, losses, reward, normaliser and both optimisers. The trainer feeds env / dataset tensors it
        has validated once, so the modules skip their per-call input scans (the non-finite checks still
        stop a run that goes wrong). A group builds each seed's loss after ``torch.manual_seed(seed)`` (its
        solo run's initialisation), stacks them (``self.ensemble``) and gives each seed a generator holding
        the global RNG state its solo run has from there on (``self.rngs``)."""
        cfg = self.cfg
        members, rngs = [], []
        for s in self.seeds:
            torch.manual_seed(s)  # the modules' initialisation draws from it, in this order
            members.append(self._make_loss())
            rngs.append(torch.Generator())
            rngs[-1].set_state(torch.get_rng_state())  # where the solo run's global RNG stands now
        self.rngs = rngs if self.S > 1 else None  # a solo run keeps drawing from the global RNG
        self.ensemble = SeedEnsemble(members) if self.S > 1 else None
        self.loss = members[0] if self.S == 1 else self.ensemble.template
        self.policy, self.critic = self.loss.policy, self.loss.critic
        self.disc = self.loss.discriminator
        self.mim = self.loss.mim.decoder if self.loss.mim is not None else None
        self.bc_loss = BCLoss(self.policy, 1.0, own_fire=self.loss.own_fire)
        self.disc_loss = DiscriminatorLoss(self.disc) if self.disc is not None else None
        self.reward = GAILReward(self.disc, form=cfg.reward_form) if self.disc is not None else None
        normalize = cfg.normalize_reward and self.algo.ppo
        self.normalizers = [RewardNormalizer(self.env_cfg, cfg.gamma) if normalize else None
                            for _ in self.seeds]
        if self.S == 1:
            self.params = self.loss.policy_parameters()
            self.optim, self.disc_optim = self.loss.make_optimizers(cfg.lr, cfg.discriminator_lr,
                                                                    weight_decay=cfg.weight_decay)
            return
        # One Adam over the stacked tensors is S independent Adams (elementwise); the parameter order is a
        # solo run's, so each seed's slice of the state is its solo optimiser state.
        names = parameter_names(self.loss, self.loss.policy_parameters())
        self.params = self.ensemble.parameters(names)
        self.optim = make_adam(self.params, lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.disc_optim = None
        if self.disc is not None:
            disc_names = parameter_names(self.loss, self.loss.discriminator_parameters())
            self.disc_params = self.ensemble.parameters(disc_names)
            self.disc_optim = make_adam(self.disc_params, lr=cfg.discriminator_lr)

    def _build_data(self) -> None:
        """Each seed's generator, the demo transitions / segments and each seed's persistent samplers."""
        cfg = self.cfg
        self.gens = [torch.Generator().manual_seed(s) for s in self.seeds]
        self.disc_samplers, self.bc_samplers = [None] * self.S, [None] * self.S
        if self.demos is not None:
            from mixture.data.segments import split_segments
            self.demo_flat = self.demos.select(*self._disc_keys()) if self.disc is not None else None
            self.demo_segments = split_segments(self.demos, cfg.bc_segment_len or cfg.segment_len)
            if self.disc is not None:
                bs = min(cfg.discriminator_batch, self.demo_flat.shape[0])
                self.disc_samplers = [ReplaySampler(self.demo_flat, g, bs) for g in self.gens]
            mb = min(cfg.segments_per_minibatch, self.demo_segments.shape[0])
            self.bc_samplers = [ReplaySampler(self.demo_segments, g, mb) for g in self.gens]
        self.heldout_segments = self.probe_segments = None
        if cfg.bc_heldout_steps:
            if self.demos is None:
                raise InputError(f"bc_heldout_steps > 0 scores the policy's BC loss on held-out expert "
                                 f"demonstrations; algorithm {cfg.algo!r} with bc {cfg.bc!r} uses none")
            from mixture.data.segments import split_segments
            held = obtain_demos(cfg, self.overrides, self.progress, self.log, timesteps=cfg.bc_heldout_steps,
                                seed=HELDOUT_DEMO_SEED)
            self.heldout_segments = split_segments(held, cfg.bc_segment_len or cfg.segment_len)
            self.probe_segments = self.demo_segments[: self.heldout_segments.shape[0]]
        self._rollout_samplers: dict[str, list[ReplaySampler]] = {}  # made at the first update

    disc_sampler = property(lambda self: self.disc_samplers[0])
    bc_sampler = property(lambda self: self.bc_samplers[0])

    def _build_envs(self) -> None:
        """The collector over ``num_envs`` envs per seed (PPO methods) and the evaluation env, from
        ``env_cfg``. A group's ``S * num_envs`` envs are one env, block ``k`` seeded as seed ``k``'s."""
        cfg = self.cfg
        self.collector = None
        self.actor = self.policy if self.S == 1 else _GroupPolicy(self.ensemble, self.rngs)
        if self.algo.ppo:
            primer = self.policy.make_tensordict_primer()
            self.env = make_policy_env(self.env_cfg, cfg.num_envs * self.S,
                                       stream_seed(TRAIN_STREAMS, cfg.seed), [primer])
            if self.S > 1:
                self.env.base_env.set_block_seeds([stream_seed(TRAIN_STREAMS, s) for s in self.seeds])
            self.collector = Collector(self.env, self.actor, frames_per_batch=cfg.frames_per_batch * self.S,
                                       total_frames=-1, auto_register_policy_transforms=False)
        self.eval_env = self._eval_env(cfg.eval_episodes)

    def _eval_env(self, episodes: int):
        return make_policy_env(self.env_cfg, episodes * self.S, stream_seed(EVAL_STREAMS, self.cfg.seed, 0),
                               [self.policy.make_tensordict_primer()])

    # ------------------------------------------------------------------ helpers
    def _disc_keys(self) -> list:
        return list(self.disc.in_keys)

    @property
    def total_iterations(self) -> int:
        return self._total_iterations(self.cfg)

    def _total_iterations(self, c: TrainConfig) -> int:
        """The iterations of ``c``'s budget: ``frames`` (when set, for the env-frame methods) or
        ``iterations``."""
        if c.frames is not None and self.algo.ppo:
            return max(1, math.ceil(c.frames / c.frames_per_batch))
        return c.iterations

    def _call(self, fn, *args) -> TensorDictBase:
        """``fn(loss, *args_k)`` for every seed, stacked ``[S, ...]``: a solo run calls it on ``args[0]``
        (torch's global RNG), a group in one vmapped call over the stacked parameters (each seed's
        generator)."""
        if self.ensemble is None:
            return fn(self.loss, *(a[0] for a in args)).unsqueeze(0)
        return self.ensemble.vmap(fn, *args, generators=self.rngs)

    def _stack(self, parts: list) -> TensorDictBase:
        """One TensorDict per seed, stacked ``[S, ...]``."""
        return parts[0].unsqueeze(0) if self.S == 1 else torch.stack(parts)

    # A minibatch loop runs many small calls: a solo run's minibatch sources stay without the seed dimension
    # (``_sources``), are sliced with ``_mb`` and called with ``_call_mb``, so a step pays no extra indexing.
    def _sources(self, parts: list) -> TensorDictBase:
        return parts[0] if self.S == 1 else torch.stack(parts)

    def _mb(self, td: TensorDictBase, a: int, b: int) -> TensorDictBase:
        return td[a:b] if self.S == 1 else td[:, a:b]

    def _call_mb(self, fn, *args) -> TensorDictBase:
        """:meth:`_call` on :meth:`_mb` slices: ``[S]`` results."""
        if self.ensemble is None:
            return fn(self.loss, *args).unsqueeze(0)
        return self.ensemble.vmap(fn, *args, generators=self.rngs)

    def _rollout_pools(self, name: str, items: TensorDictBase, batch_size: int) -> list[ReplaySampler]:
        """Each seed's replay buffer of this update's rollout ``items`` (``[S, N, ...]``), refilled: a fresh
        permutation of seed ``k``'s items from its generator."""
        pools = self._rollout_samplers.get(name)
        if pools is None or pools[0].n != items.shape[1]:
            size = min(batch_size, items.shape[1])
            pools = [ReplaySampler(items[k], g, size) for k, g in enumerate(self.gens)]
            self._rollout_samplers[name] = pools
            return pools
        for k, pool in enumerate(pools):
            pool.fill(items[k])
        return pools

    def _check(self, out: TensorDictBase, where: str) -> None:
        """``out`` ``[S]``: refuse a non-finite ``loss_*`` (naming the seed in a group); one host sync."""
        keys = [key for key in out.keys() if key.startswith("loss_")]
        if not keys or bool(torch.isfinite(torch.stack([out.get(key) for key in keys])).all()):
            return
        bad = {k: [key for key in keys if not torch.isfinite(out.get(key)[k]).all()] for k in range(self.S)}
        bad = {k: v for k, v in bad.items() if v}
        if bad:
            raise self._nonfinite(", ".join(dict.fromkeys(key for v in bad.values() for key in v)), where,
                                  list(bad))

    def _nonfinite(self, what: str, where: str, ks: list[int] | None = None) -> NonFiniteLossError:
        """The error for a non-finite ``what`` in seeds ``ks`` (indices; every one is named)."""
        ks = ks or [0]
        seed = (f"seed{'s' if len(ks) > 1 else ''} {', '.join(str(self.seeds[k]) for k in ks)}: "
                if self.S > 1 else "")
        ck = self.out / "checkpoints" if self.S == 1 else self.out / "checkpoints" / "group.pt"
        return NonFiniteLossError(
            f"{seed}non-finite {what} at iteration {self.iteration + 1} ({where}); stopping. The last good "
            f"checkpoint is kept in {ck}, but --resume replays this iteration with the same configuration "
            f"(it cannot change lr): start again in another --out with a lower --lr (or "
            f"--discriminator-lr), or check the demos.")

    def _step(self, total: torch.Tensor, where: str = "policy update") -> torch.Tensor:
        """``total`` ``[S]``: backward, clip (each seed by its own norm), Adam step; a non-finite gradient
        norm stops the run before the step. Returns the norms ``[S]``."""
        self.optim.zero_grad(set_to_none=True)
        total.sum().backward()
        if self.ensemble is not None:
            norms = self.ensemble.clip_grad_norms(self.params, self.cfg.max_grad_norm)
        elif self.cfg.max_grad_norm is not None:
            norms = torch.nn.utils.clip_grad_norm_(self.params, self.cfg.max_grad_norm).reshape(1)
        else:  # no clipping (the original's medium / hard runs); the norm is still logged
            grads = [p.grad for p in self.params if p.grad is not None]
            norms = torch.nn.utils.get_total_norm(grads).reshape(1)
        self._require_finite(norms, where)
        self.optim.step()
        return norms.detach()

    def _require_finite(self, norms: torch.Tensor, where: str) -> None:
        """Stop on a non-finite gradient norm ``[S]``, naming every seed at fault (one host sync)."""
        finite = torch.isfinite(norms)
        if not bool(finite.all()):
            raise self._nonfinite("gradient norm", where, (~finite).nonzero().flatten().tolist())

    def _check_disc_grads(self) -> None:
        """A non-finite discriminator gradient stops the run before the discriminator's Adam step (per seed:
        one seed's gradient never decides for another's)."""
        params = [p for group in self.disc_optim.param_groups for p in group["params"]]
        if self.ensemble is not None:
            norms = self.ensemble.clip_grad_norms(params, None)
        else:
            norms = torch.nn.utils.get_total_norm([p.grad for p in params if p.grad is not None]).reshape(1)
        self._require_finite(norms, "discriminator")

    def _check_weights(self) -> None:
        """Refuse to go on (and to checkpoint) with a non-finite weight anywhere in the loss."""
        if self.ensemble is None:
            named = [(n, p.unsqueeze(0)) for n, p in self.loss.named_parameters()]
        else:
            named = [(n, v) for n, v in self.ensemble.tensors().items() if isinstance(v, torch.nn.Parameter)]
        bad = {k: [n for n, p in named if not torch.isfinite(p[k]).all()] for k in range(self.S)}
        bad = {k: v for k, v in bad.items() if v}
        if bad:
            names = list(dict.fromkeys(n for v in bad.values() for n in v))
            raise self._nonfinite(f"weights {', '.join(names[:3])}{' ...' if len(names) > 3 else ''}",
                                  "after the update", list(bad))

    @staticmethod
    def _accumulate(stats: dict, out: TensorDictBase, divisor: int = 1) -> None:
        """``stats[key] += mean(out[key]) / divisor`` per seed, in float64 (a solo run's Python floats); the
        per-seed scalars of all keys in one stacked op."""
        keys = list(out.keys())
        values = [out.get(key).detach() for key in keys]
        if all(v.dim() == 1 for v in values):  # [S] scalars: the usual case
            stacked = torch.stack(values).double() / divisor  # [K, S]
            for key, v in zip(keys, stacked.unbind(0)):
                stats[key] = stats[key] + v if key in stats else v
            return
        for key, v in zip(keys, values):
            v = v.reshape(v.shape[0], -1).mean(1).double() / divisor  # [S]
            stats[key] = stats[key] + v if key in stats else v

    # ------------------------------------------------------------------ updates
    @torch.no_grad()
    def _rewards(self, data: TensorDictBase) -> None:
        """``data`` ``[S, E, T]``: GAIL rewards with each seed's discriminator, then its normaliser."""
        if self.reward is not None:
            keys = self._disc_keys()
            out = self._call(lambda m, d: self.reward(d.select(*keys)).select(*self.reward.out_keys), data)
            for key in self.reward.out_keys:
                data.set(key, out.get(key))
        for k, norm in enumerate(self.normalizers):
            if norm is not None:
                part = norm(data[k].select(*norm.in_keys))
                for key in norm.out_keys:
                    data.get(key)[k] = part.get(key)

    def _update_discriminator(self, data: TensorDictBase) -> dict:
        c = self.cfg
        flat = data.select(*self._disc_keys()).reshape(self.S, -1)
        bs = c.discriminator_batch
        n = flat.shape[1] // bs
        stats: dict = {}
        # One gather for the whole update, then slices (as in ``_update_policy``; same samples, same order).
        pools = self._rollout_pools("discriminator", flat, bs)
        policy = self._sources([pool.sample(bs, n) for pool in pools])
        expert = self._sources([s.sample(bs, n) for s in self.disc_samplers])
        for i in range(n):
            pol, exp = self._mb(policy, i * bs, (i + 1) * bs), self._mb(expert, i * bs, (i + 1) * bs)
            out = self._call_mb(lambda m, a, b: self.disc_loss(a, b), pol, exp)
            self._check(out, "discriminator")
            self.disc_optim.zero_grad(set_to_none=True)
            out["loss_discriminator"].sum().backward()
            self._check_disc_grads()
            self.disc_optim.step()
            self._accumulate(stats, out.select(*(k for k in ("loss_discriminator", "d_expert", "d_policy")
                                                 if k in out.keys())), max(n, 1))
        zero = torch.zeros(self.S, dtype=torch.float64)
        return {k: stats.get(k, zero) for k in ("loss_discriminator", "d_expert", "d_policy")}

    def _update_policy(self, data: TensorDictBase) -> dict:
        c = self.cfg
        S, E, T = data.shape
        L, mb = c.segment_len, c.segments_per_minibatch
        stats: dict = {}
        count = 0
        warmup = self.iteration < c.critic_warmup_iterations
        for _ in range(c.ppo_epochs):
            with torch.no_grad():  # recomputed every epoch with the current critic
                data = self._call(lambda m, d: m.compute_advantage(d), data)
            segs = data.exclude("next").reshape(S, E, T // L, L).reshape(S, -1, L)
            n = segs.shape[1] // mb
            # One gather per epoch, then a slice (views) per minibatch: indexing the ~30-key segment and
            # ~40-key demo TensorDicts per minibatch cost ~1 ms of an 8-segment step. Same samples in the
            # same order as a buffer.sample() per minibatch (nothing else draws from a seed's generator
            # inside the loop).
            shuffled = self._sources([pool.sample(mb, n) for pool in self._rollout_pools("policy", segs, mb)])
            experts = None
            if c.bc == "online" and self.demos is not None:
                experts = self._sources([s.sample(mb, n) for s in self.bc_samplers])
            for i in range(n):
                batch = self._mb(shuffled, i * mb, (i + 1) * mb)
                if experts is None:
                    out = self._call_mb(lambda m, b: m(b, expert=None), batch)
                else:
                    expert = self._mb(experts, i * mb, (i + 1) * mb)
                    out = self._call_mb(lambda m, b, e: m(b, expert=e), batch, expert)
                self._check(out, "policy update")
                if warmup:  # only the critic learns: the policy's terms are logged, not stepped
                    total = out["loss_critic"]
                else:
                    total = sum(v for key, v in out.items() if key.startswith("loss_")
                                and key != "loss_discriminator")
                norms = self._step(total)
                count += 1
                self._accumulate(stats, out)
                stats["grad_norm"] = stats.get("grad_norm", 0.0) + norms.double()
        return {k: v / max(count, 1) for k, v in stats.items()}

    def _bc_epoch(self) -> dict:
        """One pass of offline BC over the demo segments (``bc-dc``, ``--bc offline`` pretraining); with
        ``own_fire_coef`` the own-cell fire term of the same forward is added (``bc_loss_own_fire``)."""
        mb = self.cfg.segments_per_minibatch
        n = max(1, self.demo_segments.shape[0] // mb)
        stats: dict = {}
        for _ in range(n):
            batch = self._sources([s.sample(mb) for s in self.bc_samplers])
            out = self._call_mb(lambda m, b: self.bc_loss(b), batch)
            self._check(out, "behaviour cloning")
            loss = out["loss_bc"]
            if "loss_own_fire" in out.keys():
                loss = loss + out["loss_own_fire"]
            self._step(loss, "behaviour cloning")
            self._accumulate(stats, out, n)
        return {k if k == "loss_bc" else f"bc_{k}": v for k, v in stats.items()}

    # ------------------------------------------------------------------ evaluation / checkpoints
    def evaluate(self, episodes: int | None = None) -> dict:
        """Evaluate the current policy (a solo run's result dict; :meth:`evaluate_seeds` for a group)."""
        return self.evaluate_seeds(episodes)[0]

    @torch.no_grad()
    def evaluate_seeds(self, episodes: int | None = None) -> list[dict]:
        """Each seed's evaluation: ``episodes`` first episodes of envs seeded ``stream_seed(EVAL_STREAMS,
        seed, iteration)`` under actions sampled from ``seed + 31 * iteration`` (a group runs all seeds'
        episodes as one env, block ``k`` seed ``k``'s)."""
        t0 = time.perf_counter()
        env = self.eval_env
        episodes = self.cfg.eval_episodes if episodes is None else episodes
        if episodes != self.cfg.eval_episodes:
            env = self._eval_env(episodes)
        it = self.iteration
        if self.S == 1:
            env.base_env.set_seed(stream_seed(EVAL_STREAMS, self.cfg.seed, it))
            rng = torch.get_rng_state()  # evaluation must not change the training stream
            torch.manual_seed(self.cfg.seed + 31 * it)
            results = [evaluate(self.policy, env, greedy=self.cfg.greedy_eval)]
            torch.set_rng_state(rng)
        else:
            env.base_env.set_block_seeds([stream_seed(EVAL_STREAMS, s, it) for s in self.seeds])
            gens = [torch.Generator().manual_seed(s + 31 * it) for s in self.seeds]
            actor = _GroupPolicy(self.ensemble, gens)
            mode = ExplorationType.DETERMINISTIC if self.cfg.greedy_eval else ExplorationType.RANDOM
            with set_exploration_type(mode):
                length, won = first_episodes(env, actor)
            results = [episode_stats(length[k * episodes : (k + 1) * episodes],
                                     won[k * episodes : (k + 1) * episodes]) for k in range(self.S)]
        if self.heldout_segments is not None:
            for r, probe in zip(results, self._bc_probe()):
                r.update(probe)
        self.timings["evaluate"] += time.perf_counter() - t0
        return results

    @torch.no_grad()
    def _bc_probe(self) -> list[dict]:
        """Each seed's ``loss_bc`` (the online BC term: per group the agent-mean NLL of the expert's actions
        over real steps, summed over groups; segments from a zero state) on the held-out expert segments
        (``bc_heldout_loss``) and on as many of the training segments (``bc_train_loss``); a list of ``S``
        dicts. Draws nothing from the training streams (their states are restored)."""
        from mixture.data.segments import MASK_KEY

        rng = torch.get_rng_state()
        states = None if self.rngs is None else [g.get_state() for g in self.rngs]
        out = {}
        probes = (("bc_train_loss", self.probe_segments), ("bc_heldout_loss", self.heldout_segments))
        for name, segs in probes:
            total, weight = torch.zeros(self.S), 0
            for i in range(0, segs.shape[0], PROBE_CHUNK):
                part = segs[i : i + PROBE_CHUNK]
                w = int(part.get(MASK_KEY).sum())
                res = self._call_mb(lambda m, b: self.bc_loss(b), self._sources([part] * self.S))
                total += res["loss_bc"].reshape(self.S) * w
                weight += w
            out[name] = total / max(weight, 1)
        torch.set_rng_state(rng)
        for g, st in zip(self.rngs or [], states or []):
            g.set_state(st)
        return [{k: float(v[j]) for k, v in out.items()} for j in range(self.S)]

    def member_state_dict(self, k: int) -> dict:
        """Seed ``k``'s checkpoint, in a solo run's format (``mixture eval`` reads it; a solo run's also
        holds the env and collector state, a group's are in the group checkpoint)."""
        solo = self.S == 1
        state = {
            "iteration": self.iteration, "frames": self.frames, "train_time": self.train_time,
            "best": self.bests[k], "last_eval": self.last_evals[k], "timings": dict(self.timings),
            "config": self.cfgs[k].to_json(),
            "loss": self.loss.state_dict() if solo else self.ensemble.member_state_dict(k),
            "optim": self.optim.state_dict() if solo else slice_optimizer_state(self.optim.state_dict(), k),
            "torch_rng": torch.get_rng_state() if solo else self.rngs[k].get_state(),
            "gen": self.gens[k].get_state(),
            "bc_pretrain": {"epochs": self.pretrain_epochs_done,
                            "stats": {name: float(v[k]) for name, v in self.pretrain_stats.items()},
                            "eval": None if self.pretrain_evals is None else self.pretrain_evals[k]},
        }
        if self.normalizers[k] is not None:
            state["normalizer"] = self.normalizers[k].state_dict()
        if self.disc_optim is not None:
            d = self.disc_optim.state_dict()
            state["disc_optim"] = d if solo else slice_optimizer_state(d, k)
        if self.demos is not None:
            state["samplers"] = {"bc": self.bc_samplers[k].state_dict()}
            if self.disc_samplers[k] is not None:
                state["samplers"]["disc"] = self.disc_samplers[k].state_dict()
        if not solo:
            state["group"] = {"dir": str(self.out), "seeds": list(self.seeds)}
        elif self.collector is not None:
            state["env"] = self.env.base_env.get_env_state()
            state["carrier"] = self.collector._carrier.clone()  # current obs, hidden states, is_init
        return state

    def state_dict(self) -> dict:
        """The run's checkpoint: a solo run's (:meth:`member_state_dict`), or a group's: every seed's plus
        the shared env and collector state."""
        if self.S == 1:
            return self.member_state_dict(0)
        state = {"seeds": list(self.seeds), "members": [self.member_state_dict(k) for k in range(self.S)]}
        if self.collector is not None:
            state["env"] = self.env.base_env.get_env_state()
            state["carrier"] = self.collector._carrier.clone()
        return state

    def _check_config(self, saved_json: str, k: int, iteration: int) -> None:
        """Refuse to resume a checkpoint (at ``iteration``) of another configuration. The run directory
        (``out``), the torch threads (``threads``: a machine's resource, e.g. a run moved to a bigger
        machine, at most float rounding apart) and the budget (``iterations`` / ``frames``: a finished run
        is extended, an unfinished one lengthened or shortened, but not to end before ``iteration``) may
        change."""
        saved = TrainConfig.from_json(saved_json)
        cfg = self.cfgs[k]
        if saved != cfg:
            diff = [f.name for f in saved.__dataclass_fields__.values()
                    if getattr(saved, f.name) != getattr(cfg, f.name) and f.name not in RESUME_MAY_CHANGE]
            if diff:
                raise InputError(f"--resume: the checkpoint was written with a different config ({diff})")
            before, after = self._total_iterations(saved), self._total_iterations(cfg)
            if after < iteration:
                raise InputError(f"--resume: the checkpoint is at iteration {iteration}, past the budget of "
                                 f"{after} iterations asked for (--iterations / --frames); ask for at least "
                                 f"{iteration}")
            if k == 0 and after != before:
                self.log(f"resuming with a budget of {after} iterations; the checkpoint was written for "
                         f"{before} (at iteration {iteration})")
            if saved.threads != cfg.threads and k == 0:
                self.log(f"resuming with {cfg.threads} torch thread(s); the checkpoint was written with "
                         f"{saved.threads}")

    def load_state_dict(self, state: dict) -> None:
        if self.S == 1 and "group" in state:
            g = state["group"]
            raise InputError(f"this run was trained as seed of the group {g['dir']} (seeds {g['seeds']}); "
                             f"resume the group: mixture train --seeds {' '.join(map(str, g['seeds']))} "
                             f"--out {g['dir']} --resume")
        members = [state] if self.S == 1 else state["members"]
        if self.S > 1 and list(state["seeds"]) != self.seeds:
            raise InputError(f"--resume: the group checkpoint holds seeds {state['seeds']}, not {self.seeds}")
        for k, m in enumerate(members):
            self._check_config(m["config"], k, m["iteration"])
        first = members[0]
        self.iteration, self.frames = first["iteration"], first["frames"]
        self.train_time, self.timings = first["train_time"], first["timings"]
        self.bests = [m["best"] for m in members]
        pre = [m.get("bc_pretrain", {"epochs": 0, "stats": {}}) for m in members]  # older checkpoints: none
        self.pretrain_epochs_done = pre[0]["epochs"]
        self.pretrain_stats = {name: torch.tensor([p["stats"][name] for p in pre], dtype=torch.float64)
                               for name in pre[0]["stats"]}
        evals = [p.get("eval") for p in pre]
        self.pretrain_evals = evals if all(e is not None for e in evals) else None
        self.last_evals = [m["last_eval"] for m in members]
        if self.S == 1:
            self.loss.load_state_dict(first["loss"])
            self.optim.load_state_dict(first["optim"])
            if self.disc_optim is not None:
                self.disc_optim.load_state_dict(first["disc_optim"])
        else:
            for k, m in enumerate(members):
                self.ensemble.load_member_state_dict(k, m["loss"])
                self.rngs[k].set_state(m["torch_rng"])
            self.optim.load_state_dict(stack_optimizer_states([m["optim"] for m in members]))
            if self.disc_optim is not None:
                self.disc_optim.load_state_dict(stack_optimizer_states([m["disc_optim"] for m in members]))
        for k, m in enumerate(members):
            if self.normalizers[k] is not None:
                self.normalizers[k].load_state_dict(m["normalizer"])
            if self.demos is not None:
                if self.disc_samplers[k] is not None:
                    self.disc_samplers[k].load_state_dict(m["samplers"]["disc"])
                self.bc_samplers[k].load_state_dict(m["samplers"]["bc"])
            self.gens[k].set_state(m["gen"])
        if self.collector is not None:
            self.env.base_env.set_env_state(state["env"])
            self.collector._carrier.update(state["carrier"])
        if self.S == 1:
            torch.set_rng_state(first["torch_rng"])

    @property
    def checkpoint_path(self) -> Path:
        """What ``--resume`` reads: ``checkpoints/last.pt`` (solo) or ``checkpoints/group.pt`` (a group)."""
        return self.out / "checkpoints" / ("last.pt" if self.S == 1 else "group.pt")

    def save_checkpoint(self, best=False) -> None:
        """``last.pt`` (and ``best.pt`` where ``best``: a bool, or one per seed) of every seed. What
        ``--resume`` reads is written last (a solo run's ``last.pt`` after its ``best.pt``, a group's
        ``group.pt`` after every member's files), so a run killed while saving resumes from the previous
        checkpoint and redoes the iteration, its ``best.pt`` included."""
        bests = [best] * self.S if isinstance(best, bool) else list(best)
        if self.S == 1:
            state = self.state_dict()
            if bests[0]:
                atomic_save(state, self.out / "checkpoints" / "best.pt")
            atomic_save(state, self.checkpoint_path)
            return
        for k, d in enumerate(self.dirs):
            member = self.member_state_dict(k)
            atomic_save(member, d / "checkpoints" / "last.pt")
            if bests[k]:
                atomic_save(member, d / "checkpoints" / "best.pt")
        atomic_save(self.state_dict(), self.checkpoint_path)

    def resume(self) -> bool:
        """Continue from the last checkpoint if present; returns whether it did."""
        path = self.checkpoint_path
        if not path.exists():
            return False
        self.load_state_dict(load_checkpoint(path))
        for m in self.metrics_logs:
            m.truncate(self.iteration)
        self.log(f"resumed from {path} at iteration {self.iteration} ({self.frames} frames"
                 f"{' per seed' if self.S > 1 else ''})")
        return True

    # ------------------------------------------------------------------ main loop
    def train_iteration(self) -> list[dict]:
        """One iteration for every seed; returns each seed's metrics row (a solo run's: a list of one)."""
        rows: dict = {}
        t0 = time.perf_counter()
        if not self.algo.ppo:
            rows.update(self._bc_epoch())
            self._check_weights()
            self.train_time += time.perf_counter() - t0
            self.timings["policy"] += time.perf_counter() - t0
            return self._rows(rows)
        if self.iteration == 0 and self.cfg.bc_pretrain_epochs:  # offline BC; with bc online too, if asked
            while self.pretrain_epochs_done < self.cfg.bc_pretrain_epochs:
                self.pretrain_stats = self._bc_epoch()
                self._check_weights()
                self.pretrain_epochs_done += 1
                elapsed = time.perf_counter() - t0  # counted before the save, so a resumed run keeps it
                self.train_time += elapsed
                self.timings["policy"] += elapsed
                self.save_checkpoint()  # long pretraining (50 epochs in fig9) resumes from its last epoch
                t0 = time.perf_counter()
            # its loss_bc as pretrain_loss_bc: the online term's loss_bc of this iteration would overwrite it
            rows.update({"pretrain_loss_bc" if name == "loss_bc" else name: v
                         for name, v in self.pretrain_stats.items()})
            if self.pretrain_evals is None:  # what pretraining alone gives, on iteration 0's episodes
                self.pretrain_evals = self.evaluate_seeds()
                t0 = time.perf_counter()
            for key in PRETRAIN_EVAL_KEYS:
                rows[f"pretrain_{key}"] = [ev[key] for ev in self.pretrain_evals]
        data = self.collector.rollout()
        data = data.reshape(self.S, -1, *data.shape[1:])  # [S, E, T]
        t1 = time.perf_counter()
        self._rewards(data)
        for g in self.env_cfg.groups:
            rows[f"reward_{g}"] = torch.stack([data["next", g, "reward"][k].mean() for k in range(self.S)])
        if self.disc is not None:
            rows.update(self._update_discriminator(data))
        t2 = time.perf_counter()
        rows.update(self._update_policy(data))
        self._check_weights()
        t3 = time.perf_counter()
        self.frames += data[0].numel()
        self.timings["collect"] += t1 - t0
        self.timings["discriminator"] += t2 - t1
        self.timings["policy"] += t3 - t2
        self.train_time += t3 - t0
        return self._rows(rows)

    def _rows(self, stats: dict) -> list[dict]:
        return [{key: float(v[k]) for key, v in stats.items()} for k in range(self.S)]

    def run(self, resume: bool = False) -> dict:
        """Train to the end of the budget (continuing a killed run with ``resume=True``); returns the
        summary also written to ``summary.json`` (a group's: ``out/summary.json``)."""
        check_out_dir(self.out, self.seeds if self.S > 1 else None, resume=True, same_seeds=False)  # kinds
        for d in self.dirs:
            d.mkdir(parents=True, exist_ok=True)
        resumed = resume and self.resume()  # refuses another config before config.json is touched
        for c, d in zip(self.cfgs, self.dirs):
            atomic_write_text(c.to_json(), d / "config.json")
        if not resumed:
            for m in self.metrics_logs:  # a fresh start: an earlier run's rows go, iteration 0's too
                m.truncate(-1)
            self.last_evals = self.evaluate_seeds()
            self.bests = [ev["episode_len_mean"] for ev in self.last_evals]
            for m, ev in zip(self.metrics_logs, self.last_evals):
                m.write({"iteration": 0, "frames": 0, **ev})
            self.save_checkpoint(best=True)
        total = self.total_iterations
        bar = None
        if self.progress:
            from tqdm import tqdm
            seeds = f" seeds {','.join(map(str, self.seeds))}" if self.S > 1 else ""
            bar = tqdm(total=total, initial=self.iteration, desc=f"{self.cfg.algo} {self.cfg.env}{seeds}",
                       unit="it", dynamic_ncols=True)
        try:
            while self.iteration < total:
                rows = self.train_iteration()
                self.iteration += 1
                evaluated = self.iteration % self.cfg.eval_every == 0 or self.iteration == total
                if evaluated:
                    self.last_evals = self.evaluate_seeds()
                is_best = [evaluated and ev["episode_len_mean"] < b
                           for ev, b in zip(self.last_evals, self.bests)]
                for k, row in enumerate(rows):
                    row.update(iteration=self.iteration, frames=self.frames,
                               env_steps_per_s=self.frames / max(self.train_time, 1e-9))
                    if evaluated:
                        row.update(self.last_evals[k])
                    if is_best[k]:
                        self.bests[k] = self.last_evals[k]["episode_len_mean"]
                    self.metrics_logs[k].write(row)
                if any(is_best) or self.iteration % self.cfg.checkpoint_every == 0 or self.iteration == total:
                    self.save_checkpoint(best=is_best)
                if bar is not None:
                    bar.update(1)
                    lens = [ev.get("episode_len_mean", float("nan")) for ev in self.last_evals]
                    wins = [ev.get("success_rate", float("nan")) for ev in self.last_evals]
                    bar.set_postfix(fps=f"{self.S * self.frames / max(self.train_time, 1e-9):.0f}",
                                    ep_len=f"{iqm(lens):.2f}", win=f"{iqm(wins):.2f}")
        finally:
            if bar is not None:
                bar.close()
            for m in self.metrics_logs:
                m.close()
        return self.write_summary()

    def _summary(self, k: int) -> dict:
        from mixture.data import episode_lengths

        ev, cfg = self.last_evals[k], self.cfgs[k]
        summary = {
            "env": cfg.env, "algo": cfg.algo, "seed": cfg.seed,
            "iterations": self.iteration, "frames": self.frames,
            "episode_len_mean": ev.get("episode_len_mean"),
            "episode_len_std": ev.get("episode_len_std"),
            "success_rate": ev.get("success_rate"),
            "best_episode_len_mean": self.bests[k],
            "env_steps_per_s": self.frames / self.train_time if self.train_time and self.frames else None,
            "train_time_s": self.train_time, "timings_s": self.timings,
        }
        if self.demos is not None:
            summary["expert_episode_len_mean"] = float(episode_lengths(self.demos).float().mean())
        for key in ("bc_train_loss", "bc_heldout_loss"):
            if key in ev:
                summary[key] = ev[key]
        if self.pretrain_evals is not None:
            for key in PRETRAIN_EVAL_KEYS:
                summary[f"pretrain_{key}"] = self.pretrain_evals[k][key]
        return summary

    def write_summary(self) -> dict:
        """Each seed's ``summary.json``; a group's ``out/summary.json`` adds, across seeds, the IQM and the
        95 % bootstrap CI of the final ``episode_len_mean`` and ``success_rate`` (``<key>_iqm``,
        ``<key>_ci95``) and the aggregate ``env_steps_per_s`` (all seeds' frames over the wall time)."""
        import json

        runs = [self._summary(k) for k in range(self.S)]
        for summary, d in zip(runs, self.dirs):
            atomic_write_text(json.dumps(summary, indent=2), d / "summary.json")
        if self.S == 1:
            return runs[0]
        group = {"env": self.cfg.env, "algo": self.cfg.algo, "seeds": list(self.seeds),
                 "iterations": self.iteration, "frames": self.frames * self.S,
                 "env_steps_per_s": self.frames * self.S / self.train_time if self.train_time else None,
                 "train_time_s": self.train_time, "timings_s": self.timings}
        for key in ("episode_len_mean", "success_rate"):
            values = [r[key] for r in runs]
            lo, _, hi = bootstrap_iqm([[v] for v in values])
            group[f"{key}_iqm"] = iqm(values)
            group[f"{key}_ci95"] = [float(lo[0]), float(hi[0])]
            group[key] = values
        if "expert_episode_len_mean" in runs[0]:
            group["expert_episode_len_mean"] = runs[0]["expert_episode_len_mean"]
        group["runs"] = {str(s): str(d) for s, d in zip(self.seeds, self.dirs)}
        atomic_write_text(json.dumps(group, indent=2), self.out / "summary.json")
        return group


def load_run(run_dir: str | os.PathLike, which: str = "best"):
    """``(config, policy, checkpoint)`` of a run directory: the policy rebuilt from ``config.json`` with
    the weights of ``checkpoints/<which>.pt`` (no demos needed)."""
    run_dir = Path(run_dir)
    cfg_path = run_dir / "config.json"
    if not cfg_path.exists():
        raise FileNotFoundError(f"{run_dir} is not a run directory (no config.json)")
    cfg = TrainConfig.from_json(cfg_path.read_text())
    state = load_checkpoint(run_dir / "checkpoints" / f"{which}.pt")
    env_cfg = resolve(cfg.env, **env_overrides(cfg))
    policy = make_policy(env_cfg, cfg.width, cfg.comm, comm_memory=cfg.comm_memory)
    prefix = "policy."
    policy.load_state_dict({k[len(prefix):]: v for k, v in state["loss"].items() if k.startswith(prefix)})
    return cfg, policy, state
