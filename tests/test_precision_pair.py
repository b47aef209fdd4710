"""tools/precision_pair.py's paired figures: exact on constructed pairs, its interval scipy's paired t interval, and
its reseed ratio near 1 for independent draws (a setting that acts like another seed) and 0 for a pure shift."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

spec = importlib.util.spec_from_file_location("precision_pair", Path(__file__).parents[1] / "tools" / "precision_pair.py")
pp = importlib.util.module_from_spec(spec)
spec.loader.exec_module(pp)


def test_a_pure_shift_is_its_difference_exactly_with_reseed_ratio_0():
    a = np.array([0.8, 0.9, 1.1, 0.7, 1.0])
    r = pp.paired(a, a + 0.25)
    assert r["B - A"] == pytest.approx(0.25) and r["lo"] == pytest.approx(0.25) and r["hi"] == pytest.approx(0.25)
    assert r["reseed ratio"] == pytest.approx(0.0, abs=1e-9) and r["seed sd"] == pytest.approx(np.std(a, ddof=1))


def test_the_interval_is_scipys_paired_t_interval():
    rng = np.random.default_rng(0)
    a, b = rng.normal(1, 0.1, 5), rng.normal(1.05, 0.1, 5)
    ci = stats.ttest_rel(b, a).confidence_interval(0.95)
    r = pp.paired(a, b)
    assert (r["lo"], r["hi"]) == pytest.approx((ci.low, ci.high), rel=1e-12)


def test_independent_draws_give_a_reseed_ratio_near_1_and_non_finite_pairs_are_left_out():
    rng = np.random.default_rng(1)
    a, b = rng.normal(0, 0.3, 4000), rng.normal(0, 0.3, 4000)
    assert pp.paired(a, b)["reseed ratio"] == pytest.approx(1.0, abs=0.05)
    r = pp.paired([1.0, np.nan, 2.0, 3.0], [1.5, 2.0, np.inf, 3.5])
    assert r["seeds"] == 2 and r["B - A"] == pytest.approx(0.5)
    assert pp.paired([1.0], [2.0])["seeds"] == 1
