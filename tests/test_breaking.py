"""Breaking points on severity ladders, survival to a crash, corruption error and power: against brute
force, hand computations, SciPy and small simulations (fixed seeds, so nothing here is flaky)."""
from __future__ import annotations

import itertools
import math
import time

import numpy as np
import pytest
from scipy import stats as sps
from scipy.optimize import isotonic_regression

from synbench.metrics.breaking import (_crossing_batch, _inf_diff, _iso_batch, _quantiles, _rmst_boot,
                                       breaking_point, breaking_point_diff, corruption_error,
                                       crash_detectable_difference, detectable_difference, episodes_needed,
                                       km_curve, logrank_pooled, mean_ce, monotone_rates,
                                       pooled_breaking_point, rmst, rmst_diff, seed_t_interval,
                                       seeds_needed, welch_df)
from synbench.metrics.stats import welch_interval

LADDER = np.round(np.arange(0, 0.81, 0.1), 10)  # noise std 0, 0.1, ..., 0.8


def logistic(s, m, w):
    return 1 / (1 + np.exp(-(np.asarray(s) - m) / w))


def simulate(rng, m, w, tau, seeds, episodes, levels=LADDER):
    """One study: per-seed (k, n) on ``levels``, seed centres m_seed ~ Normal(m, tau)."""
    return [(rng.binomial(episodes, logistic(levels, mi, w)), np.full(levels.size, episodes))
            for mi in rng.normal(m, tau, seeds)]


# ------------------------------------------------------------------------------ isotonic fit
def brute_isotonic(y, w):
    """Minimum weighted SSE over all partitions into consecutive blocks with non-decreasing means."""
    L = len(y)
    best, fit = math.inf, None
    for cuts in itertools.product([0, 1], repeat=L - 1):
        bounds = [0] + [i + 1 for i, c in enumerate(cuts) if c] + [L]
        means = [np.dot(w[a:b], y[a:b]) / w[a:b].sum() for a, b in zip(bounds, bounds[1:])]
        if any(m2 < m1 - 1e-12 for m1, m2 in zip(means, means[1:])):
            continue
        f = np.concatenate([np.full(b - a, m) for (a, b), m in zip(zip(bounds, bounds[1:]), means)])
        sse = float(np.dot(w, (y - f) ** 2))
        if sse < best - 1e-12:
            best, fit = sse, f
    return fit


def test_monotone_rates_known_examples():
    assert monotone_rates([0, 1, 2], [4, 4, 4]) == pytest.approx([0, 0.25, 0.5])      # already monotone
    assert monotone_rates([1, 0, 3], [2, 2, 4]) == pytest.approx([0.25, 0.25, 0.75])  # one violator pooled
    # the weights matter: 3/4 then 0/1 pool to 3/5, not to the unweighted 0.375
    assert monotone_rates([3, 0], [4, 1]) == pytest.approx([0.6, 0.6])
    r = monotone_rates([0, 0, 1, 4], [10, 0, 10, 4])                                   # n == 0 skipped
    assert math.isnan(r[1]) and r[[0, 2, 3]] == pytest.approx([0, 0.1, 1])
    assert np.all(np.isnan(monotone_rates([0, 0], [0, 0])))
    with pytest.raises(ValueError):
        monotone_rates([3], [2])


def test_monotone_rates_match_brute_force_scipy_and_batch():
    rng = np.random.default_rng(7)
    for _ in range(300):
        L = int(rng.integers(1, 8))
        n = rng.integers(0, 7, L)
        k = rng.binomial(n, rng.random(L))
        r = monotone_rates(k, n)
        ok = n > 0
        assert np.all(np.isnan(r[~ok]))
        batch = _iso_batch(k[None].astype(float), n[None].astype(float))[0]
        assert np.all(np.isnan(batch[~ok])) and batch[ok] == pytest.approx(r[ok], abs=1e-12)
        if ok.any():
            y, w = k[ok] / n[ok], n[ok].astype(float)
            assert r[ok] == pytest.approx(brute_isotonic(y, w), abs=1e-12)
            assert r[ok] == pytest.approx(isotonic_regression(y, weights=w).x, abs=1e-12)
            assert np.all(np.diff(r[ok]) >= -1e-15)


