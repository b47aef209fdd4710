"""Statistics of the report against reference implementations (SciPy) and analytic results."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as sps

from synbench.metrics.stats import (barnard_exact, bootstrap_diff, bootstrap_mean_ci, crash_bootstrap,
                                    crash_indicators, fisher_exact, mean_std, t_interval, welch_interval,
                                    wilson_interval)

TABLES = [(0, 125, 0, 125), (0, 125, 9, 125), (14, 125, 25, 125), (1, 10, 7, 10), (3, 7, 1, 12),
          (5, 5, 0, 5), (0, 20, 1, 20), (85, 125, 25, 125), (2, 250, 11, 250)]


def _table(k1, n1, k2, n2):
    return [[k1, k2], [n1 - k1, n2 - k2]]  # SciPy: each column is one binomial sample


@pytest.mark.parametrize("k1,n1,k2,n2", TABLES)
@pytest.mark.parametrize("alt", ["less", "greater", "two-sided"])
def test_fisher_matches_scipy(k1, n1, k2, n2, alt):
    ref = sps.fisher_exact(_table(k1, n1, k2, n2), alternative=alt).pvalue
    assert fisher_exact(k1, n1, k2, n2, alt) == pytest.approx(ref, rel=1e-9, abs=1e-12)


def test_fisher_tea_tasting():
    # Fisher (1935): 3 of 4 milk-first cups and 1 of 4 tea-first cups called milk-first.
    # P(K1 >= 3) = 17/70; two-sided 17/35 = 0.4857; the sides must not swap.
    assert fisher_exact(3, 4, 1, 4, "two-sided") == pytest.approx(17 / 35, rel=1e-12)
    assert fisher_exact(3, 4, 1, 4, "greater") == pytest.approx(17 / 70, rel=1e-12)
    assert fisher_exact(3, 4, 1, 4, "less") == pytest.approx(69 / 70, rel=1e-12)
    assert fisher_exact(1, 4, 3, 4, "less") == pytest.approx(17 / 70, rel=1e-12)


@pytest.mark.parametrize("k1,n1,k2,n2", [t for t in TABLES if t[1] <= 125])
@pytest.mark.parametrize("alt", ["less", "greater", "two-sided"])
def test_barnard_matches_scipy(k1, n1, k2, n2, alt):
    ref = sps.barnard_exact(_table(k1, n1, k2, n2), alternative=alt, n=64).pvalue
    ours = barnard_exact(k1, n1, k2, n2, alt)
    # ours maximises on a fine grid + refinement; SciPy's shgo can only undershoot the supremum
    assert ours == pytest.approx(ref, rel=1e-4, abs=1e-9) or ours > ref


def test_barnard_hand_computed():
    # 1/1 vs 0/1: T_obs = +sqrt(2) is the largest; P(T >= T_obs) = pi (1 - pi), maximum 1/4 at pi = 1/2
    assert barnard_exact(1, 1, 0, 1, "greater") == pytest.approx(0.25, abs=1e-12)
    # two-sided adds the mirror table (0, 1): 2 pi (1 - pi) -> 1/2
    assert barnard_exact(1, 1, 0, 1, "two-sided") == pytest.approx(0.5, abs=1e-12)


def test_barnard_counts_exact_ties():
    # 0/160 vs 4/160: table (72, 90) has exactly the same T^2 = 320/79 as the observed one, which
    # floating point puts on the wrong side (SciPy misses it). Reference: exact rational tie test
    # and binomial pmfs on a dense grid of the nuisance rate.
    from fractions import Fraction
    n1 = n2 = 160

    def t2(x1, x2):  # signed T^2 as an exact fraction
        d = Fraction(x1, n1) - Fraction(x2, n2)
        p = Fraction(x1 + x2, n1 + n2)
        return 0 if d == 0 else (1 if d > 0 else -1) * d * d / (p * (1 - p) * (Fraction(1, n1) + Fraction(1, n2)))

    obs = t2(0, 4)
    ext = np.array([[t2(a, b) <= obs for b in range(n2 + 1)] for a in range(n1 + 1)])
    assert ext[72, 90]
    pis = np.linspace(0.3, 0.7, 801)
    ref = max((sps.binom.pmf(np.arange(n1 + 1), n1, p)[:, None] * sps.binom.pmf(np.arange(n2 + 1), n2, p)[None, :])[ext].sum()
              for p in pis)
    assert barnard_exact(0, n1, 4, n2, "less") == pytest.approx(ref, rel=1e-5)


def test_exact_tests_direction_and_ties():
    assert barnard_exact(0, 125, 20, 125, "less") < 1e-4          # far fewer crashes in sample 1
    assert barnard_exact(0, 125, 20, 125, "greater") == pytest.approx(1.0)
    assert fisher_exact(0, 125, 0, 125, "less") == 1.0 and barnard_exact(0, 125, 0, 125, "less") == 1.0
    with pytest.raises(ValueError):
        fisher_exact(5, 3, 0, 3)


def test_wilson_known_values():
    lo, hi = wilson_interval(0, 125)
    z2 = 1.959963984540054 ** 2   # k = 0: the interval is [0, z^2 / (n + z^2)]
    assert lo == 0.0 and hi == pytest.approx(z2 / (125 + z2))
    lo, hi = wilson_interval(10, 20)  # symmetric about 1/2
    assert lo + hi == pytest.approx(1.0)
    # Newcombe (1998), Stat. Med. 17:857, Table I, method 3 (score interval without correction)
    for (k, n), ref in {(81, 263): (0.2553, 0.3662), (15, 148): (0.0624, 0.1605),
                        (0, 20): (0.0, 0.1611), (1, 29): (0.0061, 0.1718)}.items():
        assert wilson_interval(k, n) == pytest.approx(ref, abs=5e-5)


@pytest.mark.parametrize("n", [1, 3, 7, 20, 125, 160, 320])
def test_wilson_bounds_exact_at_the_ends(n):
    # the report's error bars need lo <= k/n <= hi; rounding once left lo ~1e-18 above 0 at k = 0
    assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0
    for k in range(n + 1):
        lo, hi = wilson_interval(k, n)
        assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_mean_std_and_t_interval_match_scipy():
    x = np.array([0.173, 0.151, 0.198, 0.160, 0.183])
    m, s = mean_std(x)
    assert m == pytest.approx(x.mean()) and s == pytest.approx(np.std(x, ddof=1))
    ref = sps.t.interval(0.95, df=4, loc=x.mean(), scale=sps.sem(x))
    assert t_interval(x) == pytest.approx(ref, rel=1e-12)
    assert math.isnan(mean_std([1.0])[1]) and all(map(math.isnan, t_interval([1.0])))


def test_welch_matches_scipy():
    rng = np.random.default_rng(3)
    a, b = rng.normal(0.2, 0.03, 5), rng.normal(0.17, 0.01, 7)
    ref = sps.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    assert welch_interval(a, b) == pytest.approx((ref.low, ref.high), rel=1e-10)


def test_bootstrap_degenerate_is_exact():
    r = bootstrap_diff(np.full(30, 0.5), np.full(40, 0.2), n_boot=200)
    assert r["diff"] == pytest.approx(0.3) and r["lo"] == pytest.approx(0.3) and r["hi"] == pytest.approx(0.3)
    assert r["p_greater"] < 0.01 and r["p_less"] == pytest.approx(1.0)


def test_bootstrap_diff_approaches_normal_theory():
    # large samples: the percentile interval equals diff +- z sqrt(s_a^2/n_a + s_b^2/n_b) to ~5 %
    rng = np.random.default_rng(7)
    a, b = rng.normal(1.0, 2.0, 3000), rng.normal(0.8, 1.0, 2000)
    r = bootstrap_diff(a, b, n_boot=3000, seed=1)
    half = 1.959963984540054 * math.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
    d = a.mean() - b.mean()
    assert r["diff"] == pytest.approx(d)
    assert r["lo"] == pytest.approx(d - half, abs=0.05 * half)
    assert r["hi"] == pytest.approx(d + half, abs=0.05 * half)


def test_one_run_bootstrap_is_scipys_percentile_bootstrap():
    x = np.random.default_rng(1).exponential(1.0, 50)
    ref = sps.bootstrap((x,), np.mean, n_resamples=999, method="percentile", rng=np.random.default_rng(3))
    want = (x.mean(), ref.confidence_interval.low, ref.confidence_interval.high)
    assert bootstrap_mean_ci(x, n_boot=999, seed=3) == pytest.approx(want, rel=1e-12)
    assert bootstrap_mean_ci([x], n_boot=999, seed=3) == pytest.approx(want, rel=1e-12)   # one seed


def test_hierarchical_bootstrap_widens_with_seed_spread():
    # two runs whose means differ a lot: resampling runs must widen the interval of the pooled mean
    rng = np.random.default_rng(0)
    runs = [rng.normal(0.0, 0.1, 200), rng.normal(1.0, 0.1, 200)]
    _, lo1, hi1 = bootstrap_mean_ci(np.concatenate(runs), n_boot=1000)
    m, lo2, hi2 = bootstrap_mean_ci(runs, n_boot=1000)
    assert m == pytest.approx(np.concatenate(runs).mean())
    assert (hi2 - lo2) > 5 * (hi1 - lo1)


def test_bootstrap_empty_side_is_nan():
    r = bootstrap_diff([], [1.0, 2.0])
    assert math.isnan(r["diff"]) and r["n_a"] == 0


# ------------------------------------------------------------------------------ two-level bootstrap, enumerated
def _two_level_law(groups: list[list[int]]) -> dict:
    """Exact law {pooled mean: probability} of one two-level bootstrap replicate, by enumeration: draw
    len(groups) runs with replacement, then each drawn run's episodes with replacement (its own size)."""
    from fractions import Fraction
    from itertools import product
    law: dict = {}
    n = len(groups)
    for pick in product(range(n), repeat=n):
        slots = [list(product(groups[i], repeat=len(groups[i]))) for i in pick]
        w = Fraction(1, n ** n)
        for draw in product(*slots):
            vals = [v for d in draw for v in d]
            m = Fraction(sum(vals), len(vals))
            law[m] = law.get(m, 0) + w / math.prod(len(s) for s in slots)
    return law


