"""The seed-level test of a difference A − B between two networks, seeds as the unit of evidence.

A claim is about a network type; its evidence is the trained instances (seeds), each with many episodes (or
frames), which are not independent evidence about the type. ``report.interval`` (INTERVALS) chooses how the
interval of A − B is formed; their coverage at 5 seeds a side was measured by simulation
(synbench.metrics.coverage, docs/science.md §5.8): Welch's t over the per-seed means keeps 0.94-0.97 whatever
the share of between-seed variance, the two-level percentile bootstrap 0.88 (seeds differ) to 0.99 (they do not).
"""
from __future__ import annotations

import math

import numpy as np

from synbench.metrics.breaking import welch_df
from synbench.metrics.stats import bootstrap_diff, seed_means, two_sided, welch_interval, welch_one_sided, welch_p

#: report.interval -> the seed-level interval of the closed-loop metrics and crash likelihood (coverage at 5 seeds
#: per side measured by synbench.metrics.coverage)
INTERVALS = {
    "welch": "Welch t interval over the per-seed means (seeds as the unit); coverage 0.94-0.97",
    "bootstrap": "two-level percentile bootstrap (seeds, then episodes); coverage 0.88-0.99, below 0.93 where "
                 "the seeds differ",
}


def seed_interval(ga: list[np.ndarray], gb: list[np.ndarray], direction: str, alpha: float, interval: str,
                  n_boot: int, seed: int, unit: str = "episodes") -> dict:
    """The seed-level test of A − B on per-seed value arrays ``ga``, ``gb`` (episodes or frames of each seed):
    {"estimate", "lo", "hi", "p" (one-sided, claimed side), "p_test" (two-sided), "df", "n_a", "n_b", "test",
    "note"}. ``interval`` "welch" (INTERVALS): Welch's t over the per-seed means, the estimate their means'
    difference; with < 2 seeds on a side it cannot see seed-to-seed variation, and the two-level bootstrap over
    that side's episodes decides (the note says so); "bootstrap": the two-level bootstrap always."""
    ma, mb = seed_means(ga), seed_means(gb)
    n_a, n_b = int(sum(np.isfinite(g).sum() for g in ga)), int(sum(np.isfinite(g).sum() for g in gb))
    if interval not in INTERVALS:
        raise ValueError(f"interval must be one of {tuple(INTERVALS)}, got {interval!r}")
    if interval == "welch" and ma.size >= 2 and mb.size >= 2:
        lo, hi = welch_interval(ma, mb, 1 - alpha)
        return {"estimate": float(ma.mean() - mb.mean()), "lo": lo, "hi": hi, "n_a": n_a, "n_b": n_b,
                "p": welch_one_sided(ma, mb, direction), "p_test": welch_p(ma, mb),
                "df": welch_df(float(ma.std(ddof=1)), ma.size, float(mb.std(ddof=1)), mb.size),
                "test": f"Welch t interval over per-seed means ({ma.size} vs {mb.size} seeds), {1 - alpha:.0%}",
                "note": ""}
    r = bootstrap_diff(ga, gb, n_boot=n_boot, conf=1 - alpha, seed=seed)
    note = "" if interval == "bootstrap" or not (ma.size and mb.size) else \
        (f"< 2 seeds on a side ({ma.size} vs {mb.size}): the bootstrap over {unit} decides, blind to seed-to-seed "
         "variation")
    return {"estimate": r["diff"], "lo": r["lo"], "hi": r["hi"], "n_a": r["n_a"], "n_b": r["n_b"],
            "p": r["p_less"] if direction == "less" else r["p_greater"], "p_test": two_sided(r["p_less"], r["p_greater"]),
            "df": math.nan, "test": f"bootstrap (seeds, then {unit}) {1 - alpha:.0%} interval", "note": note}
