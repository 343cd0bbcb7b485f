"""TorchRL's multi-agent PPO recipe (its MARL tutorial) on mixture's envs, with the env reward.

    python examples/mappo_torchrl.py --env pp-5x5 --frames 612000 --out runs/mappo_pp5
    python examples/mappo_torchrl.py --env fc-5x5 --frames 612000 --out runs/mappo_fc5
    mixture plot runs/mappo_pp5 runs/marl_pp5 --out curves.png    # next to `mixture train` runs

The parts are the tutorial's: per group a `MultiAgentMLP` policy (decentralised, shared parameters) in a
`ProbabilisticActor`, a `MultiAgentMLP` critic centralised over the group (MAPPO), one `ClipPPOLoss` per group
with `GAE` on the group's keys, a `Collector`, `RewardSum`; the hyper-parameters are the tutorial's but the
discount (0.99, the paper's and the `marl` baseline's, for the 0.9 of its 100-step navigation task). Nothing
is adapted to the env but its name: groups, agent counts, observation sizes and action counts all come from
`env.group_map` and the specs, so any multi-group TorchRL env with discrete actions runs unchanged.
`--comm-size M` turns the env's message channel on and folds it into one joint action per group
(`JointMessageAction`), as a client that expects one action per group needs.

Every `--eval-every` iterations: `--eval-episodes` episodes (sampled actions) in a separate batched env, the
mean steps-to-finish (a failure counts as the time limit) and the success rate, as `mixture train` reports.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torch.distributions import Categorical
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from mixture.envs import JointMessageAction, make


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="pp-5x5", help="preset name (`mixture envs`)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=60_000, help="total env frames (tutorial: 10 x 6000)")
    p.add_argument("--frames-per-batch", type=int, default=6000)
    p.add_argument("--num-envs", type=int, default=None, help="default: frames-per-batch // max_steps")
    p.add_argument("--epochs", type=int, default=30, help="PPO epochs per batch")
    p.add_argument("--minibatch", type=int, default=400, help="transitions per minibatch")
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--max-grad-norm", type=float, default=1.0)
    p.add_argument("--clip", type=float, default=0.2)
    p.add_argument("--gamma", type=float, default=0.99, help="0.99 as mixture's baselines (tutorial: 0.9)")
    p.add_argument("--lmbda", type=float, default=0.9)
    p.add_argument("--entropy", type=float, default=1e-4)
    p.add_argument("--width", type=int, default=256)
    p.add_argument("--comm-size", type=int, default=0, help="messages (0: none), folded into the action")
    p.add_argument("--eval-every", type=int, default=5, help="iterations between evaluations (0: at the end)")
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", type=Path, default=None,
                   help="run folder: metrics.csv (a row per evaluation), config.json, as `mixture train`")
    return p.parse_args(argv)


def make_env(args: argparse.Namespace, num_envs: int, seed: int) -> TransformedEnv:
    """The batched env, messages folded into the actions with ``--comm-size``, episode returns tracked."""
    comm = {"comm_size": args.comm_size} if args.comm_size else {}
    env = make(args.env, num_envs=num_envs, seed=seed, **comm)
    env = TransformedEnv(env, JointMessageAction()) if args.comm_size else TransformedEnv(env)
    env.append_transform(RewardSum(in_keys=[(g, "reward") for g in env.group_map],
                                   out_keys=[(g, "episode_reward") for g in env.group_map]))
    return env


@torch.no_grad()
def evaluate(policy: TensorDictSequential, env: TransformedEnv, max_steps: int) -> dict[str, float]:
    """Each env's first episode: mean steps-to-finish (a failure counts as ``max_steps``) and success rate."""
    with set_exploration_type(ExplorationType.RANDOM):
        roll = env.rollout(max_steps, policy, break_when_any_done=False)  # [E, T]
    done = roll["next", "done"][..., 0]
    first = done.float().argmax(dim=1)  # index of each env's first done
    finished = done.any(dim=1)
    length = torch.where(finished, first + 1, torch.full_like(first, max_steps)).float()
    won = roll["next", "won"][..., 0].gather(1, first[:, None])[:, 0] & finished
    return {"episode_len_mean": length.mean().item(), "success_rate": won.float().mean().item()}


