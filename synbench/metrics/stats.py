"""Statistics for the report: rate intervals, exact tests on crash counts, intervals over seeds and
bootstrap intervals on metric differences (of crash likelihood too: crash_bootstrap, seeds then episodes).

Conventions: a "rate" is k events in n trials; ``alternative="less"`` means the claim p1 < p2 (or
mean(a) < mean(b)); every interval is two-sided at ``conf`` (0.95 by default).
"""
from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np
from scipy import stats as sps

Z95 = 1.959963984540054
ALTERNATIVES = ("less", "greater", "two-sided")


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for k successes in n trials (95 % by default); (0, 1) when n == 0.

    The bounds are exactly 0 at k = 0 and 1 at k = n (SciPy sets them so; the report's error bars
    need lo <= k/n <= hi).
    """
    if n <= 0:
        return 0.0, 1.0
    conf = math.erf(z / math.sqrt(2))  # two-sided level of z: 0.95 for Z95
    ci = sps.binomtest(k, n).proportion_ci(confidence_level=conf, method="wilson")
    return float(ci.low), float(ci.high)


def _check(k1: int, n1: int, k2: int, n2: int, alternative: str) -> None:
    if alternative not in ALTERNATIVES:
        raise ValueError(f"alternative must be one of {ALTERNATIVES}, got {alternative!r}")
    if not (0 <= k1 <= n1 and 0 <= k2 <= n2):
        raise ValueError(f"need 0 <= k <= n, got {k1}/{n1} and {k2}/{n2}")


def _log_comb(n: int) -> np.ndarray:
    """log C(n, k) for k = 0..n."""
    k = np.arange(n + 1)
    return np.array([math.lgamma(n + 1) - math.lgamma(i + 1) - math.lgamma(n - i + 1) for i in k])


# ------------------------------------------------------------------------------ exact 2x2 tests
def _table(k1: int, n1: int, k2: int, n2: int) -> list[list[int]]:
    """The 2x2 table SciPy expects: one column per sample, events in the first row."""
    return [[k1, k2], [n1 - k1, n2 - k2]]


def fisher_exact(k1: int, n1: int, k2: int, n2: int, alternative: str = "two-sided") -> float:
    """Fisher's exact test of p1 = k1/n1 against p2 = k2/n2 (conditional on the total k1 + k2).

    "less": P(K1 <= k1), the claim p1 < p2; "greater": P(K1 >= k1); two-sided: the tables no
    likelier than the observed one. Returns the p-value (``scipy.stats.fisher_exact``).
    """
    _check(k1, n1, k2, n2, alternative)
    return float(sps.fisher_exact(_table(k1, n1, k2, n2), alternative=alternative).pvalue)


def barnard_exact(k1: int, n1: int, k2: int, n2: int, alternative: str = "two-sided",
                  grid: int = 2001) -> float:
    """Barnard's unconditional exact test with the pooled Wald statistic (SciPy's default).

    T = (p1 - p2) / sqrt(p (1 - p) (1/n1 + 1/n2)), p the pooled rate; the p-value is the supremum
    over the common rate pi in [0, 1] of P_pi(T <= T_obs) ("less"), P_pi(T >= T_obs) ("greater")
    or P_pi(|T| >= |T_obs|), with K1 ~ Bin(n1, pi), K2 ~ Bin(n2, pi) independent. The supremum is
    found on a ``grid`` of pi values and refined by golden-section search around the best one.
    More powerful than Fisher's test when the row totals (episodes) are fixed by design, as here.

    Hand-written because ``scipy.stats.barnard_exact`` is not exact enough here: it decides ties in
    T in floating point and misses tables tied with the observed one (0/160 vs 4/160: 0.02442
    instead of 0.02462), and its optimiser can only undershoot the supremum.
    """
    _check(k1, n1, k2, n2, alternative)
    if n1 == 0 or n2 == 0:
        return 1.0
    x1 = np.arange(n1 + 1)[:, None]
    x2 = np.arange(n2 + 1)[None, :]
    p1, p2 = x1 / n1, x2 / n2
    pooled = (x1 + x2) / (n1 + n2)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (p1 - p2) / np.sqrt(pooled * (1 - pooled) * (1 / n1 + 1 / n2))
    t[p1 == p2] = 0.0  # 0/0 where both rates are equal
    t_obs = t[k1, k2]
    eps = 1e-12  # ties in T count as "at least as extreme"
    if alternative == "less":
        extreme = t <= t_obs + eps
    elif alternative == "greater":
        extreme = t >= t_obs - eps
    else:
        extreme = np.abs(t) >= abs(t_obs) - eps
    # P_pi(extreme) = sum_s A_s pi^s (1 - pi)^(N - s), A_s = sum of C(n1,x1) C(n2,x2) over the extreme
    # tables with x1 + x2 = s: N + 1 terms instead of (n1 + 1)(n2 + 1)
    n = n1 + n2
    logc = (_log_comb(n1)[:, None] + _log_comb(n2)[None, :])
    s_all = np.broadcast_to(x1 + x2, logc.shape)
    log_a = np.full(n + 1, -np.inf)
    for s_val in np.unique(s_all[extreme]):
        v = logc[extreme & (s_all == s_val)]
        log_a[s_val] = v.max() + math.log(np.exp(v - v.max()).sum())
    ks = np.nonzero(np.isfinite(log_a))[0]
    la = log_a[ks]

    def pvalue(pi: np.ndarray) -> np.ndarray:
        pi = np.clip(np.atleast_1d(np.asarray(pi, dtype=float)), 1e-300, 1 - 1e-16)
        terms = la[None, :] + ks[None, :] * np.log(pi)[:, None] + (n - ks)[None, :] * np.log1p(-pi)[:, None]
        return np.exp(terms).sum(axis=1)

    pis = np.linspace(0.0, 1.0, grid)
    vals = pvalue(pis)
    j = int(np.argmax(vals))
    lo, hi = pis[max(j - 1, 0)], pis[min(j + 1, grid - 1)]
    g = (math.sqrt(5) - 1) / 2
    for _ in range(60):  # golden-section search for the local maximum in [lo, hi]
        c, d = hi - g * (hi - lo), lo + g * (hi - lo)
        if pvalue(c)[0] >= pvalue(d)[0]:
            hi = d
        else:
            lo = c
    return float(min(1.0, max(vals[j], pvalue((lo + hi) / 2)[0])))


CRASH_TESTS: dict[str, Callable[..., float]] = {"barnard": barnard_exact, "fisher": fisher_exact}


# ------------------------------------------------------------------------------ over seeds
def mean_std(x: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof = 1; NaN when fewer than 2 values)."""
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return math.nan, math.nan
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else math.nan


