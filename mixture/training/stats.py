"""Aggregate statistics across seeds (docs/original.md#statistics), on ``scipy.stats``: the interquartile
mean (``trim_mean(x, 0.25)``) and percentile-bootstrap confidence intervals (``scipy.stats.bootstrap``),
the methodology of Agarwal et al. (2021, rliable) that the paper's IQM comes from.

Every function ignores NaNs (a missing run or evaluation). The bootstrap is seeded (``seed``), so a report
is the same every time it is made from the same runs.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import stats as sps

#: Bootstrap resamples unless a caller asks for another number.
N_BOOT = 2000


def iqm(values) -> float:
    """Interquartile mean: sort, drop ``floor(n/4)`` values from each end, mean of the rest
    (``scipy.stats.trim_mean(values, 0.25)``). NaNs are ignored; no value gives NaN."""
    x = np.asarray(values, dtype=float).ravel()
    x = x[~np.isnan(x)]
    return float(sps.trim_mean(x, 0.25)) if x.size else float("nan")


def _iqm_axis(x, axis=-1):
    return sps.trim_mean(x, 0.25, axis=axis)


def iqm_ci(values, n_boot: int = N_BOOT, alpha: float = 0.95, seed: int = 42) -> tuple[float, float, float]:
    """``(iqm, lo, hi)``: the IQM of ``values`` and its ``alpha`` percentile-bootstrap interval (resampling
    the values with replacement). One value (or all equal): the interval collapses onto it."""
    x = np.asarray(values, dtype=float).ravel()
    x = x[~np.isnan(x)]
    if x.size == 0:
        return (float("nan"),) * 3
    point = float(sps.trim_mean(x, 0.25))
    if x.size == 1 or np.all(x == x[0]):
        return point, point, point
    res = sps.bootstrap((x,), _iqm_axis, n_resamples=n_boot, confidence_level=alpha, method="percentile",
                        rng=np.random.default_rng(seed), vectorized=True)
    return point, float(res.confidence_interval.low), float(res.confidence_interval.high)


def iqm_diff_ci(a, b, n_boot: int = N_BOOT, alpha: float = 0.95,
                seed: int = 42) -> tuple[float, float, float]:
    """``(d, lo, hi)`` for ``d = IQM(a) - IQM(b)``, two independent samples each resampled with replacement
    (percentile bootstrap). The interval excluding 0 is the test the claims of a study read. A sample of one
    value (or all equal) stays fixed under resampling: the interval is then the other sample's, shifted."""
    x = np.asarray(a, dtype=float).ravel()
    y = np.asarray(b, dtype=float).ravel()
    x, y = x[~np.isnan(x)], y[~np.isnan(y)]
    if x.size == 0 or y.size == 0:
        return (float("nan"),) * 3
    point = float(sps.trim_mean(x, 0.25) - sps.trim_mean(y, 0.25))
    x_fixed, y_fixed = bool(np.all(x == x[0])), bool(np.all(y == y[0]))
    if x_fixed and y_fixed:
        return point, point, point
    # A sample of one value (or all equal) resamples to itself: only the other one varies (scipy's
    # bootstrap refuses a one-value sample).
    if x_fixed:
        _, lo, hi = iqm_ci(y, n_boot, alpha, seed)
        return point, float(x[0] - hi), float(x[0] - lo)
    if y_fixed:
        _, lo, hi = iqm_ci(x, n_boot, alpha, seed)
        return point, float(lo - y[0]), float(hi - y[0])

    def diff(u, v, axis=-1):
        return _iqm_axis(u, axis) - _iqm_axis(v, axis)

    res = sps.bootstrap((x, y), diff, n_resamples=n_boot, confidence_level=alpha, method="percentile",
                        rng=np.random.default_rng(seed), vectorized=True, paired=False)
    return point, float(res.confidence_interval.low), float(res.confidence_interval.high)


def welch_p(a, b, bound: float = 0.0) -> tuple[float, float]:
    """One-sided Welch t-test p-values ``(p_above, p_below)`` for ``mean(a) - mean(b)`` against ``bound``
    (``scipy.stats.ttest_ind(a - bound, b, equal_var=False)``, ``alternative="greater"`` / ``"less"``).

    The check a study's verdicts add to the bootstrap CI: with 2-3 seeds an arm the percentile bootstrap is
    far too narrow (any complete separation of 2 vs 2 seeds puts its 95 % CI off 0: in simulation, two arms
    with no difference read "holds" 15 % of the time at 2 seeds, 9 % at 3, against 2.5 %); Welch's interval
    widens with the few degrees of freedom. Both samples without spread: the difference is taken as exact
    (``(0, 1)`` above ``bound``, ``(1, 0)`` below, ``(1, 1)`` on it). Fewer than 2 values on a side: NaN.
    """
    x = np.asarray(a, dtype=float).ravel()
    y = np.asarray(b, dtype=float).ravel()
    x, y = x[~np.isnan(x)] - bound, y[~np.isnan(y)]
    if x.size < 2 or y.size < 2:
        return float("nan"), float("nan")
    if np.all(x == x[0]) and np.all(y == y[0]):
        diff = float(x[0] - y[0])
        return (0.0, 1.0) if diff > 0 else (1.0, 0.0) if diff < 0 else (1.0, 1.0)
    with warnings.catch_warnings():  # one side without spread: scipy warns of precision loss, the test holds
        warnings.simplefilter("ignore", RuntimeWarning)
        above = float(sps.ttest_ind(x, y, equal_var=False, alternative="greater").pvalue)
    return above, 1.0 - above  # the t distribution is continuous: P(T <= t) = 1 - P(T >= t)


def bootstrap_iqm(runs, n_boot: int = N_BOOT, alpha: float = 0.95, seed: int = 42):
    """IQM curve of several runs with its pointwise percentile-bootstrap band.

    Args:
        runs: ``[trials, time]`` array (NaN = missing point).
        n_boot: bootstrap resamples of the trials (with replacement).
        alpha: coverage of the band.
        seed: the bootstrap's ``numpy.random.default_rng`` seed.

    Returns:
        ``(lo, mid, hi)`` arrays ``[time]``: the band's bounds and the IQM of the trials at each time. With
        one trial the band collapses onto the run.
    """
    runs = np.atleast_2d(np.asarray(runs, dtype=float))
    n, T = runs.shape
    full = ~np.isnan(runs).any(axis=0)
    lo, mid, hi = (np.full(T, np.nan) for _ in range(3))
    cols = np.flatnonzero(full)
    if cols.size:
        block = runs[:, cols]
        mid[cols] = sps.trim_mean(block, 0.25, axis=0)
        if n == 1 or np.all(block == block[:1]):
            lo[cols], hi[cols] = mid[cols], mid[cols]
        else:
            res = sps.bootstrap((block,), _iqm_axis, n_resamples=n_boot, confidence_level=alpha,
                                method="percentile", rng=np.random.default_rng(seed), vectorized=True, axis=0)
            lo[cols], hi[cols] = res.confidence_interval.low, res.confidence_interval.high
    for t in np.flatnonzero(~full):  # a missing point: the trials that have it
        mid[t], lo[t], hi[t] = iqm_ci(runs[:, t], n_boot, alpha, seed)
    return lo, mid, hi