# ------------------------------------------------------------------------------ breaking point
def test_breaking_point_exact_values():
    lv = [0, 0.1, 0.2, 0.3, 0.4]
    n = np.full(5, 10)
    assert breaking_point(lv, [0, 0, 2, 8, 10], n) == pytest.approx(0.25)   # 0.2 + 0.3 / 0.6 * 0.1
    assert breaking_point(lv, [0, 0, 2, 8, 10], n, target=0.2) == pytest.approx(0.2)
    assert breaking_point(lv, [0, 0, 2, 8, 10], n, target=0.9) == pytest.approx(0.35)
    assert breaking_point(lv, [6, 7, 8, 9, 10], n) == 0.0                     # already broken when clean
    assert breaking_point(lv, [0, 0, 1, 2, 4], n) == math.inf                 # beyond the ladder
    assert breaking_point(lv, [0, 0, 0, 10, 10], n) == pytest.approx(0.25)   # complete separation: finite
    assert math.isnan(breaking_point(lv, [0] * 5, [0] * 5))                   # no data
    # a violator is pooled first: rates 0, 0.6, 0.4, 1 -> 0, 0.5, 0.5, 1: reaches 0.5 at level 1
    assert breaking_point([0, 1, 2, 3], [0, 6, 4, 10], [10] * 4) == pytest.approx(1.0)
    # a level without episodes is skipped: interpolate between its neighbours
    assert breaking_point([0, 1, 2, 3], [0, 0, 10, 10], [10, 0, 10, 10]) == pytest.approx(1.0)
    assert breaking_point([0, 1, 2], [0, 0, 9], [0, 10, 10]) == pytest.approx(1 + 5 / 9)
    assert breaking_point([0, 1, 2], [0, 9, 9], [0, 10, 10]) == 1.0             # first level with data


def test_breaking_point_plateau_at_target():
    n = [10] * 5
    # the curve sits exactly at 0.5 on levels 1..3: the lowest level where it reaches the target
    assert breaking_point([0, 1, 2, 3, 4], [0, 5, 5, 5, 10], n) == pytest.approx(1.0)
    # a plateau below the target is passed, the crossing is after it
    assert breaking_point([0, 1, 2, 3, 4], [2, 2, 2, 6, 10], n) == pytest.approx(2.75)
    # a plateau made by pooling that lands exactly on the target: 4/10, 6/10 -> 0.5, 0.5
    assert breaking_point([0, 1, 2], [0, 6, 4], [10, 10, 10]) == pytest.approx(1.0)
    # exact 0.5 from pooled counts of unequal weight (1/2 and 2/4 -> 3/6)
    assert breaking_point([0, 1, 2], [0, 1, 2], [10, 2, 4]) == pytest.approx(1.0)


def test_breaking_point_invariances():
    rng = np.random.default_rng(3)
    lv = np.arange(6) * 0.1
    for _ in range(200):
        n = rng.integers(1, 12, 6)
        k = rng.binomial(n, np.sort(rng.random(6)))
        bp = breaking_point(lv, k, n)
        # affine change of the severity unit moves the breaking point the same way
        bp2 = breaking_point(3 * lv + 2, k, n)
        assert (bp2 == bp == math.inf) or bp2 == pytest.approx(3 * bp + 2)
        # a strictly increasing relabelling keeps the bracketing levels (and grid-point crossings)
        g = np.exp(5 * lv) - 1
        bpg = breaking_point(g, k, n)
        if math.isfinite(bp):
            i = int(np.searchsorted(lv, bp - 1e-12))
            if abs(lv[i] - bp) < 1e-12:
                assert bpg == pytest.approx(g[i])
            else:
                assert g[i - 1] <= bpg <= g[i]
        else:
            assert bpg == math.inf
        # more crashes anywhere can only break the network earlier (isotonic regression is monotone)
        k_more = np.minimum(n, k + rng.integers(0, 3, 6))
        assert breaking_point(lv, k_more, n) <= bp + 1e-12
        # an already monotone curve is its own isotonic fit
        if np.all(np.diff(k / n) >= 0):
            assert monotone_rates(k, n) == pytest.approx(k / n)


