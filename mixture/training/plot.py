"""Training curves in steps-to-finish, like the paper's Figure 6: one line per (env, algorithm) with the
bootstrapped IQM band across seeds, and the expert (dotted) and the original's BC+DC (dashed) references."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from mixture.training.metrics import read_metrics
from mixture.training.stats import bootstrap_iqm

#: BC+DC episode lengths of the original (hard-coded in its plot script, docs/original.md#methods).
BC_DC_REFERENCE = {
    "pp-5x5": 11.58, "pcp-5x5": 14.93, "fc-5x5": 38.25,
    "pp-10x10": 19.70, "pcp-10x10": 62.43, "fc-10x10": 52.68,
    "pp-20x20": 44.31, "pcp-20x20": 80.00, "fc-20x20": 73.87,
}
#: Paper Table 3 (expert heuristics).
EXPERT_REFERENCE = {
    "pp-5x5": 8.573, "pp-10x10": 12.221, "pp-20x20": 24.915,
    "pcp-5x5": 9.677, "pcp-10x10": 14.763, "pcp-20x20": 27.701,
    "fc-5x5": 14.439, "fc-10x10": 16.160, "fc-20x20": 24.213,
}


def _curves(run_dirs, labels=None):
    """``{(env, label): [(frames, episode_len_mean), ...]}``, one entry per run; ``label`` is the run's
    entry of ``labels`` or, where that is None (or no labels are given), its algorithm."""
    groups = defaultdict(list)
    labels = [None] * len(run_dirs) if labels is None else list(labels)
    if len(labels) != len(run_dirs):
        raise ValueError(f"{len(labels)} labels for {len(run_dirs)} run directories")
    for d, label in zip(run_dirs, labels):
        d = Path(d)
        cfg = json.loads((d / "config.json").read_text())
        rows = [r for r in read_metrics(d / "metrics.csv") if "episode_len_mean" in r]
        groups[(cfg["env"], label or cfg["algo"])].append(([r["frames"] for r in rows],
                                                           [r["episode_len_mean"] for r in rows]))
    return groups


def plot_runs(run_dirs, out: str | Path, labels=None) -> Path:
    """Write a PNG of every run's evaluation curve to ``out``; runs of the same env and label (by default
    the algorithm; ``labels``: one per run directory, None for the default) are pooled into an IQM line
    with a 95 % bootstrap band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = _curves(run_dirs, labels)
    envs = sorted({e for e, _ in groups})
    fig, axes = plt.subplots(1, len(envs), figsize=(5 * len(envs), 3.6), squeeze=False)
    for ax, env in zip(axes[0], envs):
        for (e, algo), runs in sorted(groups.items()):
            if e != env:
                continue
            n = min(len(f) for f, _ in runs)
            frames = np.asarray(runs[0][0][:n], dtype=float)
            values = np.asarray([v[:n] for _, v in runs], dtype=float)
            lo, mid, hi = bootstrap_iqm(values)
            label = f"{algo} ({len(runs)} seed{'s' if len(runs) > 1 else ''})"
            ax.plot(frames, mid, label=label)
            if len(runs) > 1:
                ax.fill_between(frames, lo, hi, alpha=0.25)
        if env in EXPERT_REFERENCE:
            ax.axhline(EXPERT_REFERENCE[env], color="k", ls=":", lw=1, label="expert (Table 3)")
        if env in BC_DC_REFERENCE:
            ax.axhline(BC_DC_REFERENCE[env], color="gray", ls="--", lw=1, label="BC+DC (original)")
        ax.set_title(env)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("steps to finish (lower is better)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
