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


# ------------------------------------------------------------------------------ the mCE's interval
def _one_family(a_rates, b_rates, n=10):
    """(K, N) of one family with one severity besides the clean level, from per-seed crash counts out of n."""
    k = lambda r: (np.column_stack([np.zeros(len(r), int), np.array(r)]), np.full((len(r), 2), n))
    return [k(a_rates)], [k(b_rates)]


def test_the_mce_welch_interval_is_the_ratio_of_means_delta_method():
    from scipy.stats import t
    from synbench.metrics.breaking import mce_interval
    a, b = [2, 4, 3, 5, 1], [6, 7, 5, 9, 8]                        # crashes of 10 episodes, 5 seeds a side
    fa, fb = _one_family(a, b)
    r = mce_interval(fa, fb, 0.95, "welch")
    xa, xb = np.array(a) / 10, np.array(b) / 10
    m = xa.mean() / xb.mean()
    va, vb = xa.var(ddof=1) / 5 / xb.mean() ** 2, m ** 2 * xb.var(ddof=1) / 5 / xb.mean() ** 2
    df = (va + vb) ** 2 / (va ** 2 / 4 + vb ** 2 / 4)
    s_log = np.sqrt(va + vb) / m
    assert r["mce"] == pytest.approx(m) and r["df"] == pytest.approx(df)
    assert (r["lo"], r["hi"]) == pytest.approx((m * np.exp(-t.ppf(0.975, df) * s_log), m * np.exp(t.ppf(0.975, df) * s_log)))
    assert r["p_less"] == pytest.approx(t.cdf(np.log(m) / s_log, df)) and r["p_less"] < 0.05
    same = mce_interval(*_one_family([3] * 5, [6] * 5), 0.95, "welch")       # no spread: the point
    assert same["lo"] == same["hi"] == pytest.approx(0.5) and same["p_less"] == 0.0


def test_the_mce_bootstrap_draws_what_the_counts_allow():
    from synbench.metrics.breaking import mce_interval
    r = mce_interval(*_one_family([2, 4, 3, 5, 1], [6, 7, 5, 9, 8]), 0.95, "bootstrap", n_boot=2000, seed=0)
    assert r["mce"] == pytest.approx(15 / 35) and r["lo"] < 15 / 35 < r["hi"] and r["p_less"] < 0.05
    assert np.isnan(mce_interval(*_one_family([2] * 5, [0] * 5), 0.95, "bootstrap")["mce"])   # B never crashes


def test_the_mce_welch_interval_keeps_its_coverage_where_the_bootstrap_runs_narrow():
    """Stress runs like the study's: 6 corruption families of 5 severities, 8 episodes per seed and level, each
    seed's breaking point spread 0.7 ladder steps around its network's (the study's darkening: 0.3-1.5 steps;
    docs/science.md's coverage table)."""
    from synbench.metrics.coverage import mce_coverage
    welch = mce_coverage("welch", 3.0, 2.5, 0.7, studies=STUDIES, seed=3)
    boot = mce_coverage("bootstrap", 3.0, 2.5, 0.7, studies=STUDIES, seed=3, n_boot=500)
    assert welch["coverage"] >= 0.93 - 2 * welch["se"], welch          # measured 0.953
    assert boot["coverage"] < 0.93, boot                                # measured 0.912