def t_interval(x: Sequence[float], conf: float = 0.95) -> tuple[float, float]:
    """Student-t confidence interval of the mean (e.g. over training seeds); NaNs below 2 values."""
    from scipy.stats import t as student_t

    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    if a.size < 2:
        return math.nan, math.nan
    half = student_t.ppf(0.5 + conf / 2, a.size - 1) * a.std(ddof=1) / math.sqrt(a.size)
    return float(a.mean() - half), float(a.mean() + half)


def welch_interval(a: Sequence[float], b: Sequence[float], conf: float = 0.95) -> tuple[float, float]:
    """Welch (unequal-variance) t interval for mean(a) - mean(b); NaNs when a group has < 2 values."""
    from scipy.stats import t as student_t

    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.size < 2 or b.size < 2:
        return math.nan, math.nan
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = math.sqrt(va + vb)
    d = float(a.mean() - b.mean())
    if se == 0:
        return d, d
    dof = (va + vb) ** 2 / (va ** 2 / (a.size - 1) + vb ** 2 / (b.size - 1))
    half = student_t.ppf(0.5 + conf / 2, dof) * se
    return d - half, d + half


def welch_p(a: Sequence[float], b: Sequence[float]) -> float:
    """Two-sided p of Welch's t test of mean(a) = mean(b), the test :func:`welch_interval` inverts; NaN when a
    group has < 2 values; with no spread at all, 0 if the means differ, else 1."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.size < 2 or b.size < 2:
        return math.nan
    if a.var() == 0 and b.var() == 0:
        return 0.0 if a.mean() != b.mean() else 1.0
    return float(sps.ttest_ind(a, b, equal_var=False).pvalue)


def welch_one_sided(a: Sequence[float], b: Sequence[float], direction: str) -> float:
    """One-sided p of Welch's t test for mean(a) < mean(b) (``direction`` "less") or > ("greater"); NaN when a
    group has < 2 values; with no spread at all, 0 if the means differ that way, else 1."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.size < 2 or b.size < 2:
        return math.nan
    if a.var() == 0 and b.var() == 0:
        d = a.mean() - b.mean()
        return 0.0 if (d < 0 if direction == "less" else d > 0) else 1.0
    return float(sps.ttest_ind(a, b, equal_var=False, alternative=direction).pvalue)