def test_crossing_batch_matches_scalar():
    rng = np.random.default_rng(11)
    n = rng.integers(0, 6, (500, 7)).astype(float)
    k = rng.binomial(n.astype(int), rng.random((500, 7))).astype(float)
    lv = np.linspace(0, 0.6, 7)
    batch = _crossing_batch(lv, _iso_batch(k, n), 0.5)
    ref = np.array([breaking_point(lv, a, b) for a, b in zip(k, n)])
    assert np.array_equal(np.isnan(batch), np.isnan(ref))
    ok = ~np.isnan(ref)
    assert np.array_equal(np.isinf(batch[ok]), np.isinf(ref[ok]))
    fin = ok & np.isfinite(ref)
    assert batch[fin] == pytest.approx(ref[fin], abs=1e-12)


def test_quantiles_handle_infinity():
    x = np.array([1.0, 2.0, np.inf, np.inf])
    assert _quantiles(x, [0.0, 0.5, 1.0]) == [1.0, math.inf, math.inf]
    assert _quantiles(np.array([1.0, 2.0, 3.0]), [0.25]) == pytest.approx([np.quantile([1, 2, 3], 0.25)])
    assert _quantiles(np.array([-np.inf, 0.0, 1.0]), [0.25]) == [-math.inf]


# ------------------------------------------------------------------------------ pooled over seeds
def test_pooled_identical_seeds_huge_n_shrinks_onto_truth():
    lv = np.array([0, 0.1, 0.2, 0.3, 0.4])
    n = np.full(5, 200_000)
    k = (n * np.array([0, 0, 0.2, 0.8, 1])).astype(int)
    r = pooled_breaking_point([(k, n)] * 5, lv, n_boot=500)
    assert r["point"] == pytest.approx(0.25)
    assert 0.249 < r["lo"] <= 0.25 <= r["hi"] < 0.251
    assert r["seeds"] == 5 and r["episodes"] == 5 * 5 * 200_000 and r["censored_share"] == 0
    assert r["per_seed"] == pytest.approx([0.25] * 5)


def test_pooled_censoring_and_empty():
    n = np.full(9, 10)
    never = [(np.array([0, 0, 0, 0, 0, 1, 1, 1, 2]), n)] * 5
    r = pooled_breaking_point(never, LADDER, n_boot=300)
    assert r["point"] == r["lo"] == r["hi"] == math.inf and r["censored_share"] == 1.0
    # a curve that just reaches 0.5 at the top: some replicates beyond the ladder, hi = inf
    edge = [(np.array([0, 0, 0, 0, 1, 1, 2, 3, 5]), n)] * 5
    r = pooled_breaking_point(edge, LADDER, n_boot=1000)
    assert r["point"] == pytest.approx(0.8) and r["hi"] == math.inf and math.isfinite(r["lo"])
    assert 0.1 < r["censored_share"] < 0.9
    r = pooled_breaking_point([(np.zeros(9), np.zeros(9))], LADDER)
    assert r["seeds"] == 0 and math.isnan(r["point"])


def test_pooled_bootstrap_matches_a_plain_loop():
    rng = np.random.default_rng(5)
    data = simulate(rng, 0.4, 0.1, 0.05, 5, 10)
    r = pooled_breaking_point(data, LADDER, n_boot=4000, seed=1)
    K = np.array([k for k, _ in data])
    N = np.array([n for _, n in data])
    loop = []
    for _ in range(1500):
        pick = rng.integers(0, 5, 5)
        ks = sum(rng.binomial(N[i], K[i] / N[i]) for i in pick)
        loop.append(breaking_point(LADDER, ks, N[pick].sum(axis=0)))
    lo, hi = np.quantile(loop, [0.025, 0.975])
    assert r["lo"] == pytest.approx(lo, abs=0.015) and r["hi"] == pytest.approx(hi, abs=0.015)


