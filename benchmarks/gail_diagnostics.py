"""How much of a trained GAIL discriminator's reward depends on the *action* (issue 14).

The GAIL reward ``log D(o, a_i)`` can only teach agent i which action to take where D's output changes with
``a_i``. A discriminator that separates expert from policy data by the observations alone (where the teams
are, how many cells burn) gives every action in a state the same reward, and PPO then has only the slow
signal of state visitation to follow. This script loads the discriminator of a run's checkpoint and, on
the expert demonstrations the run trained on, replaces one agent's action at a time by every action of its
class, keeping everything else fixed. Per class it prints:

* ``D(expert)``: mean D on the demonstrations as they are;
* ``D(uniform a_i)``: mean D with agent i's action replaced by each action in turn (uniform over actions);
* ``spread``: mean over samples of ``max_a log D - min_a log D`` (how far apart the best and the worst
  action's rewards are, in nats; 0 means the reward ignores the action);
* ``top-1``: share of samples where the expert's own action gets the highest D (chance: 1 / n_actions).

With env messages (``ma-gail``) only the move / douse action is replaced; the message stays the expert's.
The action is set for every agent of the class at once. For the decentralized and mixed discriminators,
whose agent-i logit reads only ``a_i``, that is each agent's action in turn. For the centralized one,
whose single logit reads every action, it is the whole class's; the two coincide for a class of one agent
(the action agent of fc-5x5).

Usage::

    python benchmarks/gail_diagnostics.py --run runs/study5/fc-5x5/mixture-no-bc/seed_0 [--checkpoint last]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from mixture.envs import resolve
from mixture.modules.discriminator import make_discriminator
from mixture.training.checkpoint import load_checkpoint
from mixture.training.config import TrainConfig
from mixture.training.trainer import env_overrides, obtain_demos


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True, help="a run directory (holds config.json and checkpoints/)")
    p.add_argument("--checkpoint", default="last", choices=("last", "best"))
    p.add_argument("--samples", type=int, default=4000, help="expert transitions to use (the first N)")
    args = p.parse_args()
    torch.set_num_threads(1)
    run = Path(args.run)
    cfg = TrainConfig.from_json((run / "config.json").read_text())
    overrides = env_overrides(cfg)
    env_cfg = resolve(cfg.env, **overrides)
    disc = make_discriminator(env_cfg, cfg.discriminator, cfg.discriminator_width, shuffle=False)
    state = load_checkpoint(run / "checkpoints" / f"{args.checkpoint}.pt")
    prefix = "disc.discriminator."
    disc.load_state_dict({k[len(prefix) :]: v for k, v in state["loss"].items() if k.startswith(prefix)})
    disc.eval()
    demos = obtain_demos(cfg, overrides)[: args.samples]
    spec = disc.spec
    out = {"run": str(run), "checkpoint": args.checkpoint, "iteration": state["iteration"], "groups": {}}
    with torch.no_grad():
        base = disc.logits(disc.features(demos))
        for g in spec.groups:
            n_act = spec.n_actions[g]
            z0 = base[g].squeeze(-1)  # [N, n_g]
            logd = torch.nn.functional.logsigmoid
            per_action = []  # [A] of [N, n_g]
            for a in range(n_act):
                td = demos.clone(False)
                td.set((g, "action"), torch.full_like(demos[g, "action"], a))
                per_action.append(disc.logits(disc.features(td))[g].squeeze(-1))
            z = torch.stack(per_action, 0)  # [A, N, n_g]
            lz = logd(z)
            expert_a = demos[g, "action"].long()
            top1 = (z.argmax(0) == expert_a).float().mean().item()
            out["groups"][g] = {
                "n_actions": n_act,
                "d_expert": torch.sigmoid(z0).mean().item(),
                "d_uniform_action": torch.sigmoid(z).mean().item(),
                "spread_nats": (lz.max(0).values - lz.min(0).values).mean().item(),
                "top1_expert_action": top1,
                "chance": 1.0 / n_act,
            }
    print(json.dumps(out, indent=2))
    print(f"# command: python benchmarks/gail_diagnostics.py --run {args.run} --checkpoint {args.checkpoint}")


if __name__ == "__main__":
    main()
