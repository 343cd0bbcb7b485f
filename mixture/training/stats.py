"""Aggregate statistics across seeds (docs/original.md#statistics): IQM and bootstrapped IQM confidence
bands."""

from __future__ import annotations

import numpy as np


def iqm(values) -> float:
    """Interquartile mean: sort, drop ``floor(n/4)`` values from each end, mean of the rest
    (``scipy.stats.trim_mean(values, 0.25)``). NaNs are ignored."""
    x = np.sort(np.asarray(values, dtype=float).ravel())
    x = x[~np.isnan(x)]
    if x.size == 0:
        return float("nan")
    k = x.size // 4
    return float(x[k : x.size - k].mean())


def bootstrap_iqm(runs, n_boot: int = 1000, alpha: float = 0.95, seed: int = 42):
    """Bootstrapped IQM of curves (Agarwal et al. 2021), as the original's tuner computed it.

    Args:
        runs: ``[trials, time]`` array (NaN = missing point).
        n_boot: bootstrap resamples of the trials (with replacement).
        alpha: coverage of the band.
        seed: ``numpy.random.default_rng`` seed.

    Returns:
        ``(lo, mid, hi)`` arrays ``[time]``: the ``(1-alpha)/2`` and ``(1+alpha)/2`` quantiles of the
        bootstrap IQMs and their mean. With one trial the band collapses onto the run.
    """
    runs = np.atleast_2d(np.asarray(runs, dtype=float))
    n, T = runs.shape
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, n, size=(n_boot, n))
    samples = np.sort(runs[picks], axis=1)  # [n_boot, n, T]; NaNs sort last
    valid = (~np.isnan(samples)).sum(axis=1)  # [n_boot, T]
    k = valid // 4
    idx = np.arange(n)[None, :, None]
    keep = (idx >= k[:, None, :]) & (idx < (valid - k)[:, None, :])
    with np.errstate(invalid="ignore"):
        iqms = np.where(keep, np.nan_to_num(samples), 0.0).sum(1) / keep.sum(1)
    lo = np.nanquantile(iqms, (1 - alpha) / 2, axis=0)
    hi = np.nanquantile(iqms, (1 + alpha) / 2, axis=0)
    return lo, np.nanmean(iqms, axis=0), hi
