"""Neural activity versus road curvature (docs/science.md §5, paper §IV-A "Neural Activity").

activity = mean over neurons of |Pearson(x_i(t), kappa_road(t))| at lag 0, over one episode, and the
same mean restricted to each layer of the wiring (inter, command, motor for an NCP).

Constant neurons: a neuron whose state never changes (dead or saturated) has no defined
correlation. Policy ``zero`` (default) counts it as |corr| = 0 — it carries no information about the
road, and leaving it out would reward networks with many dead neurons. Policy ``skip`` leaves it out
of the mean (the mean is NaN if every neuron is constant). A constant road curvature (a straight
episode) leaves every correlation undefined: the episode's activity is NaN, and the condition means
skip it (their count says how many episodes were used).
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np

from synbench.metrics.driving import CONSTANT_RTOL, is_constant

CONSTANT_POLICIES = ("zero", "skip")


def neuron_correlations(states, kappa_road, constant: str = "zero") -> np.ndarray:
    """|Pearson(x_i, kappa_road)| per neuron.

    states: (T, N) neuron states over one episode; kappa_road: (T,) road curvature at the car (1/m).
    Returns (N,) float64: NaN for every neuron if the road curvature is constant; for a constant
    neuron 0.0 (``constant="zero"``) or NaN (``"skip"``).
    """
    if constant not in CONSTANT_POLICIES:
        raise ValueError(f"constant must be one of {CONSTANT_POLICIES}, got {constant!r}")
    x = np.asarray(states, dtype=np.float64)
    k = np.asarray(kappa_road, dtype=np.float64).reshape(-1)
    if x.ndim != 2 or x.shape[0] != k.size:
        raise ValueError(f"states must be (T, N) with T = len(kappa_road) = {k.size}, got {x.shape}")
    out = np.full(x.shape[1], math.nan)
    if is_constant(k) or x.shape[1] == 0:
        return out
    # all neurons at once; the same constancy rule as metrics.driving.is_constant, column-wise
    xc = x - x.mean(axis=0)
    sd = np.sqrt((xc ** 2).mean(axis=0))
    const = (sd <= CONSTANT_RTOL * np.maximum(1.0, np.abs(x).max(axis=0))) | (x.shape[0] < 2)
    kc = k - k.mean()
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.abs(kc @ xc) / (np.sqrt(kc @ kc) * np.sqrt((xc ** 2).sum(axis=0)))
    out = np.minimum(r, 1.0)   # rounding can step just above 1
    out[const] = 0.0 if constant == "zero" else math.nan
    return out


def activity_correlation(states, kappa_road, layers: Mapping[str, Sequence[int]] | None = None,
                         constant: str = "zero") -> dict[str, float]:
    """{"activity_corr": mean over all neurons, "activity_corr_<layer>": mean over that layer's neurons}.

    states (T, N), kappa_road (T,); layers: name -> neuron indices (``policy.net.layers``).
    Means skip NaN entries (skipped constant neurons); a mean with nothing left is NaN.
    """
    r = neuron_correlations(states, kappa_road, constant)
    out = {"activity_corr": _nanmean(r)}
    for name, idx in (layers or {}).items():
        out[f"activity_corr_{name}"] = _nanmean(r[np.asarray(list(idx), dtype=int)])
    return out


def _nanmean(v: np.ndarray) -> float:
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else math.nan
