"""Tiny training budgets shared by the training tests."""

TINY = dict(iterations=2, num_envs=8, frames_per_batch=128, eval_every=1, eval_episodes=4, demo_timesteps=300,
            segments_per_minibatch=4, checkpoint_every=1)