def test_pooled_bootstrap_is_fast():
    rng = np.random.default_rng(0)
    data = simulate(rng, 0.4, 0.08, 0.05, 5, 10, levels=LADDER[:8])
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        pooled_breaking_point(data, LADDER[:8], n_boot=2000)
        best = min(best, time.perf_counter() - t0)
    assert best < 0.2


def test_point_estimate_unbiased_under_logistic_truth():
    # 2000 studies of S = 5 seeds x E = 10 episodes a level, identical seeds, off-grid centre.
    # Tolerance 0.01 = a tenth of the ladder step; the measured bias is < 0.002 here (chord error).
    rng = np.random.default_rng(2)
    for m, w in [(0.33, 0.08), (0.47, 0.12)]:
        k = rng.binomial(50, logistic(LADDER, m, w), (2000, LADDER.size)).astype(float)
        bp = _crossing_batch(LADDER, _iso_batch(k, np.full(k.shape, 50.0)), 0.5)
        assert np.all(np.isfinite(bp))
        assert abs(bp.mean() - m) < 0.01
        # and the public function agrees on a few of them
        for row, b in zip(k[:5], bp[:5]):
            assert breaking_point(LADDER, row, np.full(LADDER.size, 50)) == pytest.approx(b, abs=1e-12)


def test_interval_coverage_over_simulated_studies():
    # S = 5 seeds with between-seed spread tau = 0.05 of the centre, w = 0.08, E = 10: the docstring
    # reports 0.94 (percentile) and 0.945 (seed t) at 200 studies x n_boot 2000; here 120 x 500.
    rng = np.random.default_rng(123)
    m, studies = 0.43, 120
    boot = seedt = 0
    for i in range(studies):
        data = simulate(rng, m, 0.08, 0.05, 5, 10)
        r = pooled_breaking_point(data, LADDER, n_boot=500, seed=i)
        s = seed_t_interval(data, LADDER)
        boot += r["lo"] <= m <= r["hi"]
        seedt += bool(s["lo"] <= m <= s["hi"])
    assert 0.86 <= boot / studies <= 1.0
    assert 0.88 <= seedt / studies <= 1.0


def test_seed_t_interval():
    n = np.full(5, 100)
    lv = np.arange(5) * 0.1
    seeds = [(np.array([0, 10, 40, 60, 100]), n), (np.array([0, 20, 60, 80, 100]), n),
             (np.array([0, 0, 20, 40, 100]), n)]
    s = seed_t_interval(seeds, lv)
    per = [0.25, 0.175, 0.3 + 0.1 / 6]   # 0.2 + 0.3/0.6 * 0.1, 0.1 + 0.3/0.4 * 0.1, 0.3 + 0.1/0.6 * 0.1
    assert s["per_seed"] == pytest.approx(per)
    half = sps.t.ppf(0.975, 2) * np.std(per, ddof=1) / math.sqrt(3)
    assert s["point"] == pytest.approx(np.mean(per))
    assert (s["lo"], s["hi"]) == pytest.approx((np.mean(per) - half, np.mean(per) + half))
    s = seed_t_interval(seeds + [(np.zeros(5, int), n)], lv)
    assert s["censored_seeds"] == 1 and s["point"] == s["hi"] == math.inf and math.isnan(s["lo"])


# ------------------------------------------------------------------------------ difference
def test_inf_diff_rules():
    d = _inf_diff(np.array([np.inf, 1.0, np.inf, 2.0]), np.array([1.0, np.inf, np.inf, 0.5]))
    assert d[0] == math.inf and d[1] == -math.inf and math.isnan(d[2]) and d[3] == 1.5


