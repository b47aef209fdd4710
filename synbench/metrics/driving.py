"""Closed-loop driving metrics of docs/science.md §5: crash likelihood, Lipschitz constant, trajectory similarity.

All functions take plain numpy arrays of one episode (time along axis 0) and return floats, so the
simulate stage, the report and the tests share one definition.

Undefined cases are NaN by design and documented per function (a one-step episode has no rate of
change; a constant series has no correlation); the aggregates in :func:`mean_std` skip NaNs and say
how many values they used.
"""
from __future__ import annotations

import math

import numpy as np

from synbench.metrics.stats import wilson_interval

#: a series whose standard deviation is at most this times max(1, max |value|) counts as constant
#: (float32 states that saturate wobble at ~1e-8 relative; anything below 1e-6 carries no signal)
CONSTANT_RTOL = 1e-6


def crash_likelihood(crashed) -> dict:
    """Crashed episodes / episodes with the 95 % Wilson interval.

    crashed: bool (E,), one flag per episode. Returns {episodes, crashes, crash_rate, wilson_lo, wilson_hi};
    crash_rate is NaN for zero episodes (the interval is then the uninformative (0, 1)).
    """
    c = np.asarray(crashed, dtype=bool).reshape(-1)
    n, k = int(c.size), int(c.sum())
    lo, hi = wilson_interval(k, n)
    return {"episodes": n, "crashes": k, "crash_rate": k / n if n else math.nan,
            "wilson_lo": lo, "wilson_hi": hi}


def lipschitz(y, dt: float) -> float:
    """Lipschitz constant of an output series: max_t |y[t+1] - y[t]| / dt.

    y: (T,) predictions (kappa in 1/m), dt: step in s -> 1/(m s). NaN when T < 2 (no step taken).
    """
    y = np.asarray(y, dtype=np.float64).reshape(-1)
    if dt <= 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    if y.size < 2:
        return math.nan
    return float(np.max(np.abs(np.diff(y))) / dt)


def is_constant(v) -> bool:
    """True when a series has (numerically) zero variance; see CONSTANT_RTOL."""
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    if v.size < 2:
        return True
    return bool(v.std() <= CONSTANT_RTOL * max(1.0, float(np.max(np.abs(v)))))


def pearson(a, b) -> float:
    """Pearson correlation of two equal-length series; NaN if either is constant or shorter than 2."""
    a = np.asarray(a, dtype=np.float64).reshape(-1)
    b = np.asarray(b, dtype=np.float64).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"pearson: lengths differ ({a.size} vs {b.size})")
    if is_constant(a) or is_constant(b):
        return math.nan
    da, db = a - a.mean(), b - b.mean()
    r = float(np.dot(da, db) / math.sqrt(float(np.dot(da, da)) * float(np.dot(db, db))))
    return max(-1.0, min(1.0, r))  # rounding can step just outside [-1, 1]


def trajectory_similarity(kappa_clean, kappa_noisy) -> float:
    """Pearson correlation of the clean and noisy driven-curvature series over their common length.

    kappa_*: (T1,), (T2,) curvature commanded at each step (1/m), both runs from the same spawn.
    Two identical series are similar by definition (1.0, even when constant, e.g. both drove
    straight); otherwise a constant series has no defined correlation (NaN).
    """
    a = np.asarray(kappa_clean, dtype=np.float64).reshape(-1)
    b = np.asarray(kappa_noisy, dtype=np.float64).reshape(-1)
    n = min(a.size, b.size)
    if n == 0:
        return math.nan
    a, b = a[:n], b[:n]
    if np.array_equal(a, b):
        return 1.0
    return pearson(a, b)


def position_gap(xy_clean, xy_noisy) -> float:
    """Mean Euclidean distance (m) between the clean and noisy positions at equal times.

    xy_*: (T1, 2), (T2, 2) positions in m, compared over their common length. NaN if either is empty.
    """
    p = np.asarray(xy_clean, dtype=np.float64).reshape(-1, 2)
    q = np.asarray(xy_noisy, dtype=np.float64).reshape(-1, 2)
    n = min(len(p), len(q))
    if n == 0:
        return math.nan
    return float(np.mean(np.hypot(*(p[:n] - q[:n]).T)))


def mean_std(values) -> tuple[float, float, int]:
    """(mean, sample std with ddof=1, count) over the finite values; NaN mean if none, std 0 for one."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan, 0
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0, int(v.size)
