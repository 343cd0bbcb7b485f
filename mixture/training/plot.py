"""Training curves in steps-to-finish, like the paper's Figure 6: one line per (env, algorithm) with the
bootstrapped IQM band across seeds, and the expert (dotted) and the original's BC+DC (dashed) references."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from mixture.errors import InputError
from mixture.training.metrics import read_metrics
from mixture.training.stats import bootstrap_iqm, iqm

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


def env_key(cfg: dict) -> str:
    """The task a run's ``config.json`` trained on: its preset, with its env overrides if any
    (``"fc-5x5 [max_steps=200]"``): runs of different tasks are never pooled as seeds."""
    over = cfg.get("env_overrides") or {}
    return cfg["env"] + (f" [{', '.join(f'{k}={v}' for k, v in sorted(over.items()))}]" if over else "")


def _curves(run_dirs, labels=None):
    """``{(env, label): [(frames, episode_len_mean), ...]}``, one entry per run; ``env`` is the run's
    :func:`env_key`, ``label`` its entry of ``labels`` or, where that is None (or no labels are given), its
    algorithm."""
    groups = defaultdict(list)
    labels = [None] * len(run_dirs) if labels is None else list(labels)
    if len(labels) != len(run_dirs):
        raise ValueError(f"{len(labels)} labels for {len(run_dirs)} run directories")
    for d, label in zip(run_dirs, labels):
        d = Path(d)
        cfg = json.loads((d / "config.json").read_text())
        rows = [r for r in read_metrics(d / "metrics.csv") if "episode_len_mean" in r]
        groups[(env_key(cfg), label or cfg["algo"])].append(([r["frames"] for r in rows],
                                                           [r["episode_len_mean"] for r in rows]))
    return groups


def _aligned(runs) -> tuple[np.ndarray, np.ndarray]:
    """``(frames [T], values [runs, T])`` on the union of the runs' evaluation frames, NaN where a run has
    no evaluation (a run on another evaluation grid, or shorter)."""
    frames = np.unique(np.concatenate([np.asarray(f, dtype=float) for f, _ in runs]))
    values = np.full((len(runs), frames.size), np.nan)
    for k, (f, v) in enumerate(runs):
        values[k, np.searchsorted(frames, np.asarray(f, dtype=float))] = v
    return frames, values


def check_image_path(out: str | Path, flag: str = "--out") -> Path:
    """``out`` as an image file matplotlib can write (its extension names the format), checked before any
    work: a missing or unknown extension is refused naming the allowed ones."""
    from matplotlib.backend_bases import FigureCanvasBase

    out = Path(out)
    kinds = sorted(FigureCanvasBase.get_supported_filetypes())
    suffix = out.suffix.lower().lstrip(".")
    if suffix not in kinds:
        raise InputError(f"{flag}: {str(out)!r} needs an image extension, e.g. curve.png; allowed: "
                         f"{', '.join(kinds)}")
    return out


def unique_runs(run_dirs) -> None:
    """Refuse a run directory given twice (``runs/x`` and ``runs/x/``, or a group beside its own seed): it
    would count as two seeds and narrow the IQM's CI."""
    seen: dict[Path, str] = {}
    for d in run_dirs:
        key = Path(d).resolve()
        if key in seen:
            raise InputError(f"run {str(d)!r} is given twice (also as {seen[key]!r}): each run counts once")
        seen[key] = str(d)


def plot_runs(run_dirs, out: str | Path, labels=None) -> Path:
    """Write a PNG of every run's evaluation curve to ``out``; runs of the same env (and env overrides) and
    label (by default the algorithm; ``labels``: one per run directory, None for the default) are pooled
    into an IQM line with a 95 % bootstrap band, on the union of their evaluation frames (a point is the
    IQM of the runs evaluated there). A method without env frames (BC+DC trains on the demonstrations
    only) is drawn as a horizontal line at the IQM of its runs' final evaluations."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = check_image_path(out)
    unique_runs(run_dirs)
    groups = _curves(run_dirs, labels)
    envs = sorted({e for e, _ in groups})
    fig, axes = plt.subplots(1, len(envs), figsize=(5 * len(envs), 3.6), squeeze=False)
    for ax, env in zip(axes[0], envs):
        for (e, algo), runs in sorted(groups.items()):
            if e != env:
                continue
            label = f"{algo} ({len(runs)} seed{'s' if len(runs) > 1 else ''})"
            if all(not any(f) for f, _ in runs):  # no env frames: an offline method, its final value
                ax.axhline(iqm([v[-1] for _, v in runs if v]), ls="-.", lw=1.2, color="tab:brown",
                           label=f"{label}, final (offline)")
                continue
            frames, values = _aligned(runs)
            lo, mid, hi = bootstrap_iqm(values)
            ax.plot(frames, mid, label=label)
            if len(runs) > 1:
                ax.fill_between(frames, lo, hi, alpha=0.25)
        if env in EXPERT_REFERENCE:  # the preset's own task only (an override changes the task)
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