def test_breaking_point_diff():
    rng = np.random.default_rng(9)
    a = simulate(rng, 0.55, 0.06, 0.02, 5, 10)
    b = simulate(rng, 0.25, 0.06, 0.02, 5, 10)
    r = breaking_point_diff(a, b, LADDER, n_boot=1000)
    assert r["diff"] == pytest.approx(r["point_a"] - r["point_b"])
    assert r["lo"] <= r["diff"] <= r["hi"] and r["lo"] > 0
    assert r["p_greater"] < 0.01 and r["p_less"] > 0.99 and r["dropped_share"] == 0
    back = breaking_point_diff(b, a, LADDER, n_boot=1000)
    assert back["diff"] == pytest.approx(-r["diff"]) and back["p_less"] < 0.01
    # one side beyond the ladder: ordered correctly, not dropped
    n = np.full(9, 10)
    never = [(np.zeros(9, int), n)] * 5
    r = breaking_point_diff(never, b, LADDER, n_boot=500)
    assert r["diff"] == math.inf and r["hi"] == math.inf and r["dropped_share"] == 0 and r["p_greater"] < 0.01
    # both beyond: every replicate dropped
    r = breaking_point_diff(never, never, LADDER, n_boot=200)
    assert math.isnan(r["diff"]) and r["dropped_share"] == 1.0 and math.isnan(r["lo"])


# ------------------------------------------------------------------------------ survival
def test_km_curve_by_hand():
    t = np.array([1.0, 2, 2, 3, 5, 5, 6])
    c = np.array([1, 1, 0, 0, 1, 0, 0], bool)
    tt, s = km_curve(t, c)
    # 7 at risk: crash at 1 -> 6/7; at 2: 1 crash of 6 -> 6/7 * 5/6; censored at 2, 3; at 5: 1 of 3
    assert tt == pytest.approx([1, 2, 3, 5, 6])
    assert s == pytest.approx([6 / 7, 5 / 7, 5 / 7, 5 / 7 * 2 / 3, 5 / 7 * 2 / 3])
    e1, e2 = km_curve([], [])
    assert e1.size == e2.size == 0
    # RMST to 6 by hand: 1*1 + 1*6/7 + 3*5/7 + 1*10/21
    assert rmst(t, c, 6) == pytest.approx(1 + 6 / 7 + 15 / 7 + 10 / 21)
    assert rmst(t, c, 0.5) == pytest.approx(0.5)


def test_rmst_equals_mean_of_truncated_times_under_administrative_censoring():
    rng = np.random.default_rng(4)
    for _ in range(30):
        horizon = 30.0
        t = rng.exponential(40, 25)
        c = t < horizon
        t = np.where(c, np.round(t, 1), horizon)   # rounding makes ties
        assert rmst(t, c, horizon) == pytest.approx(np.mean(np.minimum(t, horizon)))
        w = np.ones((1, t.size))
        assert _rmst_boot(t, c, horizon, w)[0] == pytest.approx(rmst(t, c, horizon))
        # the weighted vectorised KM equals the KM of the duplicated episodes
        counts = rng.integers(0, 3, t.size)
        dup_t, dup_c = np.repeat(t, counts), np.repeat(c, counts)
        if dup_t.size:
            assert _rmst_boot(t, c, 20.0, counts[None].astype(float))[0] == pytest.approx(rmst(dup_t, dup_c, 20.0))


def test_logrank_pooled_matches_scipy():
    rng = np.random.default_rng(8)
    ta, tb = rng.exponential(60, 40), rng.exponential(25, 40)
    ca, cb = ta < 30, tb < 30
    ta, tb = np.minimum(ta, 30), np.minimum(tb, 30)
    for alt in ["two-sided", "less", "greater"]:
        ref = sps.logrank(sps.CensoredData(uncensored=ta[ca], right=ta[~ca]),
                          sps.CensoredData(uncensored=tb[cb], right=tb[~cb]), alternative=alt)
        r = logrank_pooled(ta, ca, tb, cb, alt)
        assert r["pvalue"] == pytest.approx(ref.pvalue) and r["statistic"] == pytest.approx(ref.statistic)
    assert logrank_pooled(ta, ca, tb, cb, "less")["pvalue"] < 0.01        # A crashes less (lower hazard)
    assert logrank_pooled(ta, ca, tb, cb, "greater")["pvalue"] > 0.99
    with pytest.raises(ValueError):
        logrank_pooled(ta, ca, tb, cb, "lower")


