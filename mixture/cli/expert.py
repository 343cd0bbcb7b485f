"""``mixture expert PRESET --episodes N --seed S [--variant V]``: run the scripted expert and report its
mean episode length (the paper's Table 3 metric)."""

from __future__ import annotations

import argparse

from mixture.errors import InputError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "expert", help="run the scripted expert on a preset and print its episode-length statistics",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("preset", help="env preset, e.g. pp-5x5 (see `mixture envs`)")
    p.add_argument("--episodes", type=int, default=1000, help="episodes to run (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the envs and of the expert (default 0)")
    p.add_argument("--variant", default="original", choices=("original", "corrected"),
                   help="expert variant (default: original, reproduces Table 3)")
    p.add_argument("--num-envs", type=int, default=None,
                   help="envs simulated together (default: min(episodes, 500))")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import torch

    from mixture.envs.presets import resolve
    from mixture.experts.evaluate import episode_lengths

    resolve(args.preset)  # clear error for an unknown preset
    if args.episodes < 1:
        raise InputError(f"--episodes must be >= 1, got {args.episodes}")
    if args.num_envs is not None and args.num_envs < 1:
        raise InputError(f"--num-envs must be >= 1, got {args.num_envs}")
    torch.set_num_threads(1)
    lengths, won = episode_lengths(args.preset, args.episodes, seed=args.seed, variant=args.variant,
                                   num_envs=args.num_envs, return_won=True)
    std = float(lengths.std(ddof=1)) if len(lengths) > 1 else 0.0
    print(f"preset={args.preset} variant={args.variant} seed={args.seed} "
          f"failures={int((~won).sum())}")
    print(f"mean_steps={lengths.mean():.3f} std={std:.3f} episodes={len(lengths)}")
    return 0
