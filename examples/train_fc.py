"""MixTURE on FireCommander, composed by hand from the library's parts: the paper's Algorithm 1 in code.

    python examples/train_fc.py --env fc-5x5 --iterations 50

Read it top to bottom: expert demonstrations in TorchRL replay buffers -> modules (recurrent per-class
policy with attention communication, centralised critic, mixed discriminator, MIM decoder) -> one
MixTURELoss -> a TorchRL Collector over the batched env -> per iteration: GAIL rewards, discriminator
update, PPO + BC + MIM.

`mixture train` (mixture/training/trainer.py) implements the same algorithm with the paper's
per-difficulty defaults, checkpoints, resume, logging and evaluation; it draws its samples in its own
order (its figures and this script's are not the same numbers) and is the one the docs' results come from.
"""

from __future__ import annotations

import argparse
import time

import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer
from torchrl.envs import Compose, InitTracker, TransformedEnv

from mixture.data import generate_demos
from mixture.data.segments import segment_buffer
from mixture.envs import make
from mixture.modules import (
    GAILReward,
    RewardNormalizer,
    make_critic,
    make_discriminator,
    make_mim_decoder,
    make_policy,
)
from mixture.objectives import DiscriminatorLoss, MixTURELoss
from mixture.training.evaluation import evaluate, make_policy_env

p = argparse.ArgumentParser()
p.add_argument("--env", default="fc-5x5")
p.add_argument("--iterations", type=int, default=50)
p.add_argument("--seed", type=int, default=0)
p.add_argument("--width", type=int, default=64)  # 64 on 5x5, 256 on 10x10 / 20x20
p.add_argument("--lr", type=float, default=1e-3)
p.add_argument("--bc-coef", type=float, default=0.1)
p.add_argument("--mim-coef", type=float, default=0.1)
p.add_argument("--num-envs", type=int, default=64)
p.add_argument("--frames-per-batch", type=int, default=4096)
p.add_argument("--segments-per-minibatch", type=int, default=8)
p.add_argument("--demo-timesteps", type=int, default=10_000)
args = p.parse_args()
if args.num_envs < 1 or args.frames_per_batch % (8 * args.num_envs):  # whole 8-step segments per env
    p.error(f"--frames-per-batch must be a multiple of 8 x --num-envs = {8 * max(args.num_envs, 1)}; "
            f"got {args.frames_per_batch}")

torch.set_num_threads(1)  # tiny tensors: one thread is faster than two on this kind of machine
torch.manual_seed(args.seed)
gen = torch.Generator().manual_seed(args.seed)

# 1. Expert trajectories (Algorithm 1, line 1): the scripted FireCommander expert, 10k steps, in two
#    replay buffers drawn without replacement: transitions for the discriminator, 8-step segments for BC.
demos = generate_demos(args.env, args.demo_timesteps, seed=0)  # flat [T] TensorDict, the env's key layout
env_cfg = make(args.env).config
mb = args.segments_per_minibatch
bc_buffer = segment_buffer(demos, 8, batch_size=mb, drop_last=True, seed=args.seed)  # [mb, 8] samples
print(f"{demos.shape[0]} expert steps, {len(bc_buffer)} BC segments")

# 2. Per-class policies and discriminators (line 1): one set of parameters per agent class.
policy = make_policy(env_cfg, args.width, comm="attention")  # encoder+GRU -> attention comm -> heads
critic = make_critic(env_cfg, args.width)  # centralised: all observations + other agents' actions
discriminator = make_discriminator(env_cfg, "mixed")  # D(o_1..o_n, a_i), one net per class
mim = make_mim_decoder(env_cfg, args.width, "attention")  # reconstructs h_i from the others' messages
loss = MixTURELoss(policy, critic, discriminator, mim, bc_coef=args.bc_coef, mim_coef=args.mim_coef,
                   discriminator_coef=0.0)  # D has its own schedule and optimiser below
gail_reward, normalize = GAILReward(discriminator), RewardNormalizer(env_cfg)
optim, d_optim = loss.make_optimizers(lr=args.lr, discriminator_lr=1e-3)  # D: its own Adam
d_loss = DiscriminatorLoss(discriminator)
expert_buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(demos.shape[0]), batch_size=128,
                                       sampler=SamplerWithoutReplacement(drop_last=True))
expert_buffer.set_rng(torch.Generator().manual_seed(args.seed))
expert_buffer.extend(demos.select(*discriminator.in_keys))

# 3. A batched env and a TorchRL collector (line 4): num_envs episodes at once, hidden states primed.
env = TransformedEnv(make(args.env, num_envs=args.num_envs, seed=args.seed),
                     Compose(InitTracker(), policy.make_tensordict_primer()))
collector = Collector(env, policy, frames_per_batch=args.frames_per_batch,
                      total_frames=-1, auto_register_policy_transforms=False)
eval_env = make_policy_env(args.env, 100, seed=10_000, primers=[policy.make_tensordict_primer()])

for it in range(1, args.iterations + 1):
    t0 = time.perf_counter()
    data = collector.rollout()  # [num_envs, T]: observations, actions, log-probs, hidden states, "next"

    # 4. Rewards from the discriminator (line 6): r = log D, normalised by the running std of returns.
    with torch.no_grad():
        normalize(gail_reward(data))

    # 5. Train D to tell expert from policy transitions (line 8, eq. 1): 128 + 128 per step.
    flat = data.select(*discriminator.in_keys).reshape(-1)
    perm = torch.randperm(flat.shape[0], generator=gen)
    for k in range(flat.shape[0] // 128):
        out = d_loss(flat[perm[k * 128 : (k + 1) * 128]], expert_buffer.sample())
        d_optim.zero_grad()
        out["loss_discriminator"].backward()
        d_optim.step()

    # 6. Update the policies with objective (4) (line 7): PPO + lambda_BC * BC + lambda_MIM * MIM,
    #    3 epochs over 8-step segments that start from their stored hidden states (T-BPTT).
    E, T = data.shape
    for _epoch in range(3):
        with torch.no_grad():
            loss.compute_advantage(data)  # GAE(0.99, 0.5) with the current critic
        segments = data.exclude("next").reshape(E, T // 8, 8).reshape(-1, 8)
        order = torch.randperm(segments.shape[0], generator=gen)
        for k in range(segments.shape[0] // mb):
            batch = segments[order[k * mb : (k + 1) * mb]]
            out = loss(batch, expert=bc_buffer.sample())
            # every loss_* term present (a coefficient at 0 removes its term): PPO, critic, BC, MIM
            total = sum(v for key, v in out.items() if key.startswith("loss_"))
            optim.zero_grad()
            total.backward()
            torch.nn.utils.clip_grad_norm_(loss.policy_parameters(), 5.0)
            optim.step()

    fps = data.numel() / (time.perf_counter() - t0)
    line = f"iteration {it:4d}  frames {it * data.numel():8d}  {fps:7.0f} env-steps/s"
    if it % 10 == 0 or it == args.iterations:
        result = evaluate(policy, eval_env)  # 100 episodes, sampled actions, failure = max steps
        line += f"  steps-to-finish {result['episode_len_mean']:.2f}  success {result['success_rate']:.2f}"
    print(line, flush=True)
