"""How much noise two critic calls (two within-class orders) put into GAE, as PPOLoss did before session 36.

    python benchmarks/gae_two_orders.py [--env pp-5x5] [--iterations 10]

Trains MixTURE (paper profile, 1 thread) for a few iterations, collects one rollout and computes its
advantages twice: as ``PPOLoss.compute_advantage`` does (``V(s_t)`` and ``V(s_{t+1})`` from one critic call,
one within-class order) and as it did before (a second call for ``V(s_{t+1})``, another order). Prints, per
group, the std of the advantages and of the difference; 0 for a group whose critic has no class of two or
more agents to shuffle.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile

import torch
from torchrl.objectives.value.functional import generalized_advantage_estimate

from mixture.cli import build_parser
from mixture.cli.train import config_from_args
from mixture.training.trainer import Trainer


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="pp-5x5")
    p.add_argument("--iterations", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    torch.set_num_threads(1)
    argv = ["train", "--env", args.env, "--iterations", str(args.iterations + 1), "--seed", str(args.seed),
            "--eval-every", str(10**6), "--eval-episodes", "8"]
    cfg, _ = config_from_args(build_parser().parse_args(argv))
    cfg = dataclasses.replace(cfg, checkpoint_every=10**6)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        tr = Trainer(cfg, tmp, progress=False)
        for _ in range(args.iterations):
            tr.train_iteration()
            tr.iteration += 1
        torch.set_grad_enabled(False)
        data = tr.collector.rollout()
        ppo = tr.loss.ppo
        one_call = ppo.compute_advantage(data.clone())
        keys = ppo.tensor_keys
        nxt = ppo._next_critic_input(data)  # what compute_advantage evaluates at s_{t+1}
        v_now = ppo.critic(ppo._critic_input(data, "gae_two_orders"))
        v_next = ppo.critic(nxt)  # the second call: another within-class order
        for g in ppo.spec.groups:
            value, next_value = v_now[g, "state_value"], v_next[g, "state_value"]
            done = ppo._flag(data, g, keys.done, value.shape)
            terminated = ppo._flag(data, g, keys.terminated, value.shape)
            reward = data["next", g, keys.reward].to(value.dtype)
            t = lambda x: x.movedim(-3, -2)  # noqa: E731
            two, _ = generalized_advantage_estimate(ppo.gamma, ppo.lmbda, t(value), t(next_value), t(reward),
                                                    t(done), t(terminated))
            two = two.movedim(-2, -3)
            adv = one_call[g, "advantage"]
            diff = (two - adv).std().item()
            out[g] = {"std_advantage": adv.std().item(), "std_difference": diff,
                      "relative": diff / adv.std().item()}
            print(f"{args.env} after {args.iterations} iterations, group {g}: std(A) {adv.std():.4f}, "
                  f"std(A two calls - A one call) {diff:.4f} ({diff / adv.std():.1%} of std(A))")
    print("# reproduce: python benchmarks/gae_two_orders.py " + " ".join(sys.argv[1:]))
    print(json.dumps({"benchmark": "gae_two_orders", "env": args.env, "iterations": args.iterations,
                      "seed": args.seed, "groups": out}))


if __name__ == "__main__":
    main()
