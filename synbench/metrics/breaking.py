"""Where does each network break: statistics on severity ladders.

Data model: a network has S trained instances (seeds, typically 5); each instance drove E episodes
(typically 5-20) at each of L severities of a ladder (``levels``, (L,), strictly increasing, level 0
= clean first, e.g. noise std 0, 0.1, ..., 0.8). Per episode we know ``crashed`` (bool) and
``time_s`` (seconds driven until the crash, or until the episode's end: right-censored when not
crashed). Per seed and level this gives a crash count k and an episode count n; ``(k, n)`` below are
(L,) arrays of one seed, ``per_seed`` a list of such pairs, one per trained instance. Seeds are the
unit of evidence: every interval resamples (or averages over) seeds first.

Conventions (as in :mod:`synbench.metrics.stats`): ``alternative="less"`` is the claim A < B;
intervals are two-sided at ``conf``; p_less / p_greater are bootstrap one-sided p-values.
A breaking point of ``+inf`` means "beyond the ladder" (the crash curve never reaches the target:
right-censored at the last level), NaN means "no data".
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np
from scipy import stats as sps

from synbench.metrics.stats import ALTERNATIVES, t_interval, welch_interval

_EPS = 1e-12  # a rate within _EPS below the target counts as reaching it (float sums of counts)


# ------------------------------------------------------------------------------ isotonic crash curve
def monotone_rates(k, n) -> np.ndarray:
    """Isotonic (non-decreasing) least-squares fit of the crash rates k/n over the ladder.

    ``k``, ``n``: (L,) crash and episode counts (non-negative; n may be any non-negative weight).
    Pool-adjacent-violators with weights n: minimises sum n_i (r_i - k_i/n_i)^2 subject to
    r_1 <= ... <= r_L; each fitted value is the pooled rate sum(k)/sum(n) of its block. Levels with
    n == 0 carry no information: they are skipped and NaN in the (L,) float result.
    """
    k = np.asarray(k, dtype=float)
    n = np.asarray(n, dtype=float)
    if k.shape != n.shape or k.ndim != 1:
        raise ValueError(f"k and n must be (L,) arrays of one shape, got {k.shape} and {n.shape}")
    if np.any(n < 0) or np.any(k < 0) or np.any(k > n):
        raise ValueError("need 0 <= k <= n")
    out = np.full(k.shape, np.nan)
    idx = np.nonzero(n > 0)[0]
    blocks: list[list[float]] = []  # [sum k, sum n, count of levels]
    for i in idx:
        blocks.append([k[i], n[i], 1])
        # merge while the last block's rate is below the one before (compare k1/n1 > k2/n2 exactly)
        while len(blocks) > 1 and blocks[-2][0] * blocks[-1][1] > blocks[-1][0] * blocks[-2][1]:
            kk, nn, cc = blocks.pop()
            blocks[-1][0] += kk
            blocks[-1][1] += nn
            blocks[-1][2] += cc
    pos = 0
    for kk, nn, cc in blocks:
        out[idx[pos:pos + cc]] = kk / nn
        pos += cc
    return out


def _iso_batch(k: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Weighted isotonic fit of B curves at once: (B, L) counts -> (B, L) rates (NaN where n == 0).

    Uses the min-max formula r_i = max_{j<=i} min_{l>=i} avg(j..l), avg the pooled rate of levels
    j..l; O(B L^2) memory, vectorised (the ladders here have L <= ~20). Equal to monotone_rates row
    by row (levels with n == 0 only duplicate blocks of their neighbours, so they drop out).
    """
    k = np.asarray(k, dtype=float)
    n = np.asarray(n, dtype=float)
    B, L = k.shape
    ck = np.concatenate([np.zeros((B, 1)), np.cumsum(k, axis=1)], axis=1)
    cn = np.concatenate([np.zeros((B, 1)), np.cumsum(n, axis=1)], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        avg = (ck[:, None, 1:] - ck[:, :-1, None]) / (cn[:, None, 1:] - cn[:, :-1, None])  # [b, j, l]
    lower = np.tril(np.ones((L, L), dtype=bool), -1)  # l < j: not a block
    avg = np.where(lower[None], np.inf, avg)
    # m[b, j, i] = min_{l >= i} avg[b, j, l]  (reverse cumulative min along l)
    m = np.minimum.accumulate(avg[:, :, ::-1], axis=2)[:, :, ::-1]
    m = np.where(lower[None], -np.inf, m)  # keep j <= i only
    with np.errstate(invalid="ignore"):
        out = np.max(m, axis=1)
    out[n <= 0] = np.nan
    return out


def _crossing_batch(levels: np.ndarray, rates: np.ndarray, target: float) -> np.ndarray:
    """Breaking points of B isotonic curves: (B, L) rates (NaN = no data) -> (B,) severities."""
    B, L = rates.shape
    valid = np.isfinite(rates)
    reached = valid & (rates >= target - _EPS)
    hit = reached.any(axis=1)
    i = np.argmax(reached, axis=1)                               # first level at/above target
    # the last level with data before i (-1 when i is the first level with data)
    prev_idx = np.where(valid, np.arange(L)[None, :], -1)
    prev_idx = np.maximum.accumulate(prev_idx, axis=1)
    prev_idx = np.concatenate([np.full((B, 1), -1), prev_idx[:, :-1]], axis=1)
    rows = np.arange(B)
    j = prev_idx[rows, i]
    ri = rates[rows, i]
    rj = np.where(j >= 0, rates[rows, np.maximum(j, 0)], np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.clip((target - rj) / (ri - rj), 0.0, 1.0)
    lj = levels[np.maximum(j, 0)]
    out = np.where(j >= 0, lj + frac * (levels[i] - lj), levels[i])
    out = np.where(hit, out, np.inf)
    return np.where(valid.any(axis=1), out, np.nan)


def _levels(levels) -> np.ndarray:
    lv = np.asarray(levels, dtype=float)
    if lv.ndim != 1 or lv.size == 0 or np.any(np.diff(lv) <= 0) or not np.all(np.isfinite(lv)):
        raise ValueError(f"levels must be a finite, strictly increasing (L,) array, got {levels!r}")
    return lv


def breaking_point(levels, k, n, target: float = 0.5) -> float:
    """The severity where the isotonic crash curve first reaches ``target`` (a nonparametric ED50).

    ``levels``: (L,) severities (strictly increasing, in the ladder's unit, e.g. noise std);
    ``k``, ``n``: (L,) crash and episode counts at each level. Estimator: the isotonic
    (pool-adjacent-violators, weights n) fit of the rates k/n (:func:`monotone_rates`), then linear
    interpolation between the last level below ``target`` and the first level at or above it.
    Plateaus and ties: the result is the lowest severity where the interpolated curve reaches the
    target, so a curve equal to the target on a plateau of levels gives that plateau's first level.
    Unlike a logistic-regression ED50 this stays finite and well-defined under complete separation
    (0 % crashes below some level, 100 % above), where the logistic MLE diverges, and it does not
    assume a curve shape.

    Bias (measured, 20 000 simulated pools of 50 episodes a level, ladder 0, 0.1, ..., 0.8, logistic
    truth of centre m and scale w): |mean - m| <= 0.002 for w = 0.08 and 0.15 and <= 0.006 for the
    steep w = 0.03; that is the chord error of linear interpolation between levels (zero when m is
    a level or the curve is locally straight), not the isotonic fit.

    Returns the severity (level units): ``levels[0]`` (the first level with episodes) when the curve
    is already >= target there; ``+inf`` when the curve never reaches the target ("beyond the
    ladder", right-censored at the last level); NaN when there are no episodes at all. Levels with
    n == 0 are skipped.
    """
    lv = _levels(levels)
    rates = monotone_rates(k, n)
    if rates.shape != lv.shape:
        raise ValueError(f"levels {lv.shape} and counts {rates.shape} differ in length")
    return float(_crossing_batch(lv, rates[None, :], target)[0])


# ------------------------------------------------------------------------------ pooled over seeds
def _stack(per_seed: Sequence[tuple], L: int) -> tuple[np.ndarray, np.ndarray]:
    """(S, L) counts of the seeds that have episodes; raises on shape or count errors."""
    ks, ns = [], []
    for k, n in per_seed:
        k = np.asarray(k, dtype=float)
        n = np.asarray(n, dtype=float)
        if k.shape != (L,) or n.shape != (L,):
            raise ValueError(f"each seed needs (L,) = ({L},) counts, got {k.shape} and {n.shape}")
        if np.any(k < 0) or np.any(k > n):
            raise ValueError("need 0 <= k <= n")
        if n.sum() > 0:
            ks.append(k)
            ns.append(n)
    if not ks:
        return np.zeros((0, L)), np.zeros((0, L))
    return np.array(ks), np.array(ns)


def boot_counts(K: np.ndarray, N: np.ndarray, rng: np.random.Generator, n_boot: int) -> tuple[np.ndarray, np.ndarray]:
    """Two-level bootstrap of per-seed counts K, N (S, L): (k*, n*) pooled over the drawn seeds, each (n_boot, L).

    Replicate: draw S seeds with replacement; for each drawn seed and level, k* ~ Binomial(n, k/n)
    (= resampling its n episodes with replacement); pool k*, n over the drawn seeds.
    """
    S = K.shape[0]
    pick = rng.integers(0, S, (n_boot, S))
    n_pick = N[pick]                                             # (B, S, L)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(N > 0, K / N, 0.0)
    k_star = rng.binomial(n_pick.astype(np.int64), p[pick])
    return k_star.sum(axis=1), n_pick.sum(axis=1)


def _boot_pooled(K: np.ndarray, N: np.ndarray, levels: np.ndarray, target: float,
                 rng: np.random.Generator, n_boot: int) -> np.ndarray:
    """(n_boot,) two-level bootstrap replicates of the pooled breaking point (:func:`boot_counts`)."""
    return _crossing_batch(levels, _iso_batch(*boot_counts(K, N, rng, n_boot)), target)


def _quantiles(x: np.ndarray, qs: Sequence[float]) -> list[float]:
    """np.quantile's linear method on values that may be +-inf (np.quantile gives NaN there).

    Between a -inf and anything the quantile is -inf, between anything finite and +inf it is +inf.
    """
    x = np.sort(np.asarray(x, dtype=float))
    if x.size == 0:
        return [math.nan for _ in qs]
    out = []
    for q in qs:
        h = (x.size - 1) * q
        lo = int(math.floor(h))
        hi = min(lo + 1, x.size - 1)
        f = h - lo
        a, b = x[lo], x[hi]
        if f == 0 or a == b:
            out.append(float(a))
        elif a == -np.inf:
            out.append(-math.inf)
        elif b == np.inf:
            out.append(math.inf)
        else:
            out.append(float(a + f * (b - a)))
    return out


def pooled_breaking_point(per_seed: Sequence[tuple], levels, target: float = 0.5, n_boot: int = 2000,
                          conf: float = 0.95, seed: int = 0) -> dict:
    """Breaking point of one network from its seeds' pooled counts, with a two-level bootstrap interval.

    ``per_seed``: one (k (L,), n (L,)) pair of crash and episode counts per trained instance, all on
    the same ``levels`` (L,). Seeds without any episode are left out.

    point: :func:`breaking_point` of the pooled counts (sum over seeds), i.e. the crossing of the
    seed-pooled crash curve. Interval: percentile bootstrap at ``conf`` over ``n_boot`` replicates,
    each resampling seeds with replacement and then each seed's episodes (k* ~ Binomial(n, k/n) per
    level), recomputing the pooled breaking point (vectorised: 2000 x 5 seeds x 8 levels in ~10 ms). Replicates at +inf (never reaching the target) are kept, so ``hi`` (or even
    ``lo``) can be +inf: "beyond the ladder".

    Returns {"point", "lo", "hi" (level units), "seeds" (instances with episodes), "episodes"
    (total), "censored_share" (share of replicates at +inf), "per_seed" (list of each seed's own
    breaking point)}; NaNs (and seeds = 0) when there are no episodes.

    Coverage (measured; 200 simulated studies per setting, n_boot 2000, conf 0.95, Monte Carlo
    SE +-0.015): logistic truth p(s) = 1 / (1 + exp(-(s - m_seed) / w)) with m_seed ~ Normal(m, tau)
    per seed, ladder 0, 0.1, ..., 0.8 (L = 9), S = 5 seeds, E episodes per seed and level; the
    target is the population crossing m (the seed-averaged curve crosses 0.5 at m by symmetry).

    ====  =====  =====  ==  =================  ====================
    m     w      tau    E   this (percentile)  :func:`seed_t_interval`
    ====  =====  =====  ==  =================  ====================
    0.40  0.08   0      10  0.99               0.97
    0.40  0.08   0.05   5   0.985              0.945
    0.40  0.08   0.05   10  0.99               0.96
    0.40  0.08   0.05   20  0.965              0.96
    0.40  0.08   0.10   10  0.955              0.945
    0.43  0.08   0.05   10  0.94               0.945
    0.43  0.15   0.05   10  0.985              0.97
    0.43  0.03   0.05   10  0.90               0.965
    0.43  0.03   0.10   10  0.91               0.965
    0.43  0.08   0.15   20  0.895              0.955
    0.43  0.03   0.15   20  0.915              0.96
    ====  =====  =====  ==  =================  ====================

    So the two-level percentile interval is conservative (0.96-0.99) when the within-seed binomial
    noise dominates (shallow curves, small spread between seeds: resampling episodes inside seeds
    that were themselves resampled counts that noise twice) and runs narrow (~0.90) when the
    between-seed spread dominates (steep curves or tau large against the ladder step: 5 clusters,
    the seed resample shrinks the between-seed variance by (S - 1) / S). :func:`seed_t_interval`
    held 0.945-0.97 throughout; quote it for claims about the population of trained instances,
    and this one as "where the pooled curve crosses" with its censoring share.
    """
    lv = _levels(levels)
    K, N = _stack(per_seed, lv.size)
    if K.shape[0] == 0:
        return {"point": math.nan, "lo": math.nan, "hi": math.nan, "seeds": 0, "episodes": 0,
                "censored_share": math.nan, "per_seed": []}
    point = breaking_point(lv, K.sum(axis=0), N.sum(axis=0), target)
    reps = _boot_pooled(K, N, lv, target, np.random.default_rng(seed), n_boot)
    lo, hi = _quantiles(reps, [(1 - conf) / 2, (1 + conf) / 2])
    return {"point": point, "lo": lo, "hi": hi, "seeds": int(K.shape[0]), "episodes": int(N.sum()),
            "censored_share": float(np.mean(np.isposinf(reps))),
            "per_seed": [breaking_point(lv, k, n, target) for k, n in zip(K, N)]}


def seed_t_interval(per_seed: Sequence[tuple], levels, target: float = 0.5, conf: float = 0.95) -> dict:
    """Student-t interval (df = S - 1) of the mean of the seeds' own breaking points.

    ``per_seed`` and ``levels`` as in :func:`pooled_breaking_point`. Each trained instance gets its
    :func:`breaking_point`; the interval is ``stats.t_interval`` of those S values, so it targets
    the mean breaking point over the population of trained instances (the same as the pooled
    curve's crossing when the seeds' curves spread symmetrically). Measured coverage at 0.95 in the
    settings of :func:`pooled_breaking_point`'s docstring: 0.945-0.97 (a study with a censored seed
    counted as not covering).

    Returns {"point" (mean), "lo", "hi" (level units), "per_seed" (S values), "seeds",
    "censored_seeds"}. A seed whose curve never reaches the target (+inf) makes the mean undefined
    as a number: then point = hi = +inf and lo = NaN. NaNs with fewer than 2 seeds.
    """
    lv = _levels(levels)
    K, N = _stack(per_seed, lv.size)
    bps = [breaking_point(lv, k, n, target) for k, n in zip(K, N)]
    a = np.asarray(bps, dtype=float)
    cens = int(np.sum(np.isposinf(a)))
    out = {"per_seed": bps, "seeds": len(bps), "censored_seeds": cens}
    if cens:
        return {**out, "point": math.inf, "lo": math.nan, "hi": math.inf}
    if a.size < 2:
        return {**out, "point": float(a.mean()) if a.size else math.nan, "lo": math.nan, "hi": math.nan}
    lo, hi = t_interval(a, conf)
    return {**out, "point": float(a.mean()), "lo": lo, "hi": hi}


def _inf_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a - b with +inf = "beyond the ladder": inf - finite = +inf, finite - inf = -inf, inf - inf = NaN."""
    with np.errstate(invalid="ignore"):
        return np.asarray(a, dtype=float) - np.asarray(b, dtype=float)  # IEEE does exactly this


def breaking_point_diff(per_seed_a: Sequence[tuple], per_seed_b: Sequence[tuple], levels,
                        target: float = 0.5, n_boot: int = 2000, conf: float = 0.95, seed: int = 0) -> dict:
    """Pooled breaking point of A minus that of B, with the two-level bootstrap on each side.

    ``per_seed_a``, ``per_seed_b``: per-seed (k (L,), n (L,)) counts on the same ``levels``; each
    side's seeds (then episodes) are resampled independently as in :func:`pooled_breaking_point`.
    Positive = A breaks at a higher severity (more robust).

    Infinities: a replicate where one side never reaches the target is ordered correctly
    (A = +inf, B finite: +inf; A finite, B = +inf: -inf); a replicate where both are +inf has no
    defined difference: NaN, dropped from the interval and the p-values, and counted in
    "dropped_share". The point ``diff`` follows the same rule (NaN when both points are +inf).

    Returns {"diff", "lo", "hi" (level units, percentile interval of the kept replicates; may be
    +-inf), "p_less", "p_greater", "dropped_share", "point_a", "point_b"}. As in
    ``stats.bootstrap_diff``: p_less = share of kept replicates with diff >= 0 (small when the data
    say A breaks earlier than B), p_greater = share with diff <= 0, both (count + 1) / (kept + 1).
    NaNs when a side has no episodes or every replicate is dropped.
    """
    lv = _levels(levels)
    Ka, Na = _stack(per_seed_a, lv.size)
    Kb, Nb = _stack(per_seed_b, lv.size)
    nan = {"diff": math.nan, "lo": math.nan, "hi": math.nan, "p_less": math.nan, "p_greater": math.nan,
           "dropped_share": math.nan, "point_a": math.nan, "point_b": math.nan}
    if Ka.shape[0] == 0 or Kb.shape[0] == 0:
        return nan
    pa = breaking_point(lv, Ka.sum(axis=0), Na.sum(axis=0), target)
    pb = breaking_point(lv, Kb.sum(axis=0), Nb.sum(axis=0), target)
    rng = np.random.default_rng(seed)
    reps = _inf_diff(_boot_pooled(Ka, Na, lv, target, rng, n_boot), _boot_pooled(Kb, Nb, lv, target, rng, n_boot))
    kept = reps[~np.isnan(reps)]
    out = {**nan, "diff": float(_inf_diff(pa, pb)), "point_a": pa, "point_b": pb,
           "dropped_share": float(1 - kept.size / n_boot)}
    if kept.size == 0:
        return out
    lo, hi = _quantiles(kept, [(1 - conf) / 2, (1 + conf) / 2])
    out.update(lo=lo, hi=hi, p_less=float((np.sum(kept >= 0) + 1) / (kept.size + 1)),
               p_greater=float((np.sum(kept <= 0) + 1) / (kept.size + 1)))
    return out


# ------------------------------------------------------------------------------ survival (time to crash)
def _censored(time_s, crashed) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(time_s, dtype=float)
    c = np.asarray(crashed, dtype=bool)
    if t.shape != c.shape or t.ndim != 1:
        raise ValueError(f"time_s and crashed must be (E,) arrays of one shape, got {t.shape}, {c.shape}")
    if np.any(~np.isfinite(t)) or np.any(t < 0):
        raise ValueError("time_s must be finite and >= 0")
    return t, c


def _censored_data(t: np.ndarray, c: np.ndarray) -> sps.CensoredData:
    return sps.CensoredData(uncensored=t[c], right=t[~c])


def km_curve(time_s, crashed) -> tuple[np.ndarray, np.ndarray]:
    """Kaplan-Meier survival curve of episodes (time to crash, right-censored at the episode's end).

    ``time_s``: (E,) seconds driven until the crash (``crashed`` True) or until the episode ended
    (False: censored). Returns (t, survival): (U,) sorted distinct observed times in seconds and the
    probability of not having crashed by then, S(t) (a right-continuous step function: S = 1 before
    t[0], survival[i] on [t[i], t[i+1]), the last value after the last time). From
    ``scipy.stats.ecdf(scipy.stats.CensoredData(uncensored=..., right=...)).sf``. Empty input
    gives two empty arrays.
    """
    t, c = _censored(time_s, crashed)
    if t.size == 0:
        return np.zeros(0), np.zeros(0)
    sf = sps.ecdf(_censored_data(t, c)).sf
    return np.asarray(sf.quantiles, dtype=float), np.asarray(sf.probabilities, dtype=float)


def rmst(time_s, crashed, horizon: float) -> float:
    """Restricted mean survival time: the area under the Kaplan-Meier curve on [0, horizon], seconds.

    ``time_s``, ``crashed``: (E,) as in :func:`km_curve`; ``horizon`` in seconds (> 0), typically
    the episode length. The expected seconds driven before a crash, counting at most ``horizon``.
    With only administrative censoring (every censored episode lasted >= horizon) it equals
    mean(min(time_s, horizon)). Past the last observed time the curve is carried flat at its last
    value (SciPy's convention); choose horizon <= the shortest censoring time to avoid relying on
    that. NaN for no episodes.
    """
    if not horizon > 0:
        raise ValueError(f"horizon must be > 0, got {horizon}")
    t, s = km_curve(time_s, crashed)
    if t.size == 0:
        return math.nan
    inside = t < horizon
    edges = np.concatenate([[0.0], t[inside], [horizon]])
    values = np.concatenate([[1.0], s[inside]])
    return float(np.sum(np.diff(edges) * values))


def _rmst_boot(t: np.ndarray, c: np.ndarray, horizon: float, w: np.ndarray) -> np.ndarray:
    """RMST of B weighted copies of one seed's episodes: (E,) data, (B, E) counts -> (B,) seconds."""
    u, inv = np.unique(t, return_inverse=True)
    U = u.size
    onehot_d = np.zeros((t.size, U))
    onehot_d[np.arange(t.size), inv] = c
    onehot_all = np.zeros((t.size, U))
    onehot_all[np.arange(t.size), inv] = 1.0
    d = w @ onehot_d                                            # (B, U) crashes at each time
    at_risk = np.cumsum((w @ onehot_all)[:, ::-1], axis=1)[:, ::-1]  # (B, U) still driving at u
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(at_risk > 0, 1.0 - d / at_risk, 1.0)
    s = np.cumprod(factor, axis=1)                              # S on [u_j, u_{j+1})
    edges = np.minimum(np.concatenate([[0.0], u, [np.inf]]), horizon)
    values = np.concatenate([np.ones((w.shape[0], 1)), s], axis=1)
    return np.sum(np.diff(edges)[None, :] * values, axis=1)


def logrank_pooled(time_a, crashed_a, time_b, crashed_b, alternative: str = "two-sided") -> dict:
    """Log-rank test of time to crash, A against B, on the pooled episodes (``scipy.stats.logrank``).

    ``time_*``: (E,) seconds, ``crashed_*``: (E,) bool, all of a network's episodes pooled over its
    seeds. Episodes are the units here, so seeds' differences count as evidence: show it beside the
    seed-level :func:`rmst_diff`, do not decide on it. ``alternative`` is SciPy's: "less" = A's crash
    hazard is lower than B's (A survives longer; the claim "A crashes less"), "greater" the reverse.
    Returns {"statistic" (Z), "pvalue", "episodes_a", "episodes_b", "crashes_a", "crashes_b"}.
    """
    if alternative not in ALTERNATIVES:
        raise ValueError(f"alternative must be one of {ALTERNATIVES}, got {alternative!r}")
    ta, ca = _censored(time_a, crashed_a)
    tb, cb = _censored(time_b, crashed_b)
    res = sps.logrank(_censored_data(ta, ca), _censored_data(tb, cb), alternative=alternative)
    return {"statistic": float(res.statistic), "pvalue": float(res.pvalue), "episodes_a": int(ta.size),
            "episodes_b": int(tb.size), "crashes_a": int(ca.sum()), "crashes_b": int(cb.sum())}


def rmst_diff(per_seed_a: Sequence[tuple], per_seed_b: Sequence[tuple], horizon: float, n_boot: int = 2000,
              conf: float = 0.95, seed: int = 0) -> dict:
    """Difference of mean per-seed RMST, A - B (seconds), with seeds as the unit.

    ``per_seed_*``: one (time_s (E,), crashed (E,)) pair per trained instance; seeds without
    episodes are left out. Each seed's :func:`rmst` up to ``horizon``; diff = mean over A's seeds
    - mean over B's seeds (positive = A drives longer before crashing). Two intervals at ``conf``:
    "welch_lo"/"welch_hi" (``stats.welch_interval`` of the per-seed RMSTs; NaN below 2 seeds a side)
    and "boot_lo"/"boot_hi" (two-level percentile bootstrap: seeds with replacement, then each
    drawn seed's episodes with replacement, RMST of the resampled episodes, mean over the drawn
    seeds; sides independent), with bootstrap "p_less" (share of replicates >= 0: small when A
    crashes sooner) and "p_greater" (share <= 0). Also "rmst_a", "rmst_b" (per-seed lists),
    "seeds_a", "seeds_b". The percentile bootstrap over 5 seeds runs narrow (see
    :func:`pooled_breaking_point`): the Welch interval is the one to quote.
    """
    def prep(per_seed):
        return [_censored(t, c) for t, c in per_seed if np.size(t) > 0]

    sa, sb = prep(per_seed_a), prep(per_seed_b)
    ra = [rmst(t, c, horizon) for t, c in sa]
    rb = [rmst(t, c, horizon) for t, c in sb]
    out = {"diff": math.nan, "welch_lo": math.nan, "welch_hi": math.nan, "boot_lo": math.nan,
           "boot_hi": math.nan, "p_less": math.nan, "p_greater": math.nan, "rmst_a": ra, "rmst_b": rb,
           "seeds_a": len(sa), "seeds_b": len(sb)}
    if not sa or not sb:
        return out
    out["diff"] = float(np.mean(ra) - np.mean(rb))
    out["welch_lo"], out["welch_hi"] = welch_interval(ra, rb, conf)
    rng = np.random.default_rng(seed)

    def boot(seeds):
        S = len(seeds)
        pick = rng.integers(0, S, (n_boot, S))
        total = np.zeros(n_boot)
        for i, (t, c) in enumerate(seeds):
            times = (pick == i).sum(axis=1)                      # how often seed i was drawn
            rows = np.repeat(np.arange(n_boot), times)
            if rows.size == 0:
                continue
            w = rng.multinomial(t.size, np.full(t.size, 1.0 / t.size), size=rows.size).astype(float)
            np.add.at(total, rows, _rmst_boot(t, c, horizon, w))
        return total / S

    reps = boot(sa) - boot(sb)
    lo, hi = np.quantile(reps, [(1 - conf) / 2, (1 + conf) / 2])
    out.update(boot_lo=float(lo), boot_hi=float(hi), p_less=float((np.sum(reps >= 0) + 1) / (n_boot + 1)),
               p_greater=float((np.sum(reps <= 0) + 1) / (n_boot + 1)))
    return out


# ------------------------------------------------------------------------------ corruption error
def corruption_error(crash_net, crash_ref) -> float:
    """ImageNet-C's corruption error of one corruption family: sum of crash rates over severities.

    CE_f = sum_s crash_net[s] / sum_s crash_ref[s]; ``crash_net``, ``crash_ref``: (L,) crash rates
    (likelihoods in [0, 1]) of the network and of the reference network at the same severities.
    ImageNet-C sums severities 1..5 without the clean level: pass the levels you mean to sum
    (usually ``rates[1:]``). Levels where either rate is NaN are left out of both sums. Below 1 =
    fewer crashes than the reference. NaN when the reference never crashes (sum 0) or no level is
    left.
    """
    a = np.asarray(crash_net, dtype=float)
    b = np.asarray(crash_ref, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"crash_net {a.shape} and crash_ref {b.shape} differ in shape")
    ok = np.isfinite(a) & np.isfinite(b)
    den = b[ok].sum()
    if not ok.any() or den <= 0:
        return math.nan
    return float(a[ok].sum() / den)


def mean_ce(ce_by_family: Mapping[str, float] | Sequence[float]) -> tuple[float, int]:
    """mCE: the mean of the families' corruption errors, ignoring NaN ones; returns (mCE, families used).

    ``ce_by_family``: {family: CE_f} or a sequence of CE_f. (NaN, 0) when no family has a CE.
    """
    vals = np.asarray(list(ce_by_family.values()) if isinstance(ce_by_family, Mapping) else list(ce_by_family),
                      dtype=float)
    vals = vals[np.isfinite(vals)]
    return (float(vals.mean()) if vals.size else math.nan), int(vals.size)



MCE_METHODS = {
    "welch": "Welch t interval over seeds of log mCE, delta-method linearised, back-transformed (seeds as the unit)",
    "bootstrap": "two-level percentile bootstrap (seeds, then episodes) of the mCE",
}


def mce_interval(fam_a: Sequence[tuple[np.ndarray, np.ndarray]], fam_b: Sequence[tuple[np.ndarray, np.ndarray]],
                 conf: float = 0.95, method: str = "welch", n_boot: int = 2000, seed: int = 0) -> dict:
    """mCE of A against B (the reference) with its ``conf`` interval: {"mce", "lo", "hi", "p_less", "p_greater"
    (one-sided p of mCE < 1 and > 1), "df", "families"}.

    ``fam_a``, ``fam_b``: per corruption family, one side's (K, N) int arrays (seeds, levels): crashes and
    episodes per seed at each level, column 0 the clean level (left out of the sums, as ImageNet-C's).
    ``welch`` (MCE_METHODS): a seed's X_f = sum over severities of its crash rates; CE_f = mean_A X_f / mean_B X_f,
    mCE their mean over the families whose reference crashes at all. Its influence per seed of A is
    sum_f (X_f - mean_A X_f) / (F mean_B X_f), per seed of B -sum_f CE_f (X_f - mean_B X_f) / (F mean_B X_f); the
    standard error se combines the two sides' variances of those over their seeds, with the Welch-Satterthwaite
    degrees of freedom df; the interval is mCE exp(+-t_df se / mCE) (log mCE's, back-transformed). ``bootstrap``: each
    replicate resamples seeds, then episodes per level (boot_counts), the rates pooled over the drawn seeds.
    """
    from scipy.stats import t as student_t

    if method not in MCE_METHODS:
        raise ValueError(f"mCE interval method {method!r}; valid: {', '.join(MCE_METHODS)}")
    out = {"mce": math.nan, "lo": math.nan, "hi": math.nan, "p_less": math.nan, "p_greater": math.nan,
           "df": math.nan, "families": 0}
    if method == "bootstrap":
        rng = np.random.default_rng(seed)
        reps, point = [], []
        def rates(k, n):
            return np.where(n > 0, k / np.maximum(n, 1), np.nan)
        for (ka, na), (kb, nb) in zip(fam_a, fam_b):
            sa = rates(*boot_counts(ka, na, rng, n_boot))[:, 1:].sum(1)
            sb = rates(*boot_counts(kb, nb, rng, n_boot))[:, 1:].sum(1)
            with np.errstate(divide="ignore", invalid="ignore"):
                reps.append(np.where(sb > 0, sa / sb, np.nan))
            point.append(corruption_error(rates(ka.sum(0), na.sum(0))[1:], rates(kb.sum(0), nb.sum(0))[1:]))
        point = [v for v in point if np.isfinite(v)]
        if not point:
            return out
        with np.errstate(all="ignore"):
            m_reps = np.nanmean(np.column_stack(reps), axis=1)
        m_reps = m_reps[np.isfinite(m_reps)]
        if not m_reps.size:
            return {**out, "mce": float(np.mean(point)), "families": len(point)}
        lo, hi = np.quantile(m_reps, [(1 - conf) / 2, (1 + conf) / 2])
        out.update(mce=float(np.mean(point)), lo=float(lo), hi=float(hi), families=len(point),
                   p_less=float((np.sum(m_reps >= 1) + 1) / (m_reps.size + 1)),
                   p_greater=float((np.sum(m_reps <= 1) + 1) / (m_reps.size + 1)))
        return out
    xa, xb = [], []
    for (ka, na), (kb, nb) in zip(fam_a, fam_b):
        a = (ka / np.maximum(na, 1))[:, 1:].sum(1)          # (seeds,) sum of a seed's crash rates over severities
        b = (kb / np.maximum(nb, 1))[:, 1:].sum(1)
        if b.mean() > 0:
            xa.append(a)
            xb.append(b)
    if not xa or min(len(xa[0]), len(xb[0])) < 2:
        return {**out, "families": len(xa)}
    xa, xb = np.array(xa), np.array(xb)                   # (F, seeds)
    F = len(xa)
    ma, mb = xa.mean(1), xb.mean(1)
    ce = ma / mb
    m = float(ce.mean())
    psi_a = ((xa - ma[:, None]) / (F * mb[:, None])).sum(0)
    psi_b = (-(ce / (F * mb))[:, None] * (xb - mb[:, None])).sum(0)
    va, vb = psi_a.var(ddof=1) / psi_a.size, psi_b.var(ddof=1) / psi_b.size
    se = math.sqrt(va + vb)
    out.update(mce=m, families=F)
    if se == 0 or m <= 0:              # no spread (or A never crashes): the interval is the point
        out.update(lo=m, hi=m, p_less=float(m >= 1), p_greater=float(m <= 1))
        return out
    df = (va + vb) ** 2 / (va ** 2 / (psi_a.size - 1) + vb ** 2 / (psi_b.size - 1))
    q, s_log = student_t.ppf(0.5 + conf / 2, df), se / m
    tstat = math.log(m) / s_log
    out.update(lo=m * math.exp(-q * s_log), hi=m * math.exp(q * s_log), df=float(df),
               p_less=float(student_t.cdf(tstat, df)), p_greater=float(student_t.sf(tstat, df)))
    return out

# ------------------------------------------------------------------------------ power
def _q(p: float, df: float | None) -> float:
    """Upper quantile of the t distribution with df degrees of freedom (normal when df is None/inf)."""
    if df is None or not math.isfinite(df):
        return float(sps.norm.ppf(p))
    return float(sps.t.ppf(p, df))


def detectable_difference(se: float, df: float | None = None, alpha: float = 0.05, power: float = 0.8) -> float:
    """Smallest true difference a two-sided level-``alpha`` test with standard error ``se`` detects
    with probability ``power``: (t_{1-alpha/2, df} + t_{power, df}) * se, in the unit of ``se``.

    Normal quantiles when ``df`` is None (or inf). The usual approximation: it ignores the far
    rejection tail and uses the central t for the shifted statistic, so with few df it slightly
    overstates the power (measured with 5 seeds a side, df = 8: Welch's test rejects this
    difference in 76-79 % of simulated studies, Student's in 78 %; normal quantiles with df = None
    would give only ~69 % there, so pass the df).
    NaN when se or df is NaN.
    """
    if df is not None and (math.isnan(df) or df <= 0):
        return math.nan
    return (_q(1 - alpha / 2, df) + _q(power, df)) * float(se)


def welch_df(sa: float, na: int, sb: float, nb: int) -> float:
    """Welch-Satterthwaite degrees of freedom of mean(a) - mean(b).

    ``sa``, ``sb``: sample standard deviations (ddof 1) of the two groups; ``na``, ``nb``: sizes.
    NaN when a group has fewer than 2 values or both standard deviations are 0.
    """
    if na < 2 or nb < 2:
        return math.nan
    va, vb = sa ** 2 / na, sb ** 2 / nb
    den = va ** 2 / (na - 1) + vb ** 2 / (nb - 1)
    if den == 0:
        return math.nan
    return float((va + vb) ** 2 / den)


def crash_detectable_difference(per_seed_a: Sequence[tuple[int, int]], per_seed_b: Sequence[tuple[int, int]],
                                alpha: float = 0.05, power: float = 0.8) -> dict:
    """Smallest difference of crash likelihood (seed means, A - B) detectable at one condition.

    ``per_seed_*``: one (crashed episodes k, episodes n) pair per trained instance (seeds with n = 0
    are left out). Per side, the variance of a seed's crash rate is the between-seed sample variance
    of k/n (ddof 1) when it is > 0. When it is 0 (every seed the same rate, e.g. no crashes at all)
    there is no estimate; then the floor is the binomial variance p (1 - p) / n_seed at the rate
    p_floor = max(pooled rate of both sides, 0.5 / total episodes of both sides), so 0/100 vs 0/100
    still gives a finite, stated detectable difference (p_floor = 0.5 / 200). A side with one seed
    also uses the floor. se = sqrt(var_a / S_a + var_b / S_b) (for the floor: mean over seeds of
    p (1 - p) / n_seed, divided by S); df = Welch df of the two per-seed variances when at least one
    side's variance is estimated, None (normal quantiles) when both sides use the floor.

    Returns {"mdd" (likelihood, two-sided alpha, given power), "se", "df", "p_floor",
    "floor_a", "floor_b" (whether each side used the floor)}; NaNs when a side has no episodes.
    """
    def rates(per_seed):
        ks = np.array([k for k, n in per_seed if n > 0], dtype=float)
        ns = np.array([n for k, n in per_seed if n > 0], dtype=float)
        return ks, ns

    ka, na = rates(per_seed_a)
    kb, nb = rates(per_seed_b)
    if ka.size == 0 or kb.size == 0:
        return {"mdd": math.nan, "se": math.nan, "df": math.nan, "p_floor": math.nan,
                "floor_a": False, "floor_b": False}
    total = na.sum() + nb.sum()
    p_floor = max((ka.sum() + kb.sum()) / total, 0.5 / total)

    def side(k, n):
        r = k / n
        v = float(r.var(ddof=1)) if r.size > 1 else 0.0
        if v > 0:
            return v, False
        return float(np.mean(p_floor * (1 - p_floor) / n)), True

    va, fa = side(ka, na)
    vb, fb = side(kb, nb)
    Sa, Sb = ka.size, kb.size
    se = math.sqrt(va / Sa + vb / Sb)
    if fa and fb:
        df = None
    else:  # a side with one seed contributes no df; Welch with n = 2 there is the nearest defined value
        df = welch_df(math.sqrt(va), max(Sa, 2), math.sqrt(vb), max(Sb, 2))
    return {"mdd": detectable_difference(se, df, alpha, power), "se": se, "df": df, "p_floor": p_floor,
            "floor_a": fa, "floor_b": fb}


def _zz(alpha: float, power: float) -> float:
    return float(sps.norm.ppf(1 - alpha / 2) + sps.norm.ppf(power))


def seeds_needed(delta: float, sd_between: float, p: float, episodes: int, alpha: float = 0.05,
                 power: float = 0.8) -> float:
    """Seeds per network to detect a difference ``delta`` of crash likelihood (two-sided, two groups).

    Per-seed variance of the crash rate: sd_between**2 + p (1 - p) / episodes (``sd_between``: the
    between-seed standard deviation of the true crash likelihood; ``p``: the crash likelihood;
    ``episodes``: per seed). Normal approximation: ceil(2 (z_{1-alpha/2} + z_power)^2 var / delta^2),
    at least 2 (a t test needs 2 per group). Normal quantiles make it optimistic for few seeds:
    the t test's power is below ``power`` there (~0.69 instead of 0.8 at 5 seeds a side; 0.80 at
    the 24 seeds of the test's setting). +inf when delta == 0.
    """
    if delta == 0:
        return math.inf
    var = sd_between ** 2 + p * (1 - p) / episodes
    return float(max(2, math.ceil(2 * _zz(alpha, power) ** 2 * var / delta ** 2 - 1e-9)))


def episodes_needed(delta: float, sd_between: float, p: float, seeds: int, alpha: float = 0.05,
                    power: float = 0.8) -> float:
    """Episodes per seed (at one condition) to detect ``delta`` with ``seeds`` seeds per network.

    Solves 2 (z_{1-alpha/2} + z_power)^2 (sd_between**2 + p (1 - p) / E) / delta^2 <= seeds for the
    smallest integer E >= 1 (normal approximation, as :func:`seeds_needed`). +inf when the
    between-seed variance alone already needs more seeds (more episodes cannot help) or delta == 0.
    """
    if delta == 0:
        return math.inf
    room = seeds * delta ** 2 / (2 * _zz(alpha, power) ** 2) - sd_between ** 2
    if room <= 0:
        return math.inf
    binom = p * (1 - p)
    return float(max(1, math.ceil(binom / room - 1e-9)))
