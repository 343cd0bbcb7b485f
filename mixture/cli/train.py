"""``mixture train``, ``mixture eval`` and ``mixture plot``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mixture.errors import InputError
from mixture.training.config import (  # noqa: F401  (the --fast profile, re-exported)
    FAST_LR_FACTOR,
    FAST_MINIBATCH_FACTOR,
    FAST_PPO_EPOCHS,
    FAST_PROFILE,
    fast_overrides,
)

#: ``TrainConfig`` fields with a ``--flag-name`` of their own (default ``None``: the config's default);
#: ``register`` adds every one and ``config_from_args`` forwards every one.
OVERRIDE_FLAGS: tuple[tuple[str, type, str], ...] = (
    ("mim_coef", float, "lambda_MIM (0 removes the MIM term)"),
    ("own_fire_coef", float, "not the paper's (FireCommander): weight of each action agent's prediction of "
                             "whether its own cell burns, a label of training only (0: off)"),
    ("bc_coef", float, "lambda_BC"),
    ("iterations", int, "PPO iterations (BC epochs for bc-dc)"),
    ("lr", float, "policy / critic learning rate"),
    ("discriminator_lr", float, "discriminator learning rate (default 1e-3)"),
    ("discriminator_batch", int, "policy (and as many expert) transitions per discriminator step (128)"),
    ("width", int, "hidden width (64 easy, 256 otherwise)"),
    ("num_envs", int, "parallel envs of the collector (default 64)"),
    ("frames_per_batch", int, "frames per iteration (default 4096)"),
    ("segments_per_minibatch", int, "8-step segments per minibatch (8 easy, 32 otherwise)"),
    ("segment_len", int, "T-BPTT segment length in steps (8, the paper's)"),
    ("bc_segment_len", int, "length of BC's demo segments (default: --segment-len); each starts from a zero "
                            "GRU state, so >= the longest demo episode clones whole episodes"),
    ("bc_pretrain_epochs", int, "BC epochs before PPO (50 with --bc offline, else 0; > 0 with --bc online: "
                                "pretrain, then online BC)"),
    ("critic_warmup_iterations", int, "not the paper's: the first N PPO iterations train only the critic "
                                      "(and the discriminator), the policy frozen (0)"),
    ("ppo_epochs", int, "PPO epochs over each iteration's segments (3)"),
    ("entropy_coef", float, "entropy bonus coefficient (0: none, as the paper)"),
    ("lmbda", float, "GAE lambda (0.5)"),
    ("eval_every", int, "iterations between evaluations (10)"),
    ("eval_episodes", int, "episodes per evaluation (100)"),
    ("threads", int, "torch threads (1: tiny tensors are fastest on one thread)"),
    ("demo_timesteps", int, "expert timesteps to generate when no --demos (10000)"),
    ("bc_heldout_steps", int, "not the paper's: at every evaluation, log the BC loss on this many fresh "
                              "expert steps (held out) and on as many training ones (bc_heldout_loss, "
                              "bc_train_loss in metrics.csv; 0: off)"),
)
OVERRIDES: tuple[str, ...] = tuple(name for name, _, _ in OVERRIDE_FLAGS)


def grad_norm(text: str) -> float | str:
    """``--max-grad-norm``: a positive number, or ``none`` (no clipping)."""
    if text.lower() == "none":
        return "none"
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number or 'none'; got {text!r}")
    return value


def register(sub: argparse._SubParsersAction) -> None:
    from mixture.algorithms import list_algorithms

    p = sub.add_parser("train", help="train MixTURE or a baseline from demonstrations on a preset")
    p.add_argument("--env", default=None, help="preset name (see `mixture envs`); default with --demos: the "
                   "preset the demo set was recorded for (its message channel is always the set's)")
    p.add_argument("--algo", default="mixture", help=f"one of {', '.join(list_algorithms())}")
    p.add_argument("--seed", type=int, default=None, help="the run's seed (default 0)")
    p.add_argument("--seeds", type=int, nargs="+", default=None, metavar="S",
                   help="train these seeds together in one process (vectorised: one vmapped update for all); "
                   "--out DIR gets DIR/seed_<S>/ per seed and DIR/summary.json with the IQM and 95%% CI")
    p.add_argument("--frames", type=int, default=None, help="total env frames (default: the difficulty's "
                   "iterations x 4096)")
    p.add_argument("--out", default=None, help="run directory (default runs/<algo>_<env>_s<seed>, with "
                   "--seeds runs/<algo>_<env>_seeds<first>-<last>)")
    p.add_argument("--logger", choices=["csv", "tensorboard", "wandb"], default="csv")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its last checkpoint (the same config; --threads and "
                   "--iterations / --frames may change: a finished run is extended)")
    p.add_argument("--demos", default=None, help="demonstration dataset (default: generate and cache the "
                   "expert's)")
    p.add_argument("--discriminator", choices=["mixed", "decentralized", "centralized"], default=None)
    p.add_argument("--comm", choices=["attention", "concat", "none"], default=None)
    p.add_argument("--bc", choices=["online", "offline", "none"], default=None)
    for name, type_, help_ in OVERRIDE_FLAGS:
        p.add_argument(f"--{name.replace('_', '-')}", dest=name, type=type_, default=None, help=help_)
    p.add_argument("--env-override", action="append", type=env_override, default=None, metavar="KEY=VALUE",
                   dest="env_override", help="an env override of `mixture.envs.make` (repeatable), e.g. "
                   "n_fires=2, max_steps=100, own_cell_fire=true (the fc-10x10 oracle diagnostic); saved in "
                   "config.json, used by the demonstrations (cached per override) and by `mixture eval`")
    p.add_argument("--max-grad-norm", type=grad_norm, default=None, help="clip the policy / critic "
                   "gradient norm at this value (5.0, the paper's Table 4), or 'none' (the original's "
                   "medium / hard runs)")
    p.add_argument("--greedy-eval", action="store_true", help="evaluate with argmax actions")
    p.add_argument("--comm-memory", action="store_true", help="not the paper's: a per-class GRU after the "
                   "channel, so each agent remembers the messages it received")
    p.add_argument("--fast", action="store_true", help="the fast profile: 256 envs, 16384 frames per "
                   "iteration, 128-segment minibatches (16x the paper's on 5x5, 4x elsewhere), 3x learning "
                   "rate, 2 threads, 1 PPO epoch on 5x5 (3 elsewhere); see docs/training.md; explicit flags "
                   "win; bc-dc, which trains offline, keeps the paper's settings)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--plot", default=None, help="also write the training curve to this PNG")
    p.set_defaults(func=cmd_train)

    e = sub.add_parser("eval", help="evaluate runs' best checkpoints in steps-to-finish (IQM across runs)")
    e.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="run directories (a --seeds group's "
                   "directory stands for its seeds)")
    e.add_argument("--episodes", type=int, default=100)
    e.add_argument("--checkpoint", choices=["best", "last"], default="best")
    e.add_argument("--greedy", action="store_true")
    e.add_argument("--seed", type=int, default=12345)
    e.set_defaults(func=cmd_eval)

    pl = sub.add_parser("plot", help="training curves (steps to finish, IQM bands across seeds)")
    pl.add_argument("run_dirs", nargs="+", metavar="[LABEL=]RUN_DIR",
                    help="run (or --seeds group) directories; runs of one env and label share a line (the "
                    "label defaults to the algorithm: LABEL=DIR sets it, e.g. to compare two configs)")
    pl.add_argument("--out", required=True, help="PNG file")
    pl.set_defaults(func=cmd_plot)


def env_override(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` -> ``(key, value)``: ``true`` / ``false`` -> bool, ``none`` -> None, else an int."""
    key, sep, raw = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. n_fires=2), got {text!r}")
    low = raw.strip().lower()
    if low in ("true", "false"):
        return key.strip(), low == "true"
    if low == "none":
        return key.strip(), None
    try:
        return key.strip(), int(raw)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{key}: expected an integer, true, false or none, got {raw!r}") \
            from None


