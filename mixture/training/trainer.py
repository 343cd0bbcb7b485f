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
Everything random draws from torch's global RNG (seeded) or the trainer's own generator, and both are in
the checkpoint together with the env's state and the collector's carrier, so a resumed run continues
exactly where the killed one stopped.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector

from mixture.algorithms import get_algorithm
from mixture.envs.presets import PAPER_COMM_SIZE, resolve
from mixture.errors import InputError
from mixture.modules import (
    GAILReward,
    RewardNormalizer,
    make_critic,
    make_discriminator,
    make_mim_decoder,
    make_policy,
)
from mixture.objectives import BCLoss, DiscriminatorLoss, MixTURELoss
from mixture.training.checkpoint import atomic_save, atomic_write_text, load_checkpoint
from mixture.training.config import TrainConfig, fill_defaults
from mixture.training.evaluation import evaluate, make_policy_env
from mixture.training.metrics import MetricsLog

EVAL_SEED_OFFSET = 1_000_003


class NonFiniteLossError(RuntimeError):
    """A loss, a gradient or a weight became NaN / inf; the run stops and keeps its last good checkpoint."""


class IndexSampler:
    """Indices without replacement from a shuffled pool, reshuffled when exhausted; the pointer persists
    across iterations (the original's expert sampling, docs/original.md#discriminator-training).

    A draw of ``k <= n`` indices never repeats one (when fewer than ``k`` remain in the pool, the pool is
    reshuffled first, as the original). A draw of ``k > n`` (a dataset smaller than one batch) is
    ``k // n`` whole fresh permutations followed by a ``k % n`` draw from the pool: every index appears
    ``k // n`` or ``k // n + 1`` times.
    """

    def __init__(self, n: int, generator: torch.Generator):
        if n < 1:
            raise InputError(f"IndexSampler needs a non-empty pool; got n={n}")
        self.n, self.gen = n, generator
        self.perm = torch.randperm(n, generator=generator)
        self.pos = 0

    def next(self, k: int) -> torch.Tensor:
        if k > self.n:
            passes = [torch.randperm(self.n, generator=self.gen) for _ in range(k // self.n)]
            return torch.cat([*passes, self.next(k % self.n)])
        if self.pos + k > self.n:
            self.perm = torch.randperm(self.n, generator=self.gen)
            self.pos = 0
        out = self.perm[self.pos : self.pos + k]
        self.pos += k
        return out

    def next_many(self, k: int, n: int) -> torch.Tensor:
        """``n`` successive :meth:`next` draws of ``k`` concatenated, ``[n * k]`` (one gather per update)."""
        return torch.cat([self.next(k) for _ in range(n)]) if n else torch.zeros(0, dtype=torch.long)

    def state_dict(self) -> dict:
        return {"perm": self.perm.clone(), "pos": self.pos}

    def load_state_dict(self, state: dict) -> None:
        self.perm, self.pos = state["perm"].clone(), int(state["pos"])


def env_overrides(cfg: TrainConfig) -> dict:
    """The env overrides of a run: the config's plus the 26-message channel for heuristic-comm methods
    (with the null message on the human-study presets, as the original user-study runs)."""
    over = dict(cfg.env_overrides)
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


def obtain_demos(cfg: TrainConfig, overrides: dict, progress: bool = False, log=print) -> TensorDictBase:
    """Load ``cfg.demos`` (validated against the env), or generate the expert dataset for the preset and
    cache it (atomically) under ``$MIXTURE_CACHE/demos``."""
    from mixture.data import DatasetError, generate_demos, load_demos, save_demos

    env_cfg = resolve(cfg.env, **overrides)
    if cfg.demos:
        return load_demos(cfg.demos, env_cfg)
    comm = overrides.get("comm_size")
    base = {k: v for k, v in overrides.items() if k not in ("comm_size", "null_message")}
    tag = "_".join(f"{k}{v}" for k, v in sorted(base.items()))
    name = f"{cfg.env}{'_' + tag if tag else ''}_t{cfg.demo_timesteps}_s0"
    if comm:
        name += f"_comm{comm}{'null' if overrides.get('null_message') else ''}"
    path = demo_cache_dir() / name
    stale = False
    if path.exists():
        try:
            return load_demos(path, env_cfg)
        except DatasetError as err:  # written by another mixture version, or damaged: regenerate it
            log(f"cached demonstrations at {path} are unusable ({err}); regenerating")
            stale = True
    log(f"generating {cfg.demo_timesteps} expert demonstration steps for {cfg.env} -> {path}")
    td = generate_demos(cfg.env, cfg.demo_timesteps, seed=0, comm_size=comm,
                        null_message=bool(overrides.get("null_message")), progress=progress, **base)
    try:
        save_demos(td, path, overwrite=stale)
    except FileExistsError:  # another run cached it meanwhile
        pass
    return load_demos(path, env_cfg)


class Trainer:
    """Train one algorithm on one preset; see the module docstring.

    Args:
        cfg: a :class:`TrainConfig` (``None`` fields are filled from the per-difficulty defaults).
        out: the run directory (``config.json``, ``metrics.csv``, ``checkpoints/``, ``summary.json``).
        demos: a demonstration TensorDict (default: ``cfg.demos`` or the cached expert dataset).
        log: a ``print``-like callable for messages (demo generation, resume).
        progress: show a tqdm progress bar (frames/s, latest evaluation).
    """

    def __init__(self, cfg: TrainConfig, out: str | os.PathLike, *, demos: TensorDictBase | None = None,
                 log=print, progress: bool = False):
        self.cfg = cfg = with_demo_env(fill_defaults(cfg))
        self.out = Path(out)
        self.log = log
        self.progress = progress
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)  # the modules' initialisation below draws from it, in this order
        self.algo = get_algorithm(cfg.algo)
        self.overrides = env_overrides(cfg)
        self.env_cfg = resolve(cfg.env, **self.overrides)  # resolved once; every env below is built from it
        self.demos = self._load_demos(demos)
        self._build_losses()
        self._build_data()
        self._build_envs()
        self.iteration = 0
        self.frames = 0
        self.train_time = 0.0
        self.best = math.inf
        self.last_eval: dict = {}
        self.timings = {"collect": 0.0, "discriminator": 0.0, "policy": 0.0, "evaluate": 0.0}
        self.metrics = MetricsLog(self.out / "metrics.csv", backend=cfg.logger, config=cfg,
                                  exp_name=f"{cfg.algo}_{cfg.env}_s{cfg.seed}")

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
        return demos

    def _build_losses(self) -> None:
        """Modules, losses, reward, normaliser and both optimisers. The trainer feeds env / dataset tensors it
        has validated once, so the modules skip their per-call input scans (the non-finite checks still
        stop a run that goes wrong)."""
        cfg, algo, env_cfg = self.cfg, self.algo, self.env_cfg
        self.policy = make_policy(env_cfg, cfg.width, cfg.comm, validate=False)
        self.critic = make_critic(env_cfg, cfg.width, validate=False)
        self.disc = None
        if algo.reward == "gail":
            self.disc = make_discriminator(env_cfg, cfg.discriminator, cfg.discriminator_width,
                                           validate=False)
        self.mim = None
        if cfg.mim_coef > 0 and cfg.comm != "none":
            self.mim = make_mim_decoder(env_cfg, cfg.width, "attention" if cfg.comm == "attention" else "mlp")
        self.loss = MixTURELoss(
            self.policy, self.critic, self.disc, self.mim,
            bc_coef=cfg.bc_coef if cfg.bc == "online" else 0.0, mim_coef=cfg.mim_coef, discriminator_coef=0.0,
            clip_epsilon=cfg.clip_epsilon, critic_coeff=cfg.critic_coef, entropy_coeff=cfg.entropy_coef,
            gamma=cfg.gamma, lmbda=cfg.lmbda,
        )
        self.bc_loss = BCLoss(self.policy, 1.0)
        self.disc_loss = DiscriminatorLoss(self.disc) if self.disc is not None else None
        self.reward = GAILReward(self.disc, form=cfg.reward_form) if self.disc is not None else None
        self.normalizer = RewardNormalizer(env_cfg, cfg.gamma) if cfg.normalize_reward and algo.ppo else None
        self.params = self.loss.policy_parameters()
        self.optim, self.disc_optim = self.loss.make_optimizers(cfg.lr, cfg.discriminator_lr,
                                                                weight_decay=cfg.weight_decay)

    def _build_data(self) -> None:
        """The trainer's generator, the demo transitions / segments and their persistent samplers."""
        cfg = self.cfg
        self.gen = torch.Generator().manual_seed(cfg.seed)
        if self.demos is not None:
            from mixture.data.segments import split_segments
            self.demo_flat = self.demos.select(*self._disc_keys()) if self.disc is not None else None
            self.demo_segments = split_segments(self.demos, cfg.segment_len)
            self.disc_sampler = IndexSampler(self.demos.shape[0], self.gen)
            self.bc_sampler = IndexSampler(self.demo_segments.shape[0], self.gen)

    def _build_envs(self) -> None:
        """The collector over ``num_envs`` envs (PPO methods) and the evaluation env, from ``env_cfg``."""
        cfg = self.cfg
        self.collector = None
        if self.algo.ppo:
            primer = self.policy.make_tensordict_primer()
            self.env = make_policy_env(self.env_cfg, cfg.num_envs, cfg.seed, [primer])
            self.collector = Collector(self.env, self.policy, frames_per_batch=cfg.frames_per_batch,
                                       total_frames=-1, auto_register_policy_transforms=False)
        self.eval_env = self._eval_env(cfg.eval_episodes)

    def _eval_env(self, episodes: int):
        return make_policy_env(self.env_cfg, episodes, self.cfg.seed + EVAL_SEED_OFFSET,
                               [self.policy.make_tensordict_primer()])

    # ------------------------------------------------------------------ helpers
    def _disc_keys(self) -> list:
        return list(self.disc.in_keys)

    @property
    def total_iterations(self) -> int:
        c = self.cfg
        if c.frames is not None and self.algo.ppo:
            return max(1, math.ceil(c.frames / c.frames_per_batch))
        return c.iterations

    def _check(self, out: TensorDictBase, where: str) -> None:
        bad = [k for k, v in out.items() if k.startswith("loss_") and not torch.isfinite(v).all()]
        if bad:
            raise self._nonfinite(", ".join(bad), where)

    def _nonfinite(self, what: str, where: str) -> NonFiniteLossError:
        return NonFiniteLossError(
            f"non-finite {what} at iteration {self.iteration + 1} ({where}); stopping. The last good "
            f"checkpoint is kept in {self.out / 'checkpoints'} (lower --lr, or check the demos).")

    def _step(self, total: torch.Tensor, where: str = "policy update") -> float:
        """Backward, clip, Adam step; a non-finite gradient norm stops the run before the step."""
        self.optim.zero_grad(set_to_none=True)
        total.backward()
        if self.cfg.max_grad_norm is not None:
            norm = float(torch.nn.utils.clip_grad_norm_(self.params, self.cfg.max_grad_norm))
        else:  # no clipping (the original's medium / hard runs); the norm is still logged
            norm = float(torch.nn.utils.get_total_norm([p.grad for p in self.params if p.grad is not None]))
        if not math.isfinite(norm):
            raise self._nonfinite("gradient norm", where)
        self.optim.step()
        return norm

    def _check_weights(self) -> None:
        """Refuse to go on (and to checkpoint) with a non-finite weight anywhere in the loss."""
        bad = [n for n, p in self.loss.named_parameters() if not torch.isfinite(p).all()]
        if bad:
            raise self._nonfinite(f"weights {', '.join(bad[:3])}{' ...' if len(bad) > 3 else ''}",
                                  "after the update")

    # ------------------------------------------------------------------ updates
    @torch.no_grad()
    def _rewards(self, data: TensorDictBase) -> None:
        if self.reward is not None:
            self.reward(data)
        if self.normalizer is not None:
            self.normalizer(data)

    def _update_discriminator(self, data: TensorDictBase) -> dict:
        c = self.cfg
        flat = data.select(*self._disc_keys()).reshape(-1)
        bs = c.discriminator_batch
        n = flat.shape[0] // bs
        perm = torch.randperm(flat.shape[0], generator=self.gen)
        stats = {"loss_discriminator": 0.0, "d_expert": 0.0, "d_policy": 0.0}
        # One gather for the whole update, then slices (as in ``_update_policy``; same samples, same order).
        policy = flat[perm[: n * bs]]
        expert = self.demo_flat[self.disc_sampler.next_many(bs, n)]
        for k in range(n):
            pol, exp = policy[k * bs : (k + 1) * bs], expert[k * bs : (k + 1) * bs]
            out = self.disc_loss(pol, exp)
            self._check(out, "discriminator")
            self.disc_optim.zero_grad(set_to_none=True)
            out["loss_discriminator"].backward()
            self.disc_optim.step()
            for key in stats:
                if key in out.keys():
                    stats[key] += float(out[key].detach().mean()) / max(n, 1)
        return stats

    def _update_policy(self, data: TensorDictBase) -> dict:
        c = self.cfg
        E, T = data.shape
        L, mb = c.segment_len, c.segments_per_minibatch
        stats: dict[str, float] = {}
        count = 0
        for _ in range(c.ppo_epochs):
            with torch.no_grad():
                self.loss.compute_advantage(data)  # recomputed every epoch with the current critic
            segs = data.exclude("next").reshape(E, T // L, L).reshape(-1, L)
            perm = torch.randperm(segs.shape[0], generator=self.gen)
            n = segs.shape[0] // mb
            # One gather per epoch, then a slice (views) per minibatch: indexing the ~30-key segment and
            # ~40-key demo TensorDicts per minibatch cost ~1 ms of an 8-segment step. Same samples in the
            # same order (nothing else draws from ``self.gen`` inside the loop).
            shuffled = segs[perm[: n * mb]]
            experts = None
            if c.bc == "online" and self.demos is not None:
                experts = self.demo_segments[self.bc_sampler.next_many(mb, n)]
            for k in range(n):
                batch = shuffled[k * mb : (k + 1) * mb]
                expert = None if experts is None else experts[k * mb : (k + 1) * mb]
                out = self.loss(batch, expert=expert)
                self._check(out, "policy update")
                total = sum(v for key, v in out.items() if key.startswith("loss_")
                            and key != "loss_discriminator")
                norm = self._step(total)
                count += 1
                for key, v in out.items():
                    stats[key] = stats.get(key, 0.0) + float(v.detach().mean())
                stats["grad_norm"] = stats.get("grad_norm", 0.0) + norm
        return {k: v / max(count, 1) for k, v in stats.items()}

    def _bc_epoch(self) -> dict:
        """One pass of offline BC over the demo segments (``bc-dc``, ``--bc offline`` pretraining)."""
        mb = self.cfg.segments_per_minibatch
        n = max(1, self.demo_segments.shape[0] // mb)
        total = 0.0
        for _ in range(n):
            out = self.bc_loss(self.demo_segments[self.bc_sampler.next(mb)])
            self._check(out, "behaviour cloning")
            self._step(out["loss_bc"], "behaviour cloning")
            total += float(out["loss_bc"].detach())
        return {"loss_bc": total / n}

    # ------------------------------------------------------------------ evaluation / checkpoints
    def evaluate(self, episodes: int | None = None) -> dict:
        t0 = time.perf_counter()
        env = self.eval_env
        if episodes is not None and episodes != self.cfg.eval_episodes:
            env = self._eval_env(episodes)
        env.base_env.set_seed(self.cfg.seed + EVAL_SEED_OFFSET + 7919 * self.iteration)
        rng = torch.get_rng_state()  # evaluation must not change the training stream
        torch.manual_seed(self.cfg.seed + 31 * self.iteration)
        result = evaluate(self.policy, env, greedy=self.cfg.greedy_eval)
        torch.set_rng_state(rng)
        self.timings["evaluate"] += time.perf_counter() - t0
        return result

    def state_dict(self) -> dict:
        state = {
            "iteration": self.iteration, "frames": self.frames, "train_time": self.train_time,
            "best": self.best, "last_eval": self.last_eval, "timings": dict(self.timings),
            "config": self.cfg.to_json(),
            "loss": self.loss.state_dict(), "optim": self.optim.state_dict(),
            "torch_rng": torch.get_rng_state(), "gen": self.gen.get_state(),
        }
        if self.normalizer is not None:
            state["normalizer"] = self.normalizer.state_dict()
        if self.disc_optim is not None:
            state["disc_optim"] = self.disc_optim.state_dict()
        if self.demos is not None:
            state["samplers"] = {"disc": self.disc_sampler.state_dict(), "bc": self.bc_sampler.state_dict()}
        if self.collector is not None:
            state["env"] = self.env.base_env.get_env_state()
            state["carrier"] = self.collector._carrier.clone()  # current obs, hidden states, is_init
        return state

    def load_state_dict(self, state: dict) -> None:
        saved = TrainConfig.from_json(state["config"])
        if saved != self.cfg:
            diff = [f.name for f in saved.__dataclass_fields__.values()
                    if getattr(saved, f.name) != getattr(self.cfg, f.name) and f.name != "out"]
            if diff:
                raise InputError(f"--resume: the checkpoint was written with a different config ({diff})")
        self.iteration, self.frames = state["iteration"], state["frames"]
        self.train_time = state["train_time"]
        self.best, self.last_eval, self.timings = state["best"], state["last_eval"], state["timings"]
        self.loss.load_state_dict(state["loss"])
        self.optim.load_state_dict(state["optim"])
        if self.normalizer is not None:  # its running buffers are sized lazily: adopt the saved ones
            for name, value in state["normalizer"].items():
                self.normalizer._buffers[name] = value.clone()
        if self.disc_optim is not None:
            self.disc_optim.load_state_dict(state["disc_optim"])
        if self.demos is not None:
            self.disc_sampler.load_state_dict(state["samplers"]["disc"])
            self.bc_sampler.load_state_dict(state["samplers"]["bc"])
        if self.collector is not None:
            self.env.base_env.set_env_state(state["env"])
            self.collector._carrier.update(state["carrier"])
        torch.set_rng_state(state["torch_rng"])
        self.gen.set_state(state["gen"])

    def save_checkpoint(self, best: bool = False) -> None:
        ck = self.out / "checkpoints"
        state = self.state_dict()
        atomic_save(state, ck / "last.pt")
        if best:
            atomic_save(state, ck / "best.pt")

    def resume(self) -> bool:
        """Continue from ``checkpoints/last.pt`` if present; returns whether it did."""
        path = self.out / "checkpoints" / "last.pt"
        if not path.exists():
            return False
        self.load_state_dict(load_checkpoint(path))
        self.metrics.truncate(self.iteration)
        self.log(f"resumed from {path} at iteration {self.iteration} ({self.frames} frames)")
        return True

    # ------------------------------------------------------------------ main loop
    def train_iteration(self) -> dict:
        row: dict = {}
        t0 = time.perf_counter()
        if not self.algo.ppo:
            row.update(self._bc_epoch())
            self._check_weights()
            self.train_time += time.perf_counter() - t0
            self.timings["policy"] += time.perf_counter() - t0
            return row
        if self.iteration == 0 and self.cfg.bc_pretrain_epochs:  # offline BC; with bc online too, if asked
            for _ in range(self.cfg.bc_pretrain_epochs):
                row.update(self._bc_epoch())
        data = self.collector.rollout()
        t1 = time.perf_counter()
        self._rewards(data)
        for g in self.env_cfg.groups:
            row[f"reward_{g}"] = float(data["next", g, "reward"].mean())
        if self.disc is not None:
            row.update(self._update_discriminator(data))
        t2 = time.perf_counter()
        row.update(self._update_policy(data))
        self._check_weights()
        t3 = time.perf_counter()
        self.frames += data.numel()
        self.timings["collect"] += t1 - t0
        self.timings["discriminator"] += t2 - t1
        self.timings["policy"] += t3 - t2
        self.train_time += t3 - t0
        return row

    def run(self, resume: bool = False) -> dict:
        """Train to the end of the budget (continuing a killed run with ``resume=True``); returns the
        summary also written to ``summary.json``."""
        self.out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.cfg.to_json(), self.out / "config.json")
        resumed = resume and self.resume()
        if not resumed:
            self.metrics.truncate(0)
            ev = self.evaluate()
            self.last_eval = ev
            self.best = ev["episode_len_mean"]
            self.metrics.write({"iteration": 0, "frames": 0, **ev})
            self.save_checkpoint(best=True)
        total = self.total_iterations
        bar = None
        if self.progress:
            from tqdm import tqdm
            bar = tqdm(total=total, initial=self.iteration, desc=f"{self.cfg.algo} {self.cfg.env}",
                       unit="it", dynamic_ncols=True)
        try:
            while self.iteration < total:
                row = self.train_iteration()
                self.iteration += 1
                row.update(iteration=self.iteration, frames=self.frames,
                           env_steps_per_s=self.frames / max(self.train_time, 1e-9))
                evaluated = self.iteration % self.cfg.eval_every == 0 or self.iteration == total
                if evaluated:
                    self.last_eval = ev = self.evaluate()
                    row.update(ev)
                is_best = evaluated and self.last_eval["episode_len_mean"] < self.best
                if is_best:
                    self.best = self.last_eval["episode_len_mean"]
                self.metrics.write(row)
                if is_best or self.iteration % self.cfg.checkpoint_every == 0 or self.iteration == total:
                    self.save_checkpoint(best=is_best)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(fps=f"{row['env_steps_per_s']:.0f}",
                                    ep_len=f"{self.last_eval.get('episode_len_mean', float('nan')):.2f}",
                                    win=f"{self.last_eval.get('success_rate', float('nan')):.2f}")
        finally:
            if bar is not None:
                bar.close()
            self.metrics.close()
        return self.write_summary()

    def write_summary(self) -> dict:
        import json

        from mixture.data import episode_lengths

        summary = {
            "env": self.cfg.env, "algo": self.cfg.algo, "seed": self.cfg.seed,
            "iterations": self.iteration, "frames": self.frames,
            "episode_len_mean": self.last_eval.get("episode_len_mean"),
            "episode_len_std": self.last_eval.get("episode_len_std"),
            "success_rate": self.last_eval.get("success_rate"),
            "best_episode_len_mean": self.best,
            "env_steps_per_s": self.frames / self.train_time if self.train_time and self.frames else None,
            "train_time_s": self.train_time, "timings_s": self.timings,
        }
        if self.demos is not None:
            lengths = episode_lengths(self.demos).float()
            summary["expert_episode_len_mean"] = float(lengths.mean())
        atomic_write_text(json.dumps(summary, indent=2), self.out / "summary.json")
        return summary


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
    policy = make_policy(env_cfg, cfg.width, cfg.comm)
    prefix = "policy."
    policy.load_state_dict({k[len(prefix):]: v for k, v in state["loss"].items() if k.startswith(prefix)})
    return cfg, policy, state
