"""Driving metrics of docs/science.md §5 against signals with known answers."""
from __future__ import annotations

import math

import numpy as np
import pytest

from synbench.metrics.driving import (crash_likelihood, is_constant, lipschitz, mean_std, pearson, position_gap,
                                      trajectory_similarity)

Z = 1.959963984540054


def test_lipschitz_of_a_sampled_sine_is_its_chord_slope():
    # y_k = A sin(w (k dt - dt/2)): the steepest chord is the one centred on a zero crossing,
    # |y_1 - y_0| = 2 A sin(w dt / 2), so L = 2 A sin(w dt / 2) / dt exactly (-> A w as dt -> 0)
    a, w, dt = 0.02, 2 * math.pi / 7.0, 0.05
    t = np.arange(400) * dt - dt / 2
    y = a * np.sin(w * t)
    assert lipschitz(y, dt) == pytest.approx(2 * a * math.sin(w * dt / 2) / dt, rel=1e-12)
    assert lipschitz(y, dt) < a * w                     # a chord is never steeper than the tangent


def test_lipschitz_of_a_ramp_and_degenerate_episodes():
    assert lipschitz(3.0 * np.arange(10) * 0.1, 0.1) == pytest.approx(3.0)
    assert lipschitz(np.full(5, 0.7), 0.1) == 0.0
    assert math.isnan(lipschitz([0.1], 0.1))             # one step: no rate of change
    with pytest.raises(ValueError):
        lipschitz([0.0, 1.0], 0.0)


def test_crash_likelihood_and_wilson_interval_closed_forms():
    c = crash_likelihood(np.zeros(125, bool))
    # k = 0: the interval is [0, z^2 / (n + z^2)]
    assert (c["episodes"], c["crashes"], c["crash_rate"]) == (125, 0, 0.0)
    assert c["wilson_lo"] == 0.0   # exactly: the error bars need lo <= rate
    assert c["wilson_hi"] == pytest.approx(Z * Z / (125 + Z * Z), rel=1e-12)
    c = crash_likelihood([True] * 10 + [False] * 10)
    half = Z * math.sqrt(0.25 / 20 + Z * Z / 1600) / (1 + Z * Z / 20)
    assert c["crash_rate"] == 0.5
    assert (c["wilson_lo"], c["wilson_hi"]) == pytest.approx((0.5 - half, 0.5 + half), rel=1e-12)
    assert math.isnan(crash_likelihood([])["crash_rate"])


def test_pearson_matches_numpy_and_is_nan_for_constant_series():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=200), rng.normal(size=200)
    assert pearson(a, b) == pytest.approx(np.corrcoef(a, b)[0, 1], abs=1e-12)
    assert pearson(a, -2 * a + 5) == pytest.approx(-1.0)
    assert math.isnan(pearson(a, np.full(200, 3.0)))
    assert is_constant(np.float32(1.0) + np.zeros(50, np.float32)) and not is_constant(a)
    with pytest.raises(ValueError):
        pearson(a, b[:10])


def test_trajectory_similarity_self_is_one_and_gap_zero():
    t = np.linspace(0, 10, 101)
    k = 0.01 * np.sin(t)
    xy = np.stack([t, np.cos(t)], 1)
    assert trajectory_similarity(k, k) == 1.0 and position_gap(xy, xy) == 0.0
    assert trajectory_similarity(np.zeros(20), np.zeros(20)) == 1.0       # both drove straight
    assert math.isnan(trajectory_similarity(np.zeros(20), k[:20]))         # undefined, not a number


def test_trajectory_similarity_uses_the_common_length():
    t = np.linspace(0, 6, 61)
    clean = np.sin(t)
    noisy = np.concatenate([2 * clean[:40] + 1, [50.0, -50.0]])          # longer, and wild after step 40
    assert trajectory_similarity(clean[:40], noisy) == pytest.approx(1.0)
    assert trajectory_similarity(clean, -clean) == pytest.approx(-1.0)


def test_position_gap_of_a_parallel_shift_is_the_shift():
    t = np.linspace(0, 50, 51)
    p = np.stack([t, 0 * t], 1)
    q = p + [0.0, 0.75]
    assert position_gap(p, q[:30]) == pytest.approx(0.75)
    q2 = p + np.stack([0 * t, np.where(t < 25, 0.0, 2.0)], 1)       # 26 of 51 rows 2 m off
    assert position_gap(p, q2) == pytest.approx(2.0 * 26 / 51)


def test_mean_std_skips_nan_and_counts():
    assert mean_std([1.0, 3.0, np.nan]) == (2.0, pytest.approx(math.sqrt(2.0)), 2)
    m, s, n = mean_std([np.nan])
    assert math.isnan(m) and n == 0
    assert mean_std([4.0]) == (4.0, 0.0, 1)
