"""Neural activity correlation against constructed neurons with known |corr|."""
from __future__ import annotations

import math

import numpy as np
import pytest

from synbench.metrics.activity import activity_correlation, neuron_correlations

T = 400
t = np.arange(T) * 0.1
KAPPA = 0.01 * np.sin(2 * math.pi * t / 20.0)          # exactly two periods over the episode


def test_a_neuron_equal_to_the_curvature_has_corr_one_and_affine_images_too():
    x = np.stack([KAPPA, -3 * KAPPA + 0.2, 1e3 * KAPPA], 1)
    np.testing.assert_allclose(neuron_correlations(x, KAPPA), 1.0, atol=1e-12)


def test_an_orthogonal_neuron_has_corr_zero():
    # cos is orthogonal to sin over whole periods (sampled at an integer number of points per period)
    x = np.cos(2 * math.pi * t / 20.0)[:, None]
    assert neuron_correlations(x, KAPPA)[0] == pytest.approx(0.0, abs=1e-12)


def test_known_mixture_has_its_analytic_corr():
    # x = a sin + b cos with sin, cos orthogonal and of equal power: corr = a / sqrt(a^2 + b^2)
    x = (0.6 * np.sin(2 * math.pi * t / 20.0) + 0.8 * np.cos(2 * math.pi * t / 20.0))[:, None]
    assert neuron_correlations(x, KAPPA)[0] == pytest.approx(0.6, abs=1e-12)


def test_constant_neurons_count_as_zero_or_are_skipped_per_layer():
    x = np.stack([KAPPA, np.full(T, 0.5), -KAPPA], 1).astype(np.float32)
    layers = {"inter": [0, 1], "motor": [2]}
    zero = activity_correlation(x, KAPPA, layers, constant="zero")
    assert zero["activity_corr"] == pytest.approx(2 / 3, abs=1e-6)
    assert zero["activity_corr_inter"] == pytest.approx(0.5, abs=1e-6)
    assert zero["activity_corr_motor"] == pytest.approx(1.0, abs=1e-6)
    skip = activity_correlation(x, KAPPA, layers, constant="skip")
    assert skip["activity_corr"] == pytest.approx(1.0, abs=1e-6)
    assert skip["activity_corr_inter"] == pytest.approx(1.0, abs=1e-6)
    all_dead = activity_correlation(np.ones((T, 2)), KAPPA, {"a": [0, 1]}, constant="skip")
    assert math.isnan(all_dead["activity_corr"]) and math.isnan(all_dead["activity_corr_a"])


def test_a_straight_road_leaves_activity_undefined():
    out = activity_correlation(np.random.default_rng(0).normal(size=(50, 3)), np.zeros(50))
    assert math.isnan(out["activity_corr"])


def test_bad_shapes_and_policy_raise():
    with pytest.raises(ValueError):
        neuron_correlations(np.zeros((10, 2)), np.zeros(9))
    with pytest.raises(ValueError):
        neuron_correlations(np.zeros((10, 2)), np.zeros(10), constant="nan")


def test_matches_numpy_corrcoef_per_neuron():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(T, 7)) + np.outer(KAPPA, rng.normal(size=7)) * 200
    ref = [abs(np.corrcoef(x[:, i], KAPPA)[0, 1]) for i in range(7)]
    np.testing.assert_allclose(neuron_correlations(x, KAPPA), ref, atol=1e-12)