def _quantile(law: dict, q: float):
    acc = 0
    for x in sorted(law):
        acc += law[x]
        if acc >= q:
            return float(x)
    return float(max(law))


def test_crash_bootstrap_matches_the_enumerated_two_level_law():
    """A: seeds with 1/2 and 0/3 crashes; B: 1/1 and 1/2. The law of A* - B* is enumerated exactly
    (16 seed draws, <= 729 episode draws each); the bootstrap's one-sided p (share of replicates on
    the wrong side, +1 over n_boot + 1) and percentile interval must match it to Monte-Carlo error."""
    a, b = [[1, 0], [0, 0, 0]], [[1], [1, 0]]
    la, lb = _two_level_law(a), _two_level_law(b)
    assert sum(la.values()) == 1 and sum(lb.values()) == 1
    diff: dict = {}
    for x, px in la.items():
        for y, py in lb.items():
            diff[x - y] = diff.get(x - y, 0) + px * py
    p_ge0 = float(sum(p for d, p in diff.items() if d >= 0))
    p_le0 = float(sum(p for d, p in diff.items() if d <= 0))
    n = 20000
    r = crash_bootstrap([(1, 2), (0, 3)], [(1, 1), (1, 2)], n_boot=n, conf=0.95, seed=3)
    tol = lambda p: 4.5 * math.sqrt(p * (1 - p) / n) + 1 / n  # noqa: E731
    assert r["p_less"] == pytest.approx(p_ge0, abs=tol(p_ge0)) and r["p_greater"] == pytest.approx(p_le0, abs=tol(p_le0))
    assert r["diff"] == pytest.approx(1 / 5 - 2 / 3)             # pooled: 1/5 vs 2/3
    d = 0.006                                                     # > 5 Monte-Carlo standard errors of the CDF
    assert _quantile(diff, 0.025 - d) <= r["lo"] <= _quantile(diff, 0.025 + d)
    assert _quantile(diff, 0.975 - d) <= r["hi"] <= _quantile(diff, 0.975 + d)
    assert (r["seeds_a"], r["seeds_b"], r["crash_seeds_a"], r["crash_seeds_b"]) == (2, 2, 1, 2)
    # per-run counts are the 0/1 arrays the other metrics' bootstrap resamples: the same replicates
    same = bootstrap_diff([crash_indicators(1, 2), crash_indicators(0, 3)],
                          [crash_indicators(1, 1), crash_indicators(1, 2)], n_boot=n, seed=3)
    assert {k: r[k] for k in same} == same