def preset_of_demos(demos: str | None) -> str:
    """The preset a demo set was recorded for (``mixture train --demos D`` without ``--env``)."""
    from mixture.data.demos import demo_env

    if demos is None:
        raise InputError("--env is required (a preset, see `mixture envs`) unless --demos names a demo set, "
                         "whose metadata gives the preset")
    preset, _ = demo_env(demos)
    if preset is None:
        raise InputError(f"demo set {demos} names no preset in its metadata; pass --env")
    return preset


def config_from_args(args):
    """``(TrainConfig, run_dir)`` from parsed ``mixture train`` arguments (``--fast`` applied)."""
    from mixture.training.config import make_config

    if args.env is None:
        args.env = preset_of_demos(args.demos)
    overrides = {k: getattr(args, k) for k in (
        "frames", "discriminator", "comm", "bc", "demos", "logger", *OVERRIDES)}
    overrides["greedy_eval"] = args.greedy_eval
    overrides["comm_memory"] = args.comm_memory
    overrides["max_grad_norm"] = args.max_grad_norm
    if args.frames is not None:
        from mixture.algorithms import get_algorithm

        if not get_algorithm(args.algo).ppo:
            raise InputError(f"--frames counts env frames; {args.algo} trains on the demonstrations only "
                             f"(no env frames): its budget is --iterations (BC epochs)")
    if args.fast:
        overrides = fast_overrides(args.env, args.algo, overrides)
    seeds = getattr(args, "seeds", None)
    if seeds and args.seed is not None:
        raise InputError(f"give --seed S or --seeds S1 S2 ..., not both (got --seed {args.seed} and --seeds "
                         f"{' '.join(map(str, seeds))})")
    if args.seed is None:
        args.seed = 0
    if seeds:
        if len(set(seeds)) != len(seeds):
            raise InputError(f"--seeds must be distinct; got {seeds}")
        args.seed = seeds[0]
    default = (f"runs/{args.algo}_{args.env}_seeds{seeds[0]}-{seeds[-1]}" if seeds and len(seeds) > 1
               else f"runs/{args.algo}_{args.env}_s{args.seed}")
    out = Path(args.out or default)
    overrides["out"] = str(out)
    given = {k: v for k, v in overrides.items() if v is not None}  # None: the flag was not given
    if args.max_grad_norm == "none":
        given["max_grad_norm"] = None  # no clipping
    if getattr(args, "env_override", None):
        given["env_overrides"] = dict(args.env_override)
    cfg = make_config(args.env, args.algo, seed=args.seed, **given)
    return cfg, out


