"""``mixture demos``: generate a demonstration dataset with the scripted expert and save it."""

from __future__ import annotations

import argparse

from mixture.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demos", help="generate expert demonstrations of a preset and save them (memmap)")
    p.add_argument("preset", help="a preset from `mixture envs`")
    p.add_argument("--timesteps", type=int, default=10_000,
                   help="collect whole episodes until at least this many transitions (default 10000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="dataset directory to write (atomically)")
    p.add_argument("--comm-size", type=int, default=None,
                   help="add K-means messages of this size (the paper: 26)")
    p.add_argument("--null-message", action="store_true", help="with --comm-size: last message is null")
    p.add_argument("--variant", default=None, help="expert variant (e.g. original, corrected)")
    p.add_argument("--num-envs", type=int, default=None, help="envs simulated at once (default: auto)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing dataset at --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_demos)


def cmd_demos(args) -> int:
    import torch

    from mixture.data import episode_lengths, generate_demos, save_demos
    from mixture.data.demos import check_demo_target

    if args.timesteps < 1:
        raise InputError(f"--timesteps must be >= 1, got {args.timesteps}")
    if args.null_message and not args.comm_size:
        raise InputError("--null-message needs --comm-size")
    try:  # before minutes of generating: the same checks save_demos makes
        check_demo_target(args.out, overwrite=args.overwrite)
    except FileExistsError as err:
        raise InputError(str(err).replace("overwrite=True", "--overwrite")) from None
    td = generate_demos(args.preset, args.timesteps, seed=args.seed, comm_size=args.comm_size,
                        null_message=args.null_message, expert_variant=args.variant,
                        num_envs=args.num_envs, progress=not args.no_progress)
    try:
        path = save_demos(td, args.out, overwrite=args.overwrite)
    except FileExistsError as err:
        raise InputError(str(err).replace("overwrite=True", "--overwrite")) from None
    lengths = episode_lengths(td).to(torch.float64)
    std = float(lengths.std(unbiased=False)) if lengths.numel() else 0.0
    print(f"wrote {path}")
    print(f"episodes={lengths.numel()} transitions={td.shape[0]} "
          f"episode_length={float(lengths.mean()):.3f} ± {std:.3f}")
    return 0