def seed_means(groups: Sequence[np.ndarray]) -> np.ndarray:
    """(seeds,) the mean of each run's finite values (a run with none is left out)."""
    return np.array([g.mean() for g in _groups(list(groups))]) if len(groups) else np.zeros(0)


def two_sided(p_less: float, p_greater: float) -> float:
    """Two-sided p from the two one-sided ones (bootstrap shares or exact tests): min(1, 2 min(p_less, p_greater))."""
    if not (np.isfinite(p_less) and np.isfinite(p_greater)):
        return math.nan
    return float(min(1.0, 2.0 * min(p_less, p_greater)))


#: report.multiplicity -> what the adjustment controls
ADJUSTMENTS = {
    "holm": "Holm's step-down: the family-wise error rate (the chance of any false verdict) <= alpha",
    "bh": "Benjamini-Hochberg: the false-discovery rate (the expected share of false verdicts among the decided) "
          "<= alpha",
    "none": "no adjustment: each test at alpha on its own",
}


def adjust_p(p: Sequence[float], method: str = "holm") -> np.ndarray:
    """p-values (m,) adjusted for the m tests among them with a finite p (NaN stays NaN, and is not counted):
    Holm: p_(i) -> max_{j <= i} min(1, (m - j + 1) p_(j)) over the ascending order; BH: p_(i) -> min_{j >= i}
    min(1, m p_(j) / j); none: unchanged. A test is decided at level alpha when its adjusted p < alpha."""
    if method not in ADJUSTMENTS:
        raise ValueError(f"multiplicity method {method!r}; valid: {', '.join(ADJUSTMENTS)}")
    p = np.asarray(p, dtype=float)
    out = np.full(p.shape, math.nan)
    ok = np.flatnonzero(np.isfinite(p))
    m = ok.size
    if m == 0 or method == "none":
        out[ok] = p[ok]
        return out
    order = ok[np.argsort(p[ok], kind="stable")]
    ps = p[order]
    if method == "holm":
        adj = np.maximum.accumulate(np.minimum(1.0, (m - np.arange(m)) * ps))
    else:
        adj = np.minimum.accumulate((np.minimum(1.0, m * ps / np.arange(1, m + 1)))[::-1])[::-1]
    out[order] = adj
    return out


# ------------------------------------------------------------------------------ bootstrap
def _resample_mean(groups: list[np.ndarray], rng: np.random.Generator, n_boot: int) -> np.ndarray:
    """Two-level bootstrap of the pooled mean: resample runs (seeds), then values within each run.

    With one run this is the ordinary bootstrap of the mean (``scipy.stats.bootstrap``); SciPy has
    no two-level bootstrap. Returns (n_boot,) replicates.
    """
    if len(groups) == 1 and groups[0].size > 1:  # SciPy needs two or more values
        return sps.bootstrap((groups[0],), np.mean, n_resamples=n_boot, method="percentile",
                             rng=rng).bootstrap_distribution
    n_runs = len(groups)
    pick = rng.integers(0, n_runs, (n_boot, n_runs)) if n_runs > 1 else np.zeros((n_boot, 1), dtype=int)
    total = np.zeros(n_boot)
    count = np.zeros(n_boot)
    for j in range(pick.shape[1]):          # slot j of each replicate holds run pick[:, j]
        for i, g in enumerate(groups):
            rows = np.nonzero(pick[:, j] == i)[0]
            if rows.size:
                total[rows] += g[rng.integers(0, g.size, (rows.size, g.size))].sum(axis=1)
                count[rows] += g.size
    return total / count