def test_crash_indicators_and_empty_runs():
    assert crash_indicators(2, 4).tolist() == [1.0, 1.0, 0.0, 0.0] and crash_indicators(0, 0).size == 0
    with pytest.raises(ValueError):
        crash_indicators(3, 2)
    r = crash_bootstrap([(0, 0), (1, 4), (0, 4)], [(0, 4), (0, 4)], n_boot=200)   # a run without episodes drops out
    assert (r["seeds_a"], r["n_a"], r["crash_seeds_a"]) == (2, 8, 1)
    assert math.isnan(crash_bootstrap([], [(1, 4)], n_boot=200)["diff"])


def test_welch_p_is_the_test_the_welch_interval_inverts():
    from synbench.metrics.stats import welch_interval, welch_p
    a, b = [1.0, 1.4, 0.9, 1.2, 1.1], [0.7, 0.95, 0.6, 1.0, 0.8]
    p = welch_p(a, b)
    lo, _ = welch_interval(a, b, 1 - p)      # the interval at level 1 - p just touches 0
    assert abs(lo) < 1e-9
    assert welch_p([1.0, 1.0], [2.0, 2.0]) == 0.0 and welch_p([1.0, 1.0], [1.0, 1.0]) == 1.0
    assert np.isnan(welch_p([1.0], [1.0, 2.0]))


def test_holm_and_bh_adjust_as_their_definitions():
    from scipy.stats import false_discovery_control
    from synbench.metrics.stats import adjust_p, two_sided
    p = np.array([0.01, 0.04, 0.03, 0.005, np.nan])
    # Holm by hand: ascending 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1 = 0.02, 0.03, 0.06, 0.04 -> running max
    np.testing.assert_allclose(adjust_p(p, "holm"), [0.03, 0.06, 0.06, 0.02, np.nan])
    np.testing.assert_allclose(adjust_p(p, "bh")[:4], false_discovery_control(p[:4], method="bh"))
    assert np.isnan(adjust_p(p, "bh")[4])
    np.testing.assert_array_equal(adjust_p(p, "none"), p)
    assert adjust_p([0.5, 0.9], "holm").max() == 1.0        # capped at 1
    assert two_sided(0.01, 0.99) == 0.02 and two_sided(0.7, 0.6) == 1.0
    with pytest.raises(ValueError, match="valid: holm, bh, none"):
        adjust_p(p, "bonferroni")
