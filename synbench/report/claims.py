"""The paper's claims, each as statistical tests on this project's runs, with a verdict.

A test compares network A with network B on one metric in the direction the paper claims
("less": A's value is lower, e.g. fewer crashes, smoother; "greater": higher). Verdicts:

- episode / frame metrics: the seed-level interval of ``report.interval`` (synbench.metrics.seed_tests:
  Welch's t over the per-seed means by default, the two-level bootstrap on request) of mean(A) - mean(B) at
  1 - alpha: "supports" if it excludes 0 on the claimed side, "contradicts" on the other side.
- crash likelihood (``report.crash_test``, CRASH_MODES): by default ("seeds") the unit of evidence is the
  trained instance, as for the other closed-loop metrics: the same seed-level interval on each seed's crash
  likelihood decides; Barnard's exact p on the episodes pooled over seeds is shown in the note as the
  within-instance figure (it treats one instance's episodes as independent evidence about the network type,
  which they are not). With < 2 seeds on a side, or no spread between seeds on either side (Welch's interval
  has no width), the row falls back to the pooled exact test and says so. "barnard" / "fisher": the one-sided
  pooled exact test decides ("supports" if p < alpha in the claimed direction, "contradicts" if p < alpha in
  the opposite one). Every crash row's note says how the crashes spread over seeds.
- open-loop MSE (one value per seed): Welch t interval over seeds; needs >= 2 seeds per network.
- the stress axis (tests with a ``family``: the stress stage's ladders, synbench.report.stress): breaking points
  (Welch over the seeds' own breaking points, or the pooled crossings' bootstrap where a seed never breaks
  within the ladder), the restricted mean time driven before a crash at the family's severity nearest 50 %
  crashes (Welch over seeds), similarity there (the seed-level interval), and the mean corruption error against B (bootstrap
  interval of mCE − 1).

Every "cannot tell" row states the smallest difference its sample could have detected (two-sided alpha,
power 0.8, seeds as the unit: synbench.metrics.breaking.detectable_difference; crash rows:
crash_detectable_difference), and a crash row where the paper has Table III numbers, the seeds and episodes
the paper's own difference would need at our between-seed spread.

A test with no data on a side (a network not in the experiment, no episodes at its conditions, no stress runs)
is "not tested": it has no p, so it counts in no adjustment, and it says nothing about the claim.

A claim holds several tests; it is "supported" if some test supports it and none contradicts,
"contradicted" if some contradicts and none supports, "mixed" if both, "not tested" if none of its tests
was, else "cannot tell".

Many tests, controlled (``report.multiplicity``, default holm): every distinct test's ``p_test``, the p whose
being < alpha decides its raw verdict (two-sided: Welch's t for a Welch interval, 2 min(share <= 0, share >= 0)
for a bootstrap interval; the pooled exact modes, whose rule is one-sided on each side: the smaller of the two),
is adjusted over all the claims' tests together, and a verdict stands adjusted only where the adjusted p <
alpha. The report shows both: the raw verdict (each interval on its own) and the adjusted one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from scipy import stats as sps

from synbench.metrics.breaking import (crash_detectable_difference, detectable_difference, episodes_needed,
                                       seeds_needed, welch_df)
from synbench.metrics.seed_tests import seed_interval
from synbench.metrics.stats import ADJUSTMENTS, CRASH_TESTS, adjust_p, crash_bootstrap, two_sided, welch_interval, welch_p
from synbench.networks import label
from synbench.report.collect import RunData
from synbench.report.tables import crash_seed_counts, run_values, seed_values

#: report.crash_test -> what decides a crash test's verdict (conf/report/default.yaml lists the same)
CRASH_MODES = {
    "seeds": "the seed-level interval of report.interval on each seed's crash likelihood, as the other metrics; "
             "needs >= 2 seeds per side, else the row falls back to barnard and says so",
    "barnard": "Barnard's exact test on episodes pooled over seeds (episodes as independent evidence)",
    "fisher": "Fisher's exact test on episodes pooled over seeds (conditional on the total crashes)",
}
WITHIN = "barnard"  # the pooled-episode test shown beside the seed-level one (and its fallback)
MIN_SEEDS = 2       # seeds per side a seed-level crash test needs

#: metric -> (data source, what it is)
METRICS = {
    "crash": ("episodes", "crash likelihood"),
    "lipschitz": ("episodes", "Lipschitz constant of the output"),
    "lipschitz_warm": ("episodes", "Lipschitz constant of the output after the warm-up (simulate.lipschitz_warmup_steps)"),
    "similarity": ("episodes", "trajectory similarity clean vs noisy"),
    "activity_corr": ("episodes", "mean |corr| of neural activity with road curvature"),
    "ssim": ("ssim", "SSIM of clean vs noisy saliency"),
    "mse": ("evaluate", "open-loop MSE"),
    "wmse": ("evaluate", "open-loop weighted MSE"),
    "breaking": ("stress", "breaking point (severity at 50 % crashes)"),
    "survival": ("stress", "mean time driven before a crash"),
    "mce": ("stress", "mean corruption error against B"),
}
POWER = 0.8   # the power a "cannot tell" row's detectable difference is stated at
NOT_TESTED = "not tested"   # the verdict of a test with no data on a side


@dataclass(frozen=True)
class Test:
    metric: str
    a: str                      # network id, e.g. "ltc-ncp19"
    b: str
    direction: str              # "less" | "greater": the paper claims metric(a) <direction> metric(b)
    noise: tuple | None = None  # noise levels pooled (None: all); "noisy" = every level > 0
    season: str | None = None   # None: both seasons pooled
    family: str | None = None   # a stress-stage ladder (noise, defocus_blur, ...): the test is on the stress axis


@dataclass(frozen=True)
class Claim:
    id: str
    text: str                   # the paper's claim, in its words where possible
    where: str                  # where the paper makes it
    tests: tuple[Test, ...]


NCP_L, FULL_L, NCP_C, NCP_C64, FULL_C = "ltc-ncp19", "ltc-fully19", "ctrnn-ncp19", "ctrnn-ncp64", "ctrnn-fully64"
NOISY = (0.1,)  # the paper's Table IV / similarity level
SSIM_NOISE = (0.1, 0.2)  # the levels of the paper's SSIM figure (clean-vs-clean rows, if any, stay out)


def _stress(a: str, b: str, similarity: bool = False) -> tuple[Test, ...]:
    """The stress axis of "A crashes less than B": breaking point on camera noise, time to a crash there, mCE."""
    if similarity:
        return (Test("similarity", a, b, "greater", family="noise"),)
    return (Test("breaking", a, b, "greater", family="noise"), Test("survival", a, b, "greater", family="noise"),
            Test("mce", a, b, "less", family="corruptions"))


def _arch(a: str, b: str) -> tuple[Test, ...]:
    return (Test("crash", a, b, "less"), Test("lipschitz", a, b, "less", NOISY),
            Test("similarity", a, b, "greater", NOISY), Test("activity_corr", a, b, "greater", (0.0,)),
            Test("ssim", a, b, "greater", SSIM_NOISE), Test("mse", a, b, "less"))


CLAIMS: tuple[Claim, ...] = (
    Claim("ncp-ltc", "NCP wiring beats fully connected wiring with chemical synapses (LTC NCP-19 vs LTC fully-19)",
          "abstract, contributions, conclusions", _arch(NCP_L, FULL_L)),
    Claim("ncp-ctrnn", "NCP wiring beats fully connected wiring with electrical synapses (CT-RNN NCP-64 vs CT-RNN fully-64)",
          "abstract, contributions, conclusions", _arch(NCP_C64, FULL_C)),
    Claim("chemical", "Chemical synapses beat electrical synapses in the same wiring (LTC NCP-19 vs CT-RNN NCP-19): "
          "more robust, more interpretable, smoother", "abstract, conclusions",
          (Test("crash", NCP_L, NCP_C, "less"), Test("lipschitz", NCP_L, NCP_C, "less", (0.0, 0.1)),
           Test("similarity", NCP_L, NCP_C, "greater", NOISY), Test("activity_corr", NCP_L, NCP_C, "greater", (0.0,)),
           Test("ssim", NCP_L, NCP_C, "greater", SSIM_NOISE), Test("wmse", NCP_L, NCP_C, "less"))),
    Claim("crash-order", "LTCs (either wiring) and NCP CT-RNNs do not crash at noise <= 0.1; CT-RNN fully-64 crashes more",
          "§V-B, Table III", tuple(Test("crash", n, FULL_C, "less", (0.0, 0.1)) for n in (NCP_L, FULL_L, NCP_C, NCP_C64))
          + tuple(t for n in (NCP_L, FULL_L, NCP_C, NCP_C64) for t in _stress(n, FULL_C))),
    Claim("crash-noise", "The NCP structure keeps crashes lower under the strongest noise (0.2)", "§V-B, Table III",
          (Test("crash", NCP_L, FULL_L, "less", (0.2,)), Test("crash", NCP_C64, FULL_C, "less", (0.2,)))
          + _stress(NCP_L, FULL_L) + _stress(NCP_C64, FULL_C)),
    Claim("smooth", "LTC networks steer more smoothly than CT-RNNs (lower Lipschitz constant), noise-free and at noise 0.1",
          "§V-C, Table IV", (Test("lipschitz", NCP_L, NCP_C, "less", (0.0, 0.1)),
                             Test("lipschitz", FULL_L, FULL_C, "less", (0.0, 0.1)),
                             # the same after the first steps, where a network's state settles from zero at the
                             # spawn (an NCP CT-RNN's command needs ~4 frames to reach its motor neuron)
                             Test("lipschitz_warm", NCP_L, NCP_C, "less", (0.0, 0.1)),
                             Test("lipschitz_warm", FULL_L, FULL_C, "less", (0.0, 0.1)))),
    Claim("similarity", "LTCs and NCPs keep their trajectory under noise 0.1 best (higher similarity to the clean run)",
          "Table IV caption", (Test("similarity", NCP_L, NCP_C, "greater", NOISY),
                               Test("similarity", NCP_L, FULL_L, "greater", NOISY),
                               Test("similarity", NCP_C64, FULL_C, "greater", NOISY))
          + _stress(NCP_L, NCP_C, True) + _stress(NCP_L, FULL_L, True) + _stress(NCP_C64, FULL_C, True)),
    Claim("activity", "LTC neurons track road curvature best irrespective of wiring; NCP raises CT-RNN activity "
          "correlation 1.5-2x over all-to-all", "§V-D, Table V",
          (Test("activity_corr", NCP_L, NCP_C, "greater", (0.0,)), Test("activity_corr", FULL_L, FULL_C, "greater", (0.0,)),
           Test("activity_corr", NCP_C64, FULL_C, "greater", (0.0,)), Test("activity_corr", NCP_C, FULL_C, "greater", (0.0,)))),
    Claim("ssim", "LTC NCP-19 has the most noise-robust attention (highest SSIM of clean vs noisy saliency)",
          "§V-E, SSIM figure", tuple(Test("ssim", NCP_L, n, "greater", SSIM_NOISE) for n in (FULL_L, NCP_C, NCP_C64, FULL_C))),
    Claim("openloop", "CT-RNN NCP-64 has the lowest MSE; LTC networks the lowest weighted MSE", "§V-A, Table II",
          tuple(Test("mse", NCP_C64, n, "less") for n in (NCP_L, FULL_L, NCP_C, FULL_C))
          + (Test("wmse", NCP_L, NCP_C, "less"), Test("wmse", FULL_L, FULL_C, "less"))),
)


#: the lineage's next cell beside its ancestor (experiment=lineage): claims made only where both networks ran
LRC_N, LRC_F = "lrc-ncp19", "lrc-fully19"
LINEAGE: tuple[Claim, ...] = (
    Claim("lrc-ncp", "LRC beats LTC on the NCP wiring (LRC NCP-19 vs LTC NCP-19; Farsang & Grosu 2026)",
          "the lineage, not the paper", _arch(LRC_N, NCP_L) + _stress(LRC_N, NCP_L)),
    Claim("lrc-fully", "LRC beats LTC all-to-all (LRC fully-19 vs LTC fully-19)", "the lineage, not the paper",
          _arch(LRC_F, FULL_L) + _stress(LRC_F, FULL_L)),
)


def claims_for(data: dict) -> tuple[Claim, ...]:
    """The paper's claims, and the lineage's where its networks are in ``data``."""
    return CLAIMS + tuple(c for c in LINEAGE if all(t.a in data and t.b in data for t in c.tests))


def _levels(noise):
    return None if noise is None else tuple(float(v) for v in noise)


def run_test(t: Test, data: dict[str, list[RunData]], alpha: float, crash_test: str, n_boot: int,
             seed: int, interval: str = "welch") -> dict:
    """One row of the claims table: estimate, interval or p-value, test used, verdict."""
    row = {"metric": t.metric, "a": t.a, "b": t.b, "direction": t.direction,
           "noise": "all" if t.noise is None else ",".join(f"{v:g}" for v in t.noise),
           "season": t.season or "both", "family": t.family or "", "estimate": math.nan, "lo": math.nan, "hi": math.nan,
           "p": math.nan, "p_test": math.nan, "n_a": 0, "n_b": 0, "test": "", "verdict": "cannot tell", "note": "",
           # crash rows only: the pooled-episode exact p (claimed side, opposite) and seeds (with crashes)
           "p_pooled": math.nan, "p_pooled_opposite": math.nan, "seeds_a": math.nan, "seeds_b": math.nan,
           "crash_seeds_a": math.nan, "crash_seeds_b": math.nan, "detectable": math.nan}
    ra, rb = data.get(t.a), data.get(t.b)
    if ra is None or rb is None:
        row.update(note=f"{t.a if ra is None else t.b} is not in this experiment", verdict=NOT_TESTED)
        return row
    if t.metric == "crash":
        return _with_power(_crash_row(row, t, ra, rb, alpha, crash_test, n_boot, seed, interval), t, ra, rb, alpha)
    if t.family is not None:
        return _with_power(_stress_row(row, t, ra, rb, data, alpha, n_boot, seed, interval), t, ra, rb, alpha)
    if t.metric in ("mse", "wmse"):
        va, vb = seed_values(ra, t.metric), seed_values(rb, t.metric)
        row.update(n_a=int(va.size), n_b=int(vb.size), test=f"Welch t interval over seeds, {1 - alpha:.0%}")
        if not (va.size and vb.size):
            row.update(note="no open-loop evaluation", verdict=NOT_TESTED)
            return row
        row["estimate"] = float(va.mean() - vb.mean())
        if va.size < 2 or vb.size < 2:
            row["note"] = "needs >= 2 seeds per network"
            return row
        lo, hi = welch_interval(va, vb, 1 - alpha)
        row["p_test"] = welch_p(va, vb)
        row["df"] = welch_df(float(va.std(ddof=1)), va.size, float(vb.std(ddof=1)), vb.size)
    else:
        source = METRICS[t.metric][0]
        ga = run_values(ra, t.metric, t.season, _levels(t.noise), source)
        gb = run_values(rb, t.metric, t.season, _levels(t.noise), source)
        r = seed_interval(ga, gb, t.direction, alpha, interval, n_boot, seed, "frames" if source == "ssim" else "episodes")
        row.update({k: v for k, v in r.items() if k not in ("lo", "hi")})
        if not (r["n_a"] and r["n_b"]):
            row.update(note="no data", verdict=NOT_TESTED)
            return row
        lo, hi = r["lo"], r["hi"]
        if t.metric == "activity_corr" and np.isfinite(r["estimate"]):
            ma, mb = np.concatenate(ga).mean(), np.concatenate(gb).mean()
            row["note"] = "; ".join(x for x in (row["note"], f"ratio {ma / mb:.2f}" if mb > 0 else "") if x)
    row.update(lo=lo, hi=hi, verdict=_interval_verdict(lo, hi, t.direction))
    return _with_power(row, t, ra, rb, alpha)


def _stress_row(row: dict, t: Test, ra, rb, data, alpha: float, n_boot: int, seed: int, interval: str) -> dict:
    """A stress-axis row (synbench.report.stress): the test's estimate, interval and note; the verdict by
    the interval (mCE: of mCE − 1, "less" = A crashes less than the reference B)."""
    from synbench.report import stress as S
    if not any(r.stress is not None for r in ra) or not any(r.stress is not None for r in rb):
        row.update(note="no stress runs (the stress stage has not run for these networks)", verdict=NOT_TESTED)
        return row
    target = 0.5
    if t.metric == "breaking":
        r = S.breaking_test(ra, rb, data, t.family, t.direction, target, alpha, n_boot, seed)
    elif t.metric == "survival":
        r = S.survival_test(ra, rb, data, t.family, t.direction, alpha, n_boot, seed)
    elif t.metric == "mce":
        r = S.mce_test(ra, rb, data, alpha, n_boot, seed, interval)
    else:
        r = S.similarity_test(ra, rb, data, t.family, alpha, n_boot, seed, interval)
    row.update({k: v for k, v in r.items() if k in row or k == "df"})
    if np.isfinite(row["lo"]) or np.isinf(row["lo"]):
        row["verdict"] = _interval_verdict(row["lo"], row["hi"], t.direction)
    return row


def _with_power(row: dict, t: Test, ra, rb, alpha: float) -> dict:
    """A "cannot tell" row gets its detectable difference (column and note); a crash row also the seeds and
    episodes the paper's own difference (Table III) would need at this sample's between-seed spread."""
    if row["verdict"] != "cannot tell":
        return row
    if t.metric == "crash":
        ca, cb = crash_seed_counts(ra, t.season, _levels(t.noise)), crash_seed_counts(rb, t.season, _levels(t.noise))
        d = crash_detectable_difference([(k, n) for _, k, n in ca], [(k, n) for _, k, n in cb], alpha, POWER)
        mdd = d["mdd"]
        need = _paper_needs(t, ca, cb, alpha)
    else:
        lo, hi = row["lo"], row["hi"]
        if not (np.isfinite(lo) and np.isfinite(hi)):
            return row
        df = row.get("df")
        df = None if df is None or not np.isfinite(df) else df
        q = sps.norm.ppf(1 - alpha / 2) if df is None else sps.t.ppf(1 - alpha / 2, df)
        mdd = detectable_difference((hi - lo) / 2 / q, df, alpha, POWER)
        need = ""
    if np.isfinite(mdd):
        row["detectable"] = float(mdd)
        unit = " in likelihood" if t.metric == "crash" else ""
        row["note"] = "; ".join(x for x in (row["note"], f"detectable at alpha {alpha:g}, power {POWER:g}: "
                                            f"|A − B| >= {mdd:.3g}{unit}", need) if x)
    return row


def _paper_needs(t: Test, ca, cb, alpha: float) -> str:
    """'the paper's difference X would need S seeds of E episodes' for a crash test at the paper's conditions."""
    from synbench.report import paper
    conds = [(s, lv) for (s, lv) in paper.TABLE3.get(t.a, {}) if (t.season in (None, s)) and
             (t.noise is None or any(abs(lv - x) < 1e-9 for x in t.noise))]
    if not conds or t.b not in paper.TABLE3 or not ca or not cb:
        return ""
    delta = float(np.mean([paper.TABLE3[t.a][c] - paper.TABLE3[t.b][c] for c in conds]))
    if abs(delta) < 1e-9:
        return "the paper's own difference here is 0"
    rates = [k / n for _, k, n in ca + cb if n]
    sd = float(np.std(rates, ddof=1)) if len(rates) > 1 else 0.0
    p = float(np.mean([(paper.TABLE3[t.a][c] + paper.TABLE3[t.b][c]) / 2 for c in conds]))
    eps = int(np.median([n for _, _, n in ca + cb]))
    s_need = seeds_needed(abs(delta), sd, p, eps, alpha, POWER)
    e_need = episodes_needed(abs(delta), sd, p, len(ca), alpha, POWER)
    e_txt = "no episode count suffices (the between-seed spread alone is too large)" if math.isinf(e_need) \
        else f"or {len(ca)} seeds of {e_need:.0f} episodes"
    return f"the paper's difference {delta:+.2f} would need {s_need:.0f} seeds of {eps} episodes per network, {e_txt}"


def _interval_verdict(lo: float, hi: float, direction: str) -> str:
    """'supports' when [lo, hi] excludes 0 on the claimed side of A - B, 'contradicts' on the other."""
    below, above = hi < 0, lo > 0
    want_below = direction == "less"
    return ("supports" if (below if want_below else above) else
            "contradicts" if (above if want_below else below) else "cannot tell")


def _spread(name: str, c: list[tuple[int, int, int]]) -> str:
    """'' or a clause when every crash of one side (with >= 2 seeds) sits in a single seed."""
    hit = [s for s, k, _ in c if k > 0]
    if len(c) >= MIN_SEEDS and len(hit) == 1:
        return f"all of {label(name)}'s crashes in seed {hit[0]}"
    return ""


def _crash_row(row: dict, t: Test, ra: list[RunData], rb: list[RunData], alpha: float, mode: str,
               n_boot: int, seed: int, interval: str = "welch") -> dict:
    """The crash-likelihood row under ``report.crash_test`` = ``mode`` (CRASH_MODES)."""
    if mode not in CRASH_MODES:
        raise ValueError(f"crash_test must be one of {tuple(CRASH_MODES)}, got {mode!r}")
    ca = crash_seed_counts(ra, t.season, _levels(t.noise))
    cb = crash_seed_counts(rb, t.season, _levels(t.noise))
    ka, na = sum(k for _, k, _ in ca), sum(n for _, _, n in ca)
    kb, nb = sum(k for _, k, _ in cb), sum(n for _, _, n in cb)
    sa, sb = sum(k > 0 for _, k, _ in ca), sum(k > 0 for _, k, _ in cb)
    row.update(n_a=na, n_b=nb, seeds_a=len(ca), seeds_b=len(cb), crash_seeds_a=sa, crash_seeds_b=sb)
    exact = WITHIN if mode == "seeds" else mode
    seed_level = mode == "seeds" and len(ca) >= MIN_SEEDS and len(cb) >= MIN_SEEDS
    row["test"] = f"{exact} exact on episodes pooled over seeds, one-sided"
    if na == 0 or nb == 0:
        row.update(note="no episodes", verdict=NOT_TESTED)
        return row
    fn = CRASH_TESTS[exact]
    opposite = "greater" if t.direction == "less" else "less"
    p, q = fn(ka, na, kb, nb, t.direction), fn(ka, na, kb, nb, opposite)
    row.update(estimate=ka / na - kb / nb, p_pooled=p, p_pooled_opposite=q)
    notes = [f"{ka}/{na} vs {kb}/{nb} crashed; seeds with crashes {sa}/{len(ca)} vs {sb}/{len(cb)}"]
    notes += [x for x in (_spread(t.a, ca), _spread(t.b, cb)) if x]
    rates_a, rates_b = [k / n for _, k, n in ca if n], [k / n for _, k, n in cb if n]
    flat = seed_level and interval == "welch" and (ka or kb) and np.ptp(rates_a) == 0 and np.ptp(rates_b) == 0
    if seed_level and not flat:
        if interval == "welch":
            r = seed_interval([np.array([v]) for v in rates_a], [np.array([v]) for v in rates_b], t.direction, alpha,
                              "welch", n_boot, seed)
            row.update(estimate=r["estimate"], lo=r["lo"], hi=r["hi"], p=r["p"], p_test=r["p_test"], df=r["df"],
                       test=r["test"].replace("per-seed means", "per-seed crash likelihoods"))
        else:
            r = crash_bootstrap([(k, n) for _, k, n in ca], [(k, n) for _, k, n in cb], n_boot, 1 - alpha, seed)
            row.update(lo=r["lo"], hi=r["hi"], p=r["p_less"] if t.direction == "less" else r["p_greater"],
                       p_test=two_sided(r["p_less"], r["p_greater"]),
                       test=f"bootstrap (seeds, then episodes) {1 - alpha:.0%} interval")
        row["verdict"] = _interval_verdict(row["lo"], row["hi"], t.direction)
        notes.append(f"within-instance figure ({exact.capitalize()} on pooled episodes): p = {p:.3g} claimed side, "
                     f"{q:.3g} opposite")
    else:
        row.update(p=p, p_test=min(p, q), verdict="supports" if p < alpha else "contradicts" if q < alpha else "cannot tell")
        notes.append(f"p in the opposite direction {q:.3g}")
        if flat:
            row["test"] += " (fallback: no spread between seeds on either side)"
            notes.append("every seed of a side crashed in the same share of its episodes: Welch's interval has no "
                         "width, so the pooled exact test decides")
        elif mode == "seeds":
            row["test"] += f" (fallback: < {MIN_SEEDS} seeds on a side)"
            notes.append(f"a seed-level test needs >= {MIN_SEEDS} seeds per side, here {len(ca)} vs {len(cb)}: "
                         "the verdict is about these trained instances, not the network types")
    if ka == 0 and kb == 0:
        bound = 1.0 - (alpha / 2) ** (1.0 / min(na, nb))     # Clopper-Pearson upper end for 0 of n (the smaller side)
        notes.append(f"no crashes on either side, so the order cannot show here: each side's crash likelihood "
                     f"is below {bound:.2g} (upper end of the {1 - alpha:.0%} Clopper-Pearson interval of 0 of "
                     f"{min(na, nb)}; the stress rows test the order where the networks crash)")
    row["note"] = "; ".join(notes)
    return row


def claim_verdict(verdicts: list[str]) -> str:
    s, c = "supports" in verdicts, "contradicts" in verdicts
    if not (s or c) and all(v == NOT_TESTED for v in verdicts):
        return NOT_TESTED
    return "mixed" if s and c else "supported" if s else "contradicted" if c else "cannot tell"


def evaluate_claims(data: dict[str, list[RunData]], alpha: float = 0.05, crash_test: str = "seeds",
                    n_boot: int = 2000, seed: int = 0, multiplicity: str = "holm",
                    interval: str = "welch") -> tuple[pd.DataFrame, pd.DataFrame]:
    """(per-test rows, per-claim summary) for every claim of claims_for(data). Each row's decision p (``p_test``) is
    adjusted over the distinct tests of all claims (a test two claims share counts once) by ``multiplicity``
    (ADJUSTMENTS): ``p_adj``, and ``verdict_adj``, the raw verdict where p_adj < alpha (or it is "not tested"), else
    "cannot tell". Each
    claim has both verdicts, ``verdict`` from its tests' raw verdicts and ``verdict_adj`` from the adjusted."""
    if multiplicity not in ADJUSTMENTS:
        raise ValueError(f"multiplicity must be one of {tuple(ADJUSTMENTS)}, got {multiplicity!r}")
    done: dict[Test, dict] = {}
    rows = []
    claims = claims_for(data)
    for c in claims:
        for t in c.tests:
            if t not in done:
                done[t] = run_test(t, data, alpha, crash_test, n_boot, seed, interval)
            rows.append((c.id, t))
    distinct = list(done)
    adj = adjust_p([done[t]["p_test"] for t in distinct], multiplicity)
    for t, pa in zip(distinct, adj):
        r = done[t]
        r["p_adj"] = float(pa)
        keep = multiplicity == "none" or pa < alpha
        r["verdict_adj"] = r["verdict"] if keep or r["verdict"] == NOT_TESTED else "cannot tell"
    tests = pd.DataFrame([{"claim": cid, **done[t]} for cid, t in rows])
    summary = []
    for c in claims:
        v = [done[t]["verdict"] for t in c.tests]
        summary.append({"claim": c.id, "text": c.text, "where": c.where, "verdict": claim_verdict(v),
                       "verdict_adj": claim_verdict([done[t]["verdict_adj"] for t in c.tests]),
                       "supports": v.count("supports"), "contradicts": v.count("contradicts"),
                       "cannot_tell": v.count("cannot tell"), "not_tested": v.count(NOT_TESTED)})
    return tests, pd.DataFrame(summary)


def describe_test(r: dict) -> str:
    """One line: 'LTC NCP-19 < LTC fully-19 on crash likelihood (noise all)'."""
    op = "<" if r["direction"] == "less" else ">"
    if r.get("family"):
        return f"{label(r['a'])} {op} {label(r['b'])}: {METRICS[r['metric']][1]} (stress: {r['family']}, {r['season']})"
    return f"{label(r['a'])} {op} {label(r['b'])}: {METRICS[r['metric']][1]} (noise {r['noise']}, {r['season']})"