def _groups(x: np.ndarray | Sequence[np.ndarray]) -> list[np.ndarray]:
    """A flat array is one run; a list of arrays is one array per run. NaNs are dropped."""
    gs = [np.asarray(x, dtype=float)] if np.ndim(x[0] if len(x) else 0) == 0 else [np.asarray(g, float) for g in x]
    gs = [g[np.isfinite(g)] for g in gs]
    return [g for g in gs if g.size]


def bootstrap_mean_ci(x, n_boot: int = 2000, conf: float = 0.95, seed: int = 0) -> tuple[float, float, float]:
    """(mean, lo, hi): percentile bootstrap interval of the pooled mean of ``x`` (array or list of runs)."""
    gs = _groups(x)
    if not gs:
        return math.nan, math.nan, math.nan
    reps = _resample_mean(gs, np.random.default_rng(seed), n_boot)
    mean = float(np.concatenate(gs).mean())
    lo, hi = np.quantile(reps, [(1 - conf) / 2, (1 + conf) / 2])
    return mean, float(lo), float(hi)


def bootstrap_diff(a, b, n_boot: int = 2000, conf: float = 0.95, seed: int = 0) -> dict:
    """Percentile bootstrap of mean(a) - mean(b), each side an array or a list of per-run arrays.

    Returns {"diff", "lo", "hi", "p_less", "p_greater", "n_a", "n_b"}: p_less is the bootstrap
    share of replicates with diff >= 0 (small when the data say mean(a) < mean(b)), p_greater
    the share with diff <= 0. NaNs when a side is empty.
    """
    ga, gb = _groups(a), _groups(b)
    if not ga or not gb:
        return {"diff": math.nan, "lo": math.nan, "hi": math.nan, "p_less": math.nan,
                "p_greater": math.nan, "n_a": 0, "n_b": 0}
    rng = np.random.default_rng(seed)
    reps = _resample_mean(ga, rng, n_boot) - _resample_mean(gb, rng, n_boot)
    diff = float(np.concatenate(ga).mean() - np.concatenate(gb).mean())
    lo, hi = np.quantile(reps, [(1 - conf) / 2, (1 + conf) / 2])
    return {"diff": diff, "lo": float(lo), "hi": float(hi),
            "p_less": float((np.sum(reps >= 0) + 1) / (n_boot + 1)),
            "p_greater": float((np.sum(reps <= 0) + 1) / (n_boot + 1)),
            "n_a": int(sum(g.size for g in ga)), "n_b": int(sum(g.size for g in gb))}


# ------------------------------------------------------------------------------ crashes over seeds
def crash_indicators(k: int, n: int) -> np.ndarray:
    """(n,) float array of one trained instance's crash indicator per episode, k ones then zeros.

    The order does not matter to the bootstrap: resampling a 0/1 array depends only on k and n, so
    per-run counts (conditions.parquet) and per-episode flags (episodes.parquet) give the same test.
    """
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got {k}/{n}")
    return (np.arange(n) < k).astype(float)


def crash_bootstrap(a: Sequence[tuple[int, int]], b: Sequence[tuple[int, int]], n_boot: int = 2000,
                    conf: float = 0.95, seed: int = 0) -> dict:
    """Two-level bootstrap (seeds, then episodes) of crash likelihood(A) - crash likelihood(B).

    ``a``, ``b``: one (crashed episodes, episodes) pair per trained instance (seed); runs with no
    episodes are left out. The unit resampled first is the trained instance, so crashes piled up in
    one seed weigh as one instance, not as many independent episodes. Returns bootstrap_diff's dict
    (diff in likelihood, percentile interval at ``conf``, bootstrap one-sided p_less / p_greater)
    plus "seeds_a", "seeds_b" (instances with episodes) and "crash_seeds_a", "crash_seeds_b"
    (instances with at least one crash).
    """
    ga = [crash_indicators(int(k), int(n)) for k, n in a if n > 0]
    gb = [crash_indicators(int(k), int(n)) for k, n in b if n > 0]
    out = bootstrap_diff(ga, gb, n_boot=n_boot, conf=conf, seed=seed)
    out.update(seeds_a=len(ga), seeds_b=len(gb), crash_seeds_a=sum(int(g.sum() > 0) for g in ga),
               crash_seeds_b=sum(int(g.sum() > 0) for g in gb))
    return out