def test_rmst_diff():
    rng = np.random.default_rng(6)
    H = 30.0

    def seed(scale):
        t = rng.exponential(scale, 12)
        return np.minimum(t, H), t < H

    a = [seed(rng.uniform(50, 70)) for _ in range(5)]
    b = [seed(rng.uniform(15, 25)) for _ in range(5)]
    r = rmst_diff(a, b, H, n_boot=1000)
    ra = [rmst(t, c, H) for t, c in a]
    rb = [rmst(t, c, H) for t, c in b]
    assert r["rmst_a"] == pytest.approx(ra) and r["diff"] == pytest.approx(np.mean(ra) - np.mean(rb))
    assert (r["welch_lo"], r["welch_hi"]) == pytest.approx(welch_interval(ra, rb))
    assert r["boot_lo"] <= r["diff"] <= r["boot_hi"] and r["boot_lo"] > 0
    assert r["p_greater"] < 0.01 and r["p_less"] > 0.99 and r["seeds_a"] == r["seeds_b"] == 5
    # identical seeds on both sides: a difference of 0 in the middle of both intervals
    r = rmst_diff(a, a, H, n_boot=500)
    assert r["diff"] == 0 and r["welch_lo"] < 0 < r["welch_hi"] and r["boot_lo"] < 0 < r["boot_hi"]


# ------------------------------------------------------------------------------ corruption error
def test_corruption_error_and_mean():
    assert corruption_error([0.1, 0.2, 0.3], [0.2, 0.4, 0.6]) == pytest.approx(0.5)
    assert corruption_error([0.1, np.nan, 0.3], [0.2, 0.4, 0.2]) == pytest.approx(1.0)  # NaN level dropped
    assert math.isnan(corruption_error([0.1, 0.2], [0.0, 0.0]))
    assert mean_ce({"noise": 0.5, "blur": 1.5, "rain": math.nan}) == (pytest.approx(1.0), 2)
    assert mean_ce([0.8]) == (pytest.approx(0.8), 1)
    mce, used = mean_ce([math.nan])
    assert math.isnan(mce) and used == 0


# ------------------------------------------------------------------------------ power
def test_detectable_difference_and_welch_df_by_hand():
    assert detectable_difference(1.0) == pytest.approx(1.959963985 + 0.841621234)
    assert detectable_difference(0.1, df=8) == pytest.approx((2.306004135 + 0.888889518) * 0.1, rel=1e-8)
    assert detectable_difference(0.1, alpha=0.01, power=0.9) == pytest.approx((2.575829304 + 1.281551566) * 0.1)
    # equal spreads and sizes: 2 (n - 1); Welch's formula otherwise
    assert welch_df(0.2, 5, 0.2, 5) == pytest.approx(8)
    va, vb = 0.3 ** 2 / 4, 0.1 ** 2 / 6
    assert welch_df(0.3, 4, 0.1, 6) == pytest.approx((va + vb) ** 2 / (va ** 2 / 3 + vb ** 2 / 5))
    assert math.isnan(welch_df(0, 5, 0, 5)) and math.isnan(welch_df(0.1, 1, 0.1, 5))


def test_crash_detectable_difference_by_hand():
    # 0/100 vs 0/100: no variance estimate; floor at p = 0.5 / 200
    r = crash_detectable_difference([(0, 100)], [(0, 100)])
    p = 0.5 / 200
    se = math.sqrt(2 * p * (1 - p) / 100)
    assert r["p_floor"] == pytest.approx(p) and r["se"] == pytest.approx(se) and r["df"] is None
    assert r["mdd"] == pytest.approx(2.801585218 * se) and r["floor_a"] and r["floor_b"]
    # five seeds a side, with spread on both: between-seed variances and Welch df
    a = [(2, 20), (5, 20), (3, 20), (8, 20), (4, 20)]
    b = [(1, 20), (0, 20), (2, 20), (1, 20), (3, 20)]
    ra, rb = np.array([k / n for k, n in a]), np.array([k / n for k, n in b])
    r = crash_detectable_difference(a, b)
    se = math.sqrt(ra.var(ddof=1) / 5 + rb.var(ddof=1) / 5)
    df = welch_df(ra.std(ddof=1), 5, rb.std(ddof=1), 5)
    assert r["se"] == pytest.approx(se) and r["df"] == pytest.approx(df)
    assert r["mdd"] == pytest.approx((sps.t.ppf(0.975, df) + sps.t.ppf(0.8, df)) * se)
    # one side without crashes: the floor there (pooled rate 30/200), the estimate on the other side
    z = [(0, 20)] * 5
    r = crash_detectable_difference(a, z)
    assert r["floor_b"] and not r["floor_a"] and r["p_floor"] == pytest.approx(22 / 200)
    assert r["se"] == pytest.approx(math.sqrt(ra.var(ddof=1) / 5 + 22 / 200 * (1 - 22 / 200) / 20 / 5))