def cmd_train(args) -> int:
    from mixture.training.checkpoint import check_out_dir
    from mixture.training.trainer import Trainer

    cfg, out = config_from_args(args)
    if args.plot:  # before training, not after it
        from mixture.training.plot import check_image_path

        check_image_path(args.plot, "--plot")
    if args.fast:
        from mixture.training.config import fast_validated

        if not fast_validated(cfg):
            import sys

            print(f"warning: --fast is validated only for methods with online BC; {cfg.algo} with bc "
                  f"{cfg.bc!r} learns from its reward alone, which --fast under-trains (fc-5x5, MixTURE "
                  "without BC: 77.4 steps under --fast, 20.99 at the paper profile; "
                  "docs/investigations/gail-firecommander.md)", file=sys.stderr)
    seeds = args.seeds if args.seeds and len(args.seeds) > 1 else None
    check_out_dir(out, seeds, args.resume)
    trainer = Trainer(cfg, out, seeds=seeds, progress=not args.no_progress)
    summary = trainer.run(resume=args.resume)
    expert = summary.get("expert_episode_len_mean")
    print(f"run: {out}")
    if seeds:
        print(f"seeds={' '.join(map(str, seeds))} frames={summary['frames']} (all seeds) "
              f"env_steps_per_s={summary['env_steps_per_s'] or 0:.0f} "
              f"train_time_s={summary['train_time_s']:.1f}")
        lo, hi = summary["episode_len_mean_ci95"]
        slo, shi = summary["success_rate_ci95"]
        line = (f"learned episode_len IQM={summary['episode_len_mean_iqm']:.2f} [95% CI {lo:.2f}, {hi:.2f}] "
                f"success_rate IQM={summary['success_rate_iqm']:.2f} [{slo:.2f}, {shi:.2f}]")
        for s, v in zip(seeds, summary["episode_len_mean"]):
            print(f"  seed {s}: episode_len={v:.2f}  ({out / f'seed_{s}'})")
    else:
        print(f"frames={summary['frames']} env_steps_per_s={summary['env_steps_per_s'] or 0:.0f} "
              f"train_time_s={summary['train_time_s']:.1f}")
        line = (f"learned episode_len={summary['episode_len_mean']:.2f} ± {summary['episode_len_std']:.2f} "
                f"success_rate={summary['success_rate']:.2f}")
    if expert is not None:
        line += f" | expert episode_len={expert:.2f}"
    print(line)
    if args.plot:
        from mixture.training.plot import plot_runs

        runs = [out / f"seed_{s}" for s in seeds] if seeds else [out]
        plot_runs(runs, args.plot)
        print(f"curve: {args.plot}")
    return 0


