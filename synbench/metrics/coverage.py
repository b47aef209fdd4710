"""Coverage of the claims' intervals, measured by simulation (docs/science.md §5.8, the coverage table).

A simulated study has ``seeds`` trained instances per network and ``episodes`` episodes per instance. An
instance's own mean is drawn around its network's mean with the between-seed sd; its episodes around that
with the within-seed sd (``normal``), or, for crash indicators (``bernoulli``), each instance's crash
likelihood is drawn from a Beta with the network's likelihood as mean and the between-seed sd, and its
episodes crash with that likelihood. The true difference of the network means is known, so the share of
studies whose interval holds it is the interval's coverage.

Intervals (METHODS): the two-level percentile bootstrap over seeds, then episodes (stats.bootstrap_diff, the
closed-loop metrics' default), and Welch's t interval over the per-seed means (seeds as the unit).
"""
from __future__ import annotations

import math

import numpy as np

from synbench.metrics.stats import bootstrap_diff, welch_interval

METHODS = {
    "bootstrap": "two-level percentile bootstrap (seeds, then episodes) of the pooled means' difference",
    "welch": "Welch t interval of the difference of the per-seed means' means",
}
KINDS = ("normal", "bernoulli")


def draw_study(rng: np.random.Generator, kind: str, mean: float, sd_between: float, sd_within: float, seeds: int,
               episodes: int) -> list[np.ndarray]:
    """One network's runs: ``seeds`` arrays of ``episodes`` values (normal) or 0/1 crash indicators (bernoulli;
    sd_within unused: the Bernoulli's own)."""
    if kind == "normal":
        m = mean + sd_between * rng.standard_normal(seeds)
        return [mi + sd_within * rng.standard_normal(episodes) for mi in m]
    if kind != "bernoulli":
        raise ValueError(f"kind {kind!r}; valid: {', '.join(KINDS)}")
    if sd_between > 0:
        if not sd_between ** 2 < mean * (1 - mean):
            raise ValueError(f"between-seed sd {sd_between} too large for a likelihood of {mean}")
        k = mean * (1 - mean) / sd_between ** 2 - 1
        p = rng.beta(mean * k, (1 - mean) * k, seeds)
    else:
        p = np.full(seeds, mean)
    return [(rng.random(episodes) < pi).astype(float) for pi in p]


def interval(method: str, a: list[np.ndarray], b: list[np.ndarray], conf: float, n_boot: int,
             seed: int) -> tuple[float, float]:
    """The ``method`` interval of A − B at ``conf`` (METHODS)."""
    if method == "bootstrap":
        r = bootstrap_diff(a, b, n_boot=n_boot, conf=conf, seed=seed)
        return r["lo"], r["hi"]
    if method == "welch":
        return welch_interval([g.mean() for g in a], [g.mean() for g in b], conf)
    raise ValueError(f"interval method {method!r}; valid: {', '.join(METHODS)}")


def coverage(method: str, kind: str, mean_a: float, delta: float, sd_between: float, sd_within: float = 1.0,
             seeds: int = 5, episodes: int = 20, studies: int = 400, conf: float = 0.95, n_boot: int = 1000,
             seed: int = 0) -> dict:
    """Share of ``studies`` simulated studies (A's mean ``mean_a``, B's ``mean_a - delta``, the same spreads)
    whose ``method`` interval of A − B holds ``delta``: {"coverage", "se" (binomial), "width" (median), "studies"}.
    A degenerate interval (no spread on either side, e.g. no crash at all) counts as holding delta only if it
    equals it."""
    rng = np.random.default_rng(seed)
    hit, widths = 0, []
    for i in range(studies):
        a = draw_study(rng, kind, mean_a, sd_between, sd_within, seeds, episodes)
        b = draw_study(rng, kind, mean_a - delta, sd_between, sd_within, seeds, episodes)
        lo, hi = interval(method, a, b, conf, n_boot, seed + i)
        hit += bool(lo <= delta <= hi)
        widths.append(hi - lo)
    c = hit / studies
    return {"coverage": c, "se": math.sqrt(c * (1 - c) / studies), "width": float(np.median(widths)),
            "studies": studies}


# ------------------------------------------------------------------------------ the mCE's interval
def _logistic(x):
    return 1.0 / (1.0 + np.exp(-x))


def mce_truth(bp_a: float, bp_b: float, sd_seed: float, scale: float, levels: int, families: int) -> float:
    """The network-level mCE of A against B when a seed's crash likelihood at severity s = 1..levels is
    logistic((s - bp - sd_seed z) / scale), z ~ N(0, 1) per seed and family: the mean over the (identical) families
    of sum_s E[p_A(s)] / sum_s E[p_B(s)], the expectations by 64-point Gauss-Hermite quadrature."""
    z, w = np.polynomial.hermite_e.hermegauss(64)
    w = w / w.sum()
    s = np.arange(1, levels + 1)[:, None]
    ea = (_logistic((s - bp_a - sd_seed * z[None, :]) / scale) * w).sum()
    eb = (_logistic((s - bp_b - sd_seed * z[None, :]) / scale) * w).sum()
    return float(ea / eb)


def draw_ladders(rng: np.random.Generator, bp: float, sd_seed: float, scale: float, levels: int, families: int,
                 seeds: int, episodes: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """One network's stress runs: per family, (K, N) (seeds, levels + 1) crash and episode counts, column 0 the
    clean level (no crashes), each seed's breaking point bp + sd_seed z drawn per family."""
    s = np.arange(1, levels + 1)[None, :]
    out = []
    for _ in range(families):
        p = _logistic((s - bp - sd_seed * rng.standard_normal((seeds, 1))) / scale)
        k = rng.binomial(episodes, p)
        out.append((np.column_stack([np.zeros(seeds, int), k]), np.full((seeds, levels + 1), episodes)))
    return out


def mce_coverage(method: str, bp_a: float, bp_b: float, sd_seed: float, scale: float = 0.5, levels: int = 5,
                 families: int = 6, seeds: int = 5, episodes: int = 8, studies: int = 400, conf: float = 0.95,
                 n_boot: int = 1000, seed: int = 0) -> dict:
    """Share of ``studies`` simulated stress studies whose ``method`` interval of A's mCE against B
    (breaking.mce_interval) holds the network-level mCE (:func:`mce_truth`): {"coverage", "se", "width", "truth"}."""
    from synbench.metrics.breaking import mce_interval
    truth = mce_truth(bp_a, bp_b, sd_seed, scale, levels, families)
    rng = np.random.default_rng(seed)
    hit, widths = 0, []
    for i in range(studies):
        a = draw_ladders(rng, bp_a, sd_seed, scale, levels, families, seeds, episodes)
        b = draw_ladders(rng, bp_b, sd_seed, scale, levels, families, seeds, episodes)
        r = mce_interval(a, b, conf, method, n_boot, seed + i)
        hit += bool(r["lo"] <= truth <= r["hi"])
        widths.append(r["hi"] - r["lo"])
    c = hit / studies
    return {"coverage": c, "se": math.sqrt(c * (1 - c) / studies), "width": float(np.median(widths)),
            "truth": truth, "studies": studies}
