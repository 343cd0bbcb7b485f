"""``mixture envs`` (list every preset) and ``mixture rollout`` (play random actions)."""

from __future__ import annotations

import argparse

import torch

from mixture.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("envs", help="list every preset with its groups, agent counts, obs and action sizes")
    p.add_argument("--comm-size", type=int, default=None, help="show sizes with the comm option")
    p.set_defaults(func=cmd_envs)
    r = sub.add_parser("rollout", help="play random actions in a preset and print frames and episode lengths")
    r.add_argument("preset")
    r.add_argument("--episodes", type=int, default=1)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--render", choices=["ansi", "none"], default="none",
                   help="print every frame of the first episode as text")
    r.set_defaults(func=cmd_rollout)


def cmd_envs(args) -> int:
    from mixture.envs import list_presets, resolve

    kw = {} if args.comm_size is None else {"comm_size": args.comm_size}  # 0 is refused by resolve
    print(f"{'preset':<18} {'family':<10} {'grid':>5} {'fov':>4} {'targets':>7} {'max':>4}  groups "
          "(name x agents: obs dim / actions)")
    for name in list_presets():
        cfg = resolve(name, **kw)
        groups = ", ".join(f"{g} x{n}: {cfg.obs_dim(g)}/{cfg.n_actions(g)}" for g, n in cfg.teams.items())
        fov = 2 * cfg.vision + 1
        print(f"{name:<18} {cfg.family:<10} {cfg.map_size:>2}x{cfg.map_size:<2} {fov}x{fov} "
              f"{cfg.n_targets:>7} {cfg.max_steps:>4}  {groups}")
    return 0


def cmd_rollout(args) -> int:
    from mixture.envs import make

    if args.episodes < 1:
        raise InputError(f"--episodes must be >= 1, got {args.episodes}")
    env = make(args.preset, num_envs=args.episodes, seed=args.seed)
    gen = torch.Generator().manual_seed(args.seed)
    td = env.reset()
    lengths = torch.zeros(args.episodes, dtype=torch.long)
    won = torch.zeros(args.episodes, dtype=torch.bool)
    finished = torch.zeros(args.episodes, dtype=torch.bool)
    if args.render == "ansi":
        print(env.render(0, mode="ansi"), end="\n\n")
    while not finished.all():
        show = args.render == "ansi" and not finished[0]
        for g, n in zip(env.groups, env.sizes):
            td[g, "action"] = torch.randint(0, env.config.n_actions(g), (args.episodes, n), generator=gen)
        td = env.step(td)["next"]
        done = td["done"].squeeze(-1) & ~finished
        lengths[done] = td["episode_len"].squeeze(-1)[done]
        won[done] = td["won"].squeeze(-1)[done]
        finished |= done
        if show:
            print(env.render(0, mode="ansi"), end="\n\n")
    for i, (n, w) in enumerate(zip(lengths.tolist(), won.tolist())):
        print(f"episode {i}: length={n} {'won' if w else 'time limit'}")
    print(f"mean_steps={lengths.float().mean():.3f} won={int(won.sum())}/{args.episodes}")
    return 0
