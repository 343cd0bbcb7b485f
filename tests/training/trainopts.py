"""Tiny training budgets shared by the training tests."""

TINY = dict(iterations=2, num_envs=8, frames_per_batch=128, eval_every=1, eval_episodes=4, demo_timesteps=300,
            segments_per_minibatch=4, checkpoint_every=1)


def rollout_segments(tr):
    """One collected iteration of a solo trainer, rewarded and with advantages, cut as ``_update_policy`` cuts
    it: ``[n_segments, segment_len]``."""
    import torch

    data = tr.collector.rollout().unsqueeze(0)  # the trainer's [S, E, T] layout, one seed
    tr._rewards(data)
    data = data[0]
    with torch.no_grad():
        tr.loss.compute_advantage(data)
    E, T = data.shape
    L = tr.cfg.segment_len
    return data.exclude("next").reshape(E, T // L, L).reshape(-1, L)


def kill_after(trainer, monkeypatch, iteration: int) -> None:
    """Make ``trainer.run()`` raise KeyboardInterrupt in iteration ``iteration + 1``, after iteration
    ``iteration``'s checkpoint (a killed run)."""
    original = trainer.train_iteration

    def dies():
        if trainer.iteration == iteration:
            raise KeyboardInterrupt
        return original()

    monkeypatch.setattr(trainer, "train_iteration", dies)


def kill_in_bc_epoch(trainer, monkeypatch, epoch: int) -> None:
    """Make ``trainer.run()`` raise KeyboardInterrupt in BC pretraining epoch ``epoch`` (1-based), after the
    checkpoint of the epoch before."""
    original, calls = trainer._bc_epoch, []

    def dies():
        calls.append(1)
        if len(calls) == epoch:
            raise KeyboardInterrupt
        return original()

    monkeypatch.setattr(trainer, "_bc_epoch", dies)
