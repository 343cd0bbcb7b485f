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
def diagnose(policy, env, base, greedy: bool = False) -> dict:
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
    finished = torch.zeros(B, dtype=torch.bool)
    length = torch.full((B,), T)
    won = torch.zeros(B, dtype=torch.bool)
    mode = ExplorationType.DETERMINISTIC if greedy else ExplorationType.RANDOM
    with set_exploration_type(mode), set_interaction_type(mode):
        td = env.reset()
        for t in range(T):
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
        "burning_end": burning_end.mean().item(),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", default=None, help="a run directory (its policy)")
    p.add_argument("--checkpoint", choices=["best", "last"], default="last")
    p.add_argument("--expert", action="store_true", help="the scripted expert instead of a run")
    p.add_argument("--env", default=None, help="preset (with --expert; default: the run's)")
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--greedy", action="store_true", help="argmax actions for the policy")
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.expert and not args.env:
        p.error("--expert needs --env")
    if not args.expert and not args.run:
        p.error("pass --run RUN_DIR or --expert --env PRESET")
    torch.manual_seed(args.seed)
    policy, env, base, name = _policy_and_env(args)
    out = diagnose(policy, env, base, greedy=args.greedy)
    out["policy"] = name
    keys = [k for k in out if k != "policy"]
    print(" ".join(f"{k}={out[k]:.3g}" for k in keys), f"| {name}")
    print("# reproduce: python benchmarks/fc_diagnostics.py " + " ".join(sys.argv[1:]))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
