"""What a FireCommander team does, step by step: a trained run's policy next to the expert on the same envs.

    python benchmarks/fc_diagnostics.py --run runs/screen_fc10/base_s0 [--episodes 500] [--seed 7]
    python benchmarks/fc_diagnostics.py --expert --env fc-10x10

For the first episode of each of ``--episodes`` envs, before every step: whether some perception agent sees a
burning cell (Chebyshev distance <= vision), the number of burning cells, each action agent's Manhattan
distance to the nearest burning cell, and what the action agents do (douse on a burning cell, douse on a
clear cell, stand on a burning cell without dousing). Prints one table row per policy and a last JSON line:

* ``found``: episodes in which the fire was ever seen; ``t_seen``: first step it is seen (mean over those);
* ``t_seen_to_douse``: steps from first seen to the first successful douse (episodes with both);
* ``dist_at_seen`` / ``dist_seen+5`` / ``dist_seen+10``: mean action-agent distance to the nearest fire at
  the first sighting and 5 / 10 steps later (do the action agents go where the fire was seen?);
* ``douse_ok``: P(douse | standing on fire); ``douse_wasted``: share of douse actions on clear cells;
* ``douse_ok_seen`` / ``douse_ok_unseen``: the same, split by whether some perception agent sees that cell
  at that step (the action agents observe only their position: whether their own cell burns reaches them
  only through what perception agents see and pass on);
* ``douse_clear_seen`` / ``douse_clear_unseen``: P(douse | standing on a clear cell), split the same way;
* ``burning_end``: burning cells when the episode ends.
"""

from __future__ import annotations

import argparse
import json
import sys

import torch
from tensordict.nn import set_interaction_type
from torchrl.envs.utils import ExplorationType, set_exploration_type


def _policy_and_env(args):
    if args.expert:
        from mixture.envs import make
        from mixture.experts import make_expert

        env = make(args.env, num_envs=args.episodes, seed=args.seed)
        return make_expert(env, seed=args.seed), env, env, "expert"
    from mixture.training.evaluation import make_policy_env
    from mixture.training.trainer import env_overrides, load_run

    cfg, policy, _ = load_run(args.run, args.checkpoint)
    env = make_policy_env(cfg.env, args.episodes, args.seed, [policy.make_tensordict_primer()],
                          **env_overrides(cfg))
    return policy, env, env.base_env, f"{args.run} ({args.checkpoint})"