def main(argv: list[str] | None = None) -> dict[str, float]:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)

    # ---------------------------------------------------------------- env
    max_steps = make(args.env).config.max_steps
    num_envs = args.num_envs or max(1, args.frames_per_batch // max_steps)
    env = make_env(args, num_envs, args.seed)
    eval_env = make_env(args, args.eval_episodes, args.seed + 10_000)

    # ---------------------------------------------------------------- policy and critic, one per group
    actors, critics, losses = {}, {}, nn.ModuleDict()
    for g, agents in env.group_map.items():
        obs_dim = env.observation_spec[g, "observation"].shape[-1]
        n_actions = env.full_action_spec[g, "action"].space.n
        actor_net = MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=n_actions, n_agents=len(agents),
                                  centralized=False, share_params=True, depth=2, num_cells=args.width,
                                  activation_class=nn.Tanh)
        actors[g] = ProbabilisticActor(
            TensorDictModule(actor_net, in_keys=[(g, "observation")], out_keys=[(g, "logits")]),
            spec=env.full_action_spec_unbatched[g, "action"], in_keys={"logits": (g, "logits")},
            out_keys=[(g, "action")], distribution_class=Categorical, return_log_prob=True)
        critic_net = MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=1, n_agents=len(agents),
                                   centralized=True, share_params=True, depth=2, num_cells=args.width,
                                   activation_class=nn.Tanh)  # MAPPO: every agent's value sees the group
        critics[g] = ValueOperator(critic_net, in_keys=[(g, "observation")], out_keys=[(g, "state_value")])

        # ------------------------------------------------------------ loss and GAE on the group's keys
        loss = ClipPPOLoss(actors[g], critics[g], clip_epsilon=args.clip, entropy_coeff=args.entropy,
                           normalize_advantage=False)
        loss.set_keys(reward=(g, "reward"), action=(g, "action"), sample_log_prob=(g, "action_log_prob"),
                      value=(g, "state_value"), advantage=(g, "advantage"), value_target=(g, "value_target"),
                      done=(g, "done"), terminated=(g, "terminated"))
        loss.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=args.lmbda)
        losses[g] = loss
    policy = TensorDictSequential(*actors.values())
    optim = torch.optim.Adam(losses.parameters(), args.lr)

    # ---------------------------------------------------------------- data
    collector = Collector(env, policy, frames_per_batch=args.frames_per_batch, total_frames=args.frames,
                          auto_register_policy_transforms=False)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(args.frames_per_batch),
                                    sampler=SamplerWithoutReplacement(), batch_size=args.minibatch)

    # ---------------------------------------------------------------- training loop
    rows: list[dict] = []
    writer, out = None, None
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        config = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
        config["algo"] = "mappo-torchrl"  # `mixture plot` groups runs by (env, algo)
        (args.out / "config.json").write_text(json.dumps(config, indent=2))
        out = open(args.out / "metrics.csv", "w", newline="")  # noqa: SIM115 - kept open for the whole run
        writer = csv.DictWriter(out, ["iteration", "frames", "train_time_s", "train_return",
                                      "episode_len_mean", "success_rate", "env_steps_per_s"])
        writer.writeheader()

    def log(i: int, frames: int, train_time: float, train_return: float) -> None:
        ev = evaluate(policy, eval_env, max_steps)
        row = {"iteration": i, "frames": frames, "train_time_s": round(train_time, 2),
               "train_return": round(train_return, 4), "episode_len_mean": round(ev["episode_len_mean"], 3),
               "success_rate": round(ev["success_rate"], 3),
               "env_steps_per_s": round(frames / max(train_time, 1e-9), 1)}
        rows.append(row)
        print(f"iter {i:4d}  frames {frames:9,d}  train return {train_return:8.3f}  eval steps-to-finish "
              f"{ev['episode_len_mean']:6.2f}  success {ev['success_rate']:.2f}  "
              f"({frames / max(train_time, 1e-9):,.0f} frames/s)", flush=True)
        if writer is not None:
            writer.writerow(row)
            out.flush()

    n_iters = -(-args.frames // args.frames_per_batch)
    frames, train_time = 0, 0.0
    log(0, 0, 0.0, float("nan"))  # the untrained policy
    tick = time.perf_counter()
    for i, data in enumerate(collector, start=1):  # data: [num_envs, frames_per_batch / num_envs]
        frames += data.numel()
        with torch.no_grad():
            for loss in losses.values():
                loss.value_estimator(data, params=loss.critic_network_params,
                                     target_params=loss.target_critic_network_params)
        buffer.extend(data.reshape(-1))
        for _ in range(args.epochs):
            for _ in range(max(1, data.numel() // args.minibatch)):
                batch = buffer.sample()
                total = 0.0
                for loss in losses.values():
                    terms = loss(batch)
                    total = total + terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
                total.backward()
                nn.utils.clip_grad_norm_(losses.parameters(), args.max_grad_norm)
                optim.step()
                optim.zero_grad()
        collector.update_policy_weights_()
        train_time += time.perf_counter() - tick  # collection + update; evaluation is left out

        # ------------------------------------------------------------ logging
        done = data["next", "done"][..., 0]  # [num_envs, T]
        team_return = sum(data["next", g, "episode_reward"].mean(dim=(-2, -1)) for g in env.group_map)
        train_return = team_return[done].mean().item() if done.any() else float("nan")
        if i == n_iters or (args.eval_every and i % args.eval_every == 0):
            log(i, frames, train_time, train_return)
        tick = time.perf_counter()
    collector.shutdown()
    result = {**rows[-1], "frames_per_s": round(frames / max(train_time, 1e-9), 1)}
    print(f"done: {frames:,} frames, {train_time:.1f} s of training ({result['frames_per_s']:,.0f} "
          f"frames/s); final steps-to-finish {result['episode_len_mean']:.2f}, "
          f"success {result['success_rate']:.2f}")
    if out is not None:
        out.close()
    return result


if __name__ == "__main__":
    main()
