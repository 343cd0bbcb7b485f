"""Does a run's policy fit its demonstrations better than fresh ones? BC loss on its demos vs held-out ones.

    python benchmarks/bc_heldout.py --run runs/hard/fc20_paper_s0 [--checkpoints best last]

For each checkpoint of ``--run``: the behaviour-cloning loss (``BCLoss``, the online term ``loss_bc`` of
training: per group, the agent-mean of ``-log pi(a_expert | history)`` over real steps, summed over groups)
on every segment of

* ``train``: the run's own demonstration set (the cached expert set of ``mixture train``, or ``--demos``);
* ``heldout``: a fresh expert set of ``--heldout-steps`` steps (default 10,000) of the same preset generated
  with ``--heldout-seed`` (default ``HELDOUT_DEMO_SEED`` of ``mixture train --bc-heldout-steps``: env
  streams far from the training set's, other expert rolls), which the policy never saw; the training
  set is scored on as many segments (its first episodes), so both estimates cost the same.

Segments start from a zero hidden state, as the online BC minibatches do. A gap ``heldout - train`` that grows
from checkpoint to checkpoint while the training loss falls is what overfitting the demonstrations looks like;
the same gap on a run that plays well is the control. ``--per-group`` adds each group's NLL per agent-step
(``loss_bc`` is the sum over agents), and on an env with the own-cell label (``--own-fire-coef`` runs) the
split by whether the agent's cell burns: which agents' decisions the policy fails to imitate. Prints one row
per checkpoint and a last JSON line.
"""

from __future__ import annotations

import argparse
import json

import torch


@torch.no_grad()
def bc_nll(bc_loss, segments, chunk: int = 256) -> float:
    """Mean ``loss_bc`` over ``segments`` ``[n_seg, L]``, each chunk weighted by its real steps."""
    from mixture.data.segments import MASK_KEY

    total, weight = 0.0, 0
    for i in range(0, segments.shape[0], chunk):
        part = segments[i:i + chunk]
        w = int(part.get(MASK_KEY).sum())
        total += float(bc_loss(part)["loss_bc"]) * w
        weight += w
    return total / max(weight, 1)


@torch.no_grad()
def nll_by_group(policy, segments, chunk: int = 256) -> dict:
    """Mean ``-log pi(a_expert | history)`` per agent-step of each group over the real steps of
    ``segments``, in nats (``loss_bc`` is about the sum over agents of these); with the env's own-cell
    label ``(g, "own_cell_fire")`` also ``<g>|burning`` / ``<g>|clear``: the same split by whether the
    agent's cell burns."""
    from torchrl.modules import set_recurrent_mode

    from mixture.data.segments import MASK_KEY

    sums: dict[str, float] = {}
    counts: dict[str, float] = {}

    def add(name, nll, weight):
        sums[name] = sums.get(name, 0.0) + float((nll * weight).sum())
        counts[name] = counts.get(name, 0.0) + float(weight.sum())

    for i in range(0, segments.shape[0], chunk):
        part = segments[i:i + chunk]
        mask = part.get(MASK_KEY).float()  # [B, T]
        with set_recurrent_mode(True):  # as inside the loss's forward: the GRU runs over the segment
            evaluated = policy.evaluate(part.copy())
        for g, (lp, _) in policy.log_prob(evaluated, part).items():
            w = mask.unsqueeze(-1).expand_as(lp)  # [B, T, n_g]
            add(g, -lp, w)
            label = part.get((g, "own_cell_fire"), None)
            if label is not None:
                burning = label.reshape(lp.shape).float()
                add(f"{g}|burning", -lp, w * burning)
                add(f"{g}|clear", -lp, w * (1 - burning))
    return {k: sums[k] / max(counts[k], 1.0) for k in sums}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", required=True)
    p.add_argument("--checkpoints", nargs="+", default=["best", "last"])
    p.add_argument("--heldout-seed", type=int, default=None)
    p.add_argument("--heldout-steps", type=int, default=10_000)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--per-group", action="store_true",
                   help="also each group's NLL per agent-step (with the own-cell label, split by whether "
                   "the agent's cell burns)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)

    from mixture.data.segments import split_segments
    from mixture.objectives import BCLoss
    from mixture.training.trainer import HELDOUT_DEMO_SEED, env_overrides, load_run, obtain_demos

    if args.heldout_seed is None:
        args.heldout_seed = HELDOUT_DEMO_SEED

    cfg, policy, _ = load_run(args.run, args.checkpoints[0])
    if cfg.demos:
        raise SystemExit("--run trained on a --demos set: no expert generator to draw a held-out set from")
    over = env_overrides(cfg)
    quiet = lambda *a: None  # noqa: E731
    train = obtain_demos(cfg, over, log=quiet)  # the run's cached expert set
    held = obtain_demos(cfg, over, log=quiet, timesteps=args.heldout_steps, seed=args.heldout_seed)
    seg_len = cfg.bc_segment_len or cfg.segment_len
    held_segs = split_segments(held, seg_len)
    train_segs = split_segments(train, seg_len)
    sets = {"train": train_segs[:held_segs.shape[0]], "heldout": held_segs}
    rows = []
    print(f"{args.run}: {cfg.env} {cfg.algo}, {cfg.demo_timesteps} demo steps, segments of {seg_len}")
    print(f"{'checkpoint':>10} {'frames':>9} {'train':>7} {'heldout':>8} {'gap':>6}")
    for which in args.checkpoints:
        _, policy, state = load_run(args.run, which)
        policy.eval()
        loss = BCLoss(policy)
        row = {"checkpoint": which, "iteration": state.get("iteration"), "frames": state.get("frames"),
               "eval_at_checkpoint": (state.get("last_eval") or {}).get("episode_len_mean")}
        for name, segs in sets.items():
            row[name] = bc_nll(loss, segs)
        row["gap"] = row["heldout"] - row["train"]
        if args.per_group:
            for name, segs in sets.items():
                row[f"{name}_by_group"] = nll_by_group(policy, segs)
        rows.append(row)
        print(f"{which:>10} {row['frames']:>9} {row['train']:7.3f} {row['heldout']:8.3f} {row['gap']:6.3f}")
        if args.per_group:
            for name in sets:
                print(f"{'':>10} {name} per agent-step: " + ", ".join(
                    f"{g} {v:.3f}" for g, v in row[f"{name}_by_group"].items()))
    out = {"benchmark": "bc_heldout", "run": args.run, "env": cfg.env, "heldout_seed": args.heldout_seed,
           "heldout_steps": args.heldout_steps, "segments": held_segs.shape[0],
           "demo_timesteps": cfg.demo_timesteps, "rows": rows}
    print(json.dumps(out))
    print(f"# reproduce: python benchmarks/bc_heldout.py --run {args.run} --checkpoints "
          f"{' '.join(args.checkpoints)} --heldout-seed {args.heldout_seed} "
          f"--heldout-steps {args.heldout_steps}{' --per-group' if args.per_group else ''}")
    return out


if __name__ == "__main__":
    main()
