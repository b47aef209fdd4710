"""Neural activity versus road curvature (SPEC §5, paper §IV-A "Neural Activity").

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

from synbench.metrics.driving import is_constant, pearson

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
    if is_constant(k):
        return out
    for i in range(x.shape[1]):
        if is_constant(x[:, i]):
            out[i] = 0.0 if constant == "zero" else math.nan
        else:
            out[i] = abs(pearson(x[:, i], k))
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