def test_seeds_and_episodes_needed_by_hand():
    zz2 = (1.959963985 + 0.841621234) ** 2
    var = 0.05 ** 2 + 0.2 * 0.8 / 20
    assert seeds_needed(0.1, 0.05, 0.2, 20) == math.ceil(2 * zz2 * var / 0.01)  # 16.48 -> 17
    assert seeds_needed(0.1, 0.05, 0.2, 20) == 17
    assert seeds_needed(0.9, 0.0, 0.1, 100) == 2                                # at least 2
    assert seeds_needed(0.0, 0.05, 0.2, 20) == math.inf
    # 17 seeds: how many episodes would do? room = 17 * 0.01 / (2 zz2) - 0.0025
    room = 17 * 0.01 / (2 * zz2) - 0.05 ** 2
    e = episodes_needed(0.1, 0.05, 0.2, 17)
    assert e == math.ceil(0.16 / room) and e <= 20 and seeds_needed(0.1, 0.05, 0.2, e) <= 17
    assert episodes_needed(0.1, 0.2, 0.2, 5) == math.inf     # between-seed spread alone is too much
    assert episodes_needed(0.1, 0.0, 0.0, 5) == 1


@pytest.mark.filterwarnings("ignore:Precision loss occurred")  # the odd simulated group with equal rates
def test_power_statements_by_simulation():
    # The true difference equal to the detectable difference is rejected by Welch's test ~80 % (+-8 %).
    # Rates symmetric about 0.5, so both groups have the same binomial variance as assumed.
    rng = np.random.default_rng(10)
    sims = 3000
    S, E, p, sd = 5, 20, 0.5, 0.05            # seeds, episodes a seed, likelihood, between-seed sd

    def group(pt, shape):
        return rng.binomial(E, np.clip(rng.normal(pt, sd, shape), 0, 1)) / E

    var = sd ** 2 + p * (1 - p) / E
    mdd = detectable_difference(math.sqrt(2 * var / S), df=2 * (S - 1))
    xa, xb = group(p + mdd / 2, (sims, S)), group(p - mdd / 2, (sims, S))
    rejected = sps.ttest_ind(xa, xb, axis=1, equal_var=False).pvalue < 0.05
    assert 0.72 <= rejected.mean() <= 0.88     # measured 0.79
    # plain normal data, the textbook case: df = 8 -> 0.76 to 0.78
    x = rng.normal(0, 1, (sims, S))
    y = rng.normal(detectable_difference(math.sqrt(2 / S), df=2 * (S - 1)), 1, (sims, S))
    assert 0.72 <= np.mean(sps.ttest_ind(y, x, axis=1, equal_var=False).pvalue < 0.05) <= 0.88
    # crash_detectable_difference's se on simulated data is about the true one
    ses = [crash_detectable_difference([(int(k), E) for k in np.rint(group(p, S) * E)],
                                       [(int(k), E) for k in np.rint(group(p, S) * E)])["se"] for _ in range(300)]
    assert np.median(ses) == pytest.approx(math.sqrt(2 * var / S), rel=0.2)
    # seeds_needed: with that many seeds a side the Welch test has about the stated power
    n = int(seeds_needed(0.1, sd, p, E))
    xa, xb = group(p + 0.05, (sims, n)), group(p - 0.05, (sims, n))
    rejected = sps.ttest_ind(xa, xb, axis=1, equal_var=False).pvalue < 0.05
    assert 0.72 <= rejected.mean() <= 0.88
