"""Coverage of the claims' seed-level intervals at the study's 5 seeds a side (docs/science.md §5.8's table), by
simulation with a known difference; and the seed-level test against scipy's Welch test on the seeds' means."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import ttest_ind

from synbench.metrics.coverage import coverage, draw_study
from synbench.metrics.seed_tests import seed_interval
from synbench.metrics.stats import bootstrap_diff

STUDIES = 400   # binomial se of a 0.95 coverage: 0.011


@pytest.mark.parametrize("kind, mean, delta, sd_between, episodes", [
    ("normal", 0.0, 0.1, 0.0, 20),      # seeds alike: all variance within seeds
    ("normal", 0.0, 0.1, 1.0, 80),      # seed-to-seed sd as large as an episode's (the study's Lipschitz, MSE)
    ("bernoulli", 0.5, 0.2, 0.3, 20),   # crash likelihood near a breaking point, seeds differing
    ("bernoulli", 0.05, 0.03, 0.0, 80),  # rare crashes
])
def test_welch_over_seed_means_keeps_its_coverage(kind, mean, delta, sd_between, episodes):
    r = coverage("welch", kind, mean, delta, sd_between, episodes=episodes, studies=STUDIES, seed=1)
    assert r["coverage"] >= 0.93 - 2 * r["se"], r     # measured 0.94-0.97 at 1000 studies


def test_the_two_level_bootstrap_runs_narrow_when_seeds_differ_and_wide_when_they_do_not():
    """Why report.interval defaults to welch: over 5 seeds the percentile bootstrap's interval is about
    sqrt(4/5) x the normal quantile / t_4 of what the between-seed spread needs, and where the seeds are alike it
    counts the episodes' variance twice (seeds, then episodes)."""
    narrow = coverage("bootstrap", "normal", 0.0, 0.1, 2.0, episodes=80, studies=STUDIES, seed=2, n_boot=500)
    wide = coverage("bootstrap", "normal", 0.0, 0.1, 0.0, episodes=20, studies=STUDIES, seed=3, n_boot=500)
    assert narrow["coverage"] < 0.93 and wide["coverage"] > 0.97, (narrow, wide)   # measured 0.878 and 0.987


def test_draw_study_has_the_asked_spreads():
    rng = np.random.default_rng(0)
    runs = draw_study(rng, "bernoulli", 0.3, 0.1, 0.0, 4000, 200)
    rates = np.array([r.mean() for r in runs])
    assert rates.mean() == pytest.approx(0.3, abs=0.007)           # 4 se
    assert rates.var() == pytest.approx(0.1 ** 2 + 0.3 * 0.7 / 200 - 0.1 ** 2 / 200, rel=0.08)  # Beta + binomial
    with pytest.raises(ValueError, match="too large"):
        draw_study(rng, "bernoulli", 0.1, 0.4, 0.0, 5, 10)


def test_seed_interval_is_welch_on_the_seeds_means_and_falls_back_with_one_seed():
    rng = np.random.default_rng(4)
    ga = [rng.normal(m, 1.0, 30) for m in (0.1, 0.4, -0.2, 0.3)]
    gb = [rng.normal(m, 1.0, 25) for m in (0.9, 0.5, 1.2)]
    ma, mb = [g.mean() for g in ga], [g.mean() for g in gb]
    r = seed_interval(ga, gb, "less", 0.05, "welch", 200, 0)
    ci = ttest_ind(ma, mb, equal_var=False).confidence_interval(0.95)
    assert (r["lo"], r["hi"]) == pytest.approx((ci.low, ci.high))
    assert r["p"] == pytest.approx(ttest_ind(ma, mb, equal_var=False, alternative="less").pvalue)
    assert r["p_test"] == pytest.approx(ttest_ind(ma, mb, equal_var=False).pvalue)
    assert r["estimate"] == pytest.approx(np.mean(ma) - np.mean(mb)) and (r["n_a"], r["n_b"]) == (120, 75)
    one = seed_interval(ga[:1], gb, "less", 0.05, "welch", 300, 5)
    ref = bootstrap_diff(ga[:1], gb, n_boot=300, conf=0.95, seed=5)
    assert (one["lo"], one["hi"]) == (ref["lo"], ref["hi"]) and "< 2 seeds on a side (1 vs 3)" in one["note"]
    boot = seed_interval(ga, gb, "less", 0.05, "bootstrap", 300, 5)
    assert boot["test"].startswith("bootstrap") and boot["note"] == ""
    with pytest.raises(ValueError, match="welch"):
        seed_interval(ga, gb, "less", 0.05, "t", 300, 5)