def cmd_eval(args) -> int:
    import numpy as np
    import torch

    from mixture.training.evaluation import evaluate, make_policy_env
    from mixture.training.plot import env_key
    from mixture.training.stats import bootstrap_iqm, iqm
    from mixture.training.trainer import env_overrides, load_run

    if args.episodes < 1:
        raise InputError(f"--episodes must be a positive integer; got {args.episodes}")
    from mixture.training.plot import unique_runs

    unique_runs(expand_groups(args.run_dirs))
    means = {}  # (task, algorithm) -> final episode lengths: only runs of one task and method are pooled
    for run_dir in expand_groups(args.run_dirs):
        cfg, policy, state = load_run(run_dir, args.checkpoint)
        torch.set_num_threads(cfg.threads)
        torch.manual_seed(args.seed)
        env = make_policy_env(cfg.env, args.episodes, args.seed, [policy.make_tensordict_primer()],
                              **env_overrides(cfg))
        result = evaluate(policy, env, greedy=args.greedy)
        result.update(run=str(run_dir), checkpoint=args.checkpoint, iteration=state["iteration"],
                      frames=state["frames"])
        task = env_key({"env": cfg.env, "env_overrides": cfg.env_overrides})
        means.setdefault((task, cfg.algo), []).append(result["episode_len_mean"])
        print(json.dumps(result))
    for (env, algo), ms in means.items():
        if len(ms) > 1:
            lo, mid, hi = bootstrap_iqm(np.asarray(ms)[:, None])
            print(json.dumps({"env": env, "algo": algo, "runs": len(ms), "episode_len_iqm": iqm(ms),
                              "bootstrap_mean": float(mid[0]), "ci95": [float(lo[0]), float(hi[0])]}))
    return 0


def expand_groups(run_dirs) -> list[Path]:
    """Run directories, a group's (``mixture train --seeds``: ``DIR/seed_<k>``) expanded to its seeds."""
    out = []
    for d in map(Path, run_dirs):
        seeds = sorted(d.glob("seed_*"), key=lambda p: int(p.name[5:]) if p.name[5:].isdigit() else 0)
        group = not (d / "config.json").exists() and (d / "checkpoints" / "group.pt").exists()
        out += seeds if group else [d]
    return out


def labelled_run_dirs(items) -> tuple[list[Path], list[str | None]]:
    """``[LABEL=]DIR`` arguments of ``mixture plot`` -> (run directories, a group expanded to its seeds;
    their labels, None where none is given). An argument that is an existing path is a directory even if
    it holds ``=``."""
    dirs, labels = [], []
    for item in items:
        label, sep, path = item.partition("=")
        if not sep or Path(item).exists():
            label, path = None, item
        elif not label:
            raise InputError(f"mixture plot: empty label in {item!r} (LABEL=RUN_DIR)")
        expanded = expand_groups([path])
        dirs += expanded
        labels += [label] * len(expanded)
    return dirs, labels


def cmd_plot(args) -> int:
    from mixture.training.plot import plot_runs

    dirs, labels = labelled_run_dirs(args.run_dirs)
    plot_runs(dirs, args.out, labels)
    print(f"wrote {args.out}")
    return 0