@torch.no_grad()
def diagnose(policy, env, base, greedy: bool = False, frames: dict | None = None) -> dict:
    """The metrics of the module docstring; with ``frames`` (a dict), also the rendered frames of the first
    8 envs, ``frames[e]`` a list of ``[16N, 16N, 3]`` arrays, one per step of env ``e``'s first episode."""
    B, N, T, v = base.num_envs, base.N, base.config.max_steps, base.v
    cells = torch.arange(N * N)
    cy, cx = cells // N, cells % N
    ps, pe = base.slices["perception"]
    as_, ae = base.slices["action"]
    nan = float("nan")
    t_seen = torch.full((B,), nan)
    t_douse = torch.full((B,), nan)
    dist = torch.full((B, T), nan)  # mean action-agent distance to the nearest fire before step t
    burning_end = torch.zeros(B)
    on_fire = douse_on_fire = douse = douse_clear = 0
    split = torch.zeros(2, 2, 2)  # [on fire?, seen?, (steps, douses)]
    finished = torch.zeros(B, dtype=torch.bool)
    length = torch.full((B,), T)
    won = torch.zeros(B, dtype=torch.bool)
    mode = ExplorationType.DETERMINISTIC if greedy else ExplorationType.RANDOM
    with set_exploration_type(mode), set_interaction_type(mode):
        td = env.reset()
        for t in range(T):
            if frames is not None:
                for e in range(min(8, B)):
                    if not finished[e]:
                        frames.setdefault(e, []).append(base.render(e, mode="rgb_array"))
            fire = base.target.view(B, N * N).clone()  # [B, N*N]
            x, y = base.x.clone(), base.y.clone()  # [B, n_agents]
            live = ~finished
            # seen: some perception agent within Chebyshev distance v of a burning cell
            dx = (x[:, ps:pe, None] - cx).abs()
            dy = (y[:, ps:pe, None] - cy).abs()
            visible = ((dx <= v) & (dy <= v)).any(1) & fire  # [B, N*N]
            seen_now = visible.any(-1) & live
            t_seen = torch.where(seen_now & t_seen.isnan(), torch.full_like(t_seen, t), t_seen)
            # action agents: distance to the nearest burning cell
            manh = (x[:, as_:ae, None] - cx).abs() + (y[:, as_:ae, None] - cy).abs()  # [B, n_a, N*N]
            manh = manh.float().masked_fill(~fire[:, None, :], float("inf")).min(-1).values  # [B, n_a]
            has_fire = fire.any(-1) & live
            dist[has_fire, t] = manh[has_fire].mean(-1)
            td = policy(td)
            act = td["action", "action"]  # [B, n_a]
            cell = y[:, as_:ae] * N + x[:, as_:ae]
            standing = fire.gather(1, cell) & live[:, None]
            dousing = (act == 5) & live[:, None]
            # does some perception agent see this action agent's cell now?
            seen = ((x[:, ps:pe, None] - x[:, None, as_:ae]).abs() <= v) & (
                (y[:, ps:pe, None] - y[:, None, as_:ae]).abs() <= v)
            seen = seen.any(1) & live[:, None]  # [B, n_a]
            for f, fire_mask in ((1, standing), (0, ~standing & live[:, None])):
                for k, seen_mask in ((1, seen), (0, ~seen)):
                    m = fire_mask & seen_mask
                    split[f, k, 0] += m.sum()
                    split[f, k, 1] += (m & dousing).sum()
            on_fire += int(standing.sum())
            douse_on_fire += int((standing & dousing).sum())
            douse += int(dousing.sum())
            douse_clear += int((dousing & ~standing).sum())
            before = base.num_extinguished.clone()
            td, td_next = env.step_and_maybe_reset(td)
            doused = td["next", "num_extinguished"].view(B) > before  # read before any reset
            t_douse = torch.where(doused & live & t_douse.isnan(), torch.full_like(t_douse, t), t_douse)
            done = td["next", "done"].view(B) & live
            length = torch.where(done, td["next", "episode_len"].view(B), length)
            won |= done & td["next", "won"].view(B)
            burning_end = torch.where(done, td["next", "num_burning"].view(B).float(), burning_end)
            finished |= done
            if finished.all():
                break
            td = td_next
    burning_end = torch.where(finished, burning_end, base.target.view(B, -1).sum(-1).float())
    found = ~t_seen.isnan()

    def later(k):
        idx = (t_seen[found] + k).long().clamp(max=T - 1)
        return dist[found].gather(1, idx[:, None]).squeeze(1).nanmean().item()

    both = found & ~t_douse.isnan()
    return {
        "episodes": B, "episode_len": length.float().mean().item(), "success": won.float().mean().item(),
        "found": found.float().mean().item(), "t_seen": t_seen[found].mean().item(),
        "t_seen_to_douse": (t_douse[both] - t_seen[both]).mean().item(),
        "dist_at_seen": later(0), "dist_seen+5": later(5), "dist_seen+10": later(10),
        "douse_ok": douse_on_fire / max(on_fire, 1), "douse_wasted": douse_clear / max(douse, 1),
        "douse_ok_seen": (split[1, 1, 1] / split[1, 1, 0].clamp_min(1)).item(),
        "douse_ok_unseen": (split[1, 0, 1] / split[1, 0, 0].clamp_min(1)).item(),
        "douse_clear_seen": (split[0, 1, 1] / split[0, 1, 0].clamp_min(1)).item(),
        "douse_clear_unseen": (split[0, 0, 1] / split[0, 0, 0].clamp_min(1)).item(),
        "on_fire_seen_share": (split[1, 1, 0] / (split[1, :, 0].sum()).clamp_min(1)).item(),
        "burning_end": burning_end.mean().item(), "won": won.tolist()[:8],
    }


def save_strip(frames: dict, won: list, path: str, every: int = 3, columns: int = 10) -> int:
    """Tile every ``every``-th frame of the first lost episode (else of env 0) into a PNG; returns the env."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = next((e for e in sorted(frames) if not won[e]), 0)
    shots = frames[env][::every]
    rows = (len(shots) + columns - 1) // columns
    fig, axes = plt.subplots(rows, columns, figsize=(columns * 1.3, rows * 1.45), squeeze=False)
    for i, ax in enumerate(axes.flat):
        ax.axis("off")
        if i < len(shots):
            ax.imshow(shots[i], interpolation="nearest")
            ax.set_title(f"t={i * every}", fontsize=7)
    fig.suptitle(f"env {env} ({'won' if won[env] else 'lost'}): red fire, blue perception, brown action",
                 fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return env


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", default=None, help="a run directory (its policy)")
    p.add_argument("--checkpoint", choices=["best", "last"], default="last")
    p.add_argument("--expert", action="store_true", help="the scripted expert instead of a run")
    p.add_argument("--env", default=None, help="preset (with --expert; default: the run's)")
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--greedy", action="store_true", help="argmax actions for the policy")
    p.add_argument("--strip", default=None, help="also write a PNG strip of the first lost episode")
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.expert and not args.env:
        p.error("--expert needs --env")
    if not args.expert and not args.run:
        p.error("pass --run RUN_DIR or --expert --env PRESET")
    torch.manual_seed(args.seed)
    policy, env, base, name = _policy_and_env(args)
    frames = {} if args.strip else None
    out = diagnose(policy, env, base, greedy=args.greedy, frames=frames)
    if args.strip:
        out["strip_env"] = save_strip(frames, out["won"], args.strip)
        print(f"# strip: {args.strip}")
    out["policy"] = name
    keys = [k for k in out if k not in ("policy", "won", "strip_env")]
    print(" ".join(f"{k}={out[k]:.3g}" for k in keys), f"| {name}")
    print("# reproduce: python benchmarks/fc_diagnostics.py " + " ".join(sys.argv[1:]))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
