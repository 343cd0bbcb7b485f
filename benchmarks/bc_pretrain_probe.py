"""Why does PPO unlearn a BC-pretrained policy? fig9's BC-pretraining arm with one thing changed.

fig9's ``mixture-bc-pretrain`` arm (``--bc offline``: 50 BC epochs, then GAIL / PPO with no BC term) on
fc-10x10 reaches 43.29 steps after its BC epochs and ends at the 80-step cap (docs/results.md). This probe
re-runs the arm's seed, at the paper profile, for a few iterations with

* ``--warmup K``: the first K PPO iterations fit only the critic (``critic_warmup_iterations``), the
  pretrained policy frozen, so the first policy update sees a critic fit to its returns;
* ``--ppo-lr LR``: every PPO update at learning rate LR (the BC epochs keep the arm's rate);

and prints, per iteration, the evaluation (every ``--eval-every``), the critic loss, PPO's KL and clip
fraction and the discriminator's D(policy). Same seed, same config otherwise: with neither flag it
reproduces the study run's first iterations (its metrics.csv).

    python benchmarks/bc_pretrain_probe.py --warmup 5 --iterations 30 --out runs/probe/warmup5
    python benchmarks/bc_pretrain_probe.py --ppo-lr 1e-4 --iterations 30 --out runs/probe/lr1e-4

~11 min of one core each on fc-10x10 (2026-12-25).
"""

from __future__ import annotations

import argparse
import time

import torch

from mixture.training.config import make_config
from mixture.training.metrics import read_metrics
from mixture.training.trainer import Trainer


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="fc-10x10")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--iterations", type=int, default=30)
    p.add_argument("--eval-every", type=int, default=5)
    p.add_argument("--bc-pretrain-epochs", type=int, default=50, help="fig9's 50")
    p.add_argument("--warmup", type=int, default=0, help="critic-only PPO iterations first (0)")
    p.add_argument("--ppo-lr", type=float, default=None, help="learning rate of the PPO updates (the arm's)")
    p.add_argument("--out", required=True)
    a = p.parse_args()
    torch.set_num_threads(1)
    cfg = make_config(a.env, "mixture", seed=a.seed, bc="offline", bc_pretrain_epochs=a.bc_pretrain_epochs,
                      iterations=a.iterations, eval_every=a.eval_every, checkpoint_every=a.iterations,
                      critic_warmup_iterations=a.warmup)
    tr = Trainer(cfg, a.out)
    if a.ppo_lr is not None:
        update = tr._update_policy

        def update_at_lr(data):  # after the BC epochs (they step the same optimiser, at cfg.lr)
            for group in tr.optim.param_groups:
                group["lr"] = a.ppo_lr
            return update(data)

        tr._update_policy = update_at_lr
    t0 = time.perf_counter()
    tr.run()
    print(f"{a.env} seed {a.seed}, BC pretraining {a.bc_pretrain_epochs} epochs, critic warm-up {a.warmup}, "
          f"PPO lr {a.ppo_lr if a.ppo_lr is not None else cfg.lr}: {time.perf_counter() - t0:.0f} s")
    print("iteration  episode_len  critic_loss  kl_approx  clip_fraction  d_policy")
    for r in read_metrics(f"{a.out}/metrics.csv"):
        if "pretrain_episode_len_mean" in r:
            print(f"{'BC only':>9}  {r['pretrain_episode_len_mean']:11.2f}")
        ev = f"{r['episode_len_mean']:11.2f}" if "episode_len_mean" in r else " " * 11
        if r["iteration"] == 0:
            print(f"{0:9d}  {ev}")
            continue
        print(f"{r['iteration']:9d}  {ev}  {r['loss_critic']:11.3f}  {r['kl_approx']:9.3f}  "
              f"{r['clip_fraction']:13.3f}  {r['d_policy']:8.3f}")


if __name__ == "__main__":
    main()
