"""Wildfire statistics with nobody extinguishing vs the original code's measurements
(docs/original.md#wildfire-model)."""

import pytest
import torch

from mixture.envs import make

ORIGINAL = {  # the original's mean burning cells after 1/5/10/20/40/80 steps
    "fc-5x5": [1.8, 3.5, 4.8, 6.1, 7.9, 9.7],
    "fc-10x10": [1.8, 3.8, 5.8, 8.6, 12.3, 16.9],
    "fc-20x20": [1.9, 4.1, 6.4, 9.8, 14.9, 21.5],
}


@pytest.mark.parametrize("preset", list(ORIGINAL))
def test_mean_burning_cells_within_10_percent(preset):
    B = 2000
    env = make(preset, num_envs=B, seed=11)
    td = env.reset()
    means = []
    for _ in range(80):
        for g, n in zip(env.groups, env.sizes):
            td.set((g, "action"), torch.full((B, n), 4))  # everyone stays: nobody extinguishes
        td = env.step(td)["next"]
        means.append(td["num_burning"].float().mean().item())
    got = [means[t - 1] for t in (1, 5, 10, 20, 40, 80)]
    for g, ref in zip(got, ORIGINAL[preset]):
        assert abs(g / ref - 1) < 0.10, (got, ORIGINAL[preset])
