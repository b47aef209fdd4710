"""The claims' crash-likelihood tests (trained instance as the unit of evidence) and the training
convergence table, on hand-built runs whose answers are known analytically."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from omegaconf import OmegaConf

from synbench.errors import UserError
from synbench.metrics.stats import barnard_exact, fisher_exact
from synbench.report.claims import CRASH_MODES, run_test
from synbench.report.claims import Test as ClaimTest
from synbench.report.collect import RunData
from synbench.report.tables import convergence, flagged_instances, table_convergence

A, B = "ltc-ncp19", "ltc-fully19"
N_BOOT = 2000


def _runs(net: str, counts: list[tuple[int, int]], conditions: bool = False) -> list[RunData]:
    """One RunData per (crashes, episodes) pair, seeds 0, 1, ...: winter episodes at noise 0.2, the first k
    crashed (or, with ``conditions``, only the per-condition counts of conditions.parquet)."""
    out = []
    for s, (k, n) in enumerate(counts):
        r = RunData(net, s, Path(f"/nonexistent/{net}-s{s}"))
        if conditions:
            r.conditions = pd.DataFrame({"season": ["winter"], "noise": [0.2], "crashes": [k], "episodes": [n]})
        else:
            r.episodes = pd.DataFrame({"season": ["winter"] * n, "noise": [0.2] * n, "crashed": np.arange(n) < k})
        out.append(r)
    return out


def _test(a_counts, b_counts, direction="less", mode="seeds", conditions=False, interval="welch") -> dict:
    data = {A: _runs(A, a_counts, conditions), B: _runs(B, b_counts, conditions)}
    return run_test(ClaimTest("crash", A, B, direction), data, 0.05, mode, N_BOOT, 0, interval)


def _mc_tol(p: float, n: int = N_BOOT) -> float:
    return 4.5 * math.sqrt(p * (1 - p) / n) + 2 / (n + 1)


def _welch(a_counts, b_counts, direction):
    """scipy's Welch test on the per-seed crash likelihoods: (interval at 95 %, one-sided p)."""
    from scipy.stats import ttest_ind
    ra, rb = [k / n for k, n in a_counts], [k / n for k, n in b_counts]
    ci = ttest_ind(ra, rb, equal_var=False).confidence_interval(0.95)
    return (ci.low, ci.high), ttest_ind(ra, rb, equal_var=False, alternative=direction).pvalue


def test_crashes_in_one_of_five_seeds_cannot_tell_though_pooled_episodes_would():
    """The old study's shape at noise 0.2: 15/40 crashes in one LTC NCP-19 seed, none in its other four.
    Seeds as the unit: likelihoods (0.375, 0, 0, 0, 0) against none, mean 0.075 with se 0.075 (t = 1, 4 df), so
    Welch's interval holds 0: cannot tell. The pooled-episode Barnard test (15/200 vs 0/200) would call it a
    contradiction."""
    a = [(15, 40)] + [(0, 40)] * 4
    for b in ([(0, 40)] * 5, [(3, 40), (3, 40), (0, 40), (0, 40), (0, 40)]):
        r = _test(a, b, "less")
        (lo, hi), p = _welch(a, b, "less")
        assert r["verdict"] == "cannot tell" and r["test"].startswith("Welch t interval over per-seed crash likelihoods")
        assert (r["lo"], r["hi"], r["p"]) == pytest.approx((lo, hi, p)) and r["lo"] <= 0 <= r["hi"]
        assert r["p_pooled_opposite"] == pytest.approx(barnard_exact(15, 200, sum(k for k, _ in b), 200, "greater"))
        assert "all of LTC NCP-19's crashes in seed 0" in r["note"]
    r = _test(a, [(0, 40)] * 5, "less")
    assert r["estimate"] == pytest.approx(0.075) and r["df"] == pytest.approx(4.0)
    assert r["p_pooled_opposite"] < 1e-4                          # pooled episodes: "contradicts"
    assert "15/200 vs 0/200 crashed; seeds with crashes 1/5 vs 0/5" in r["note"]
    # the same data under the old rule (pooled episodes decide) contradicts: the rule is what changed
    assert _test(a, [(0, 40)] * 5, "less", mode="barnard")["verdict"] == "contradicts"


def test_two_level_bootstrap_is_still_there_as_report_interval_bootstrap():
    """report.interval=bootstrap: a replicate has no crash of A exactly when the crashing seed is never drawn
    (a drawn seed shows none of its 15 crashes with P = (25/40)^40 < 1e-8): P = (4/5)^5 = 0.32768, the one-sided
    p that A crashes more; the interval's lower end is 0."""
    a = [(15, 40)] + [(0, 40)] * 4
    r = _test(a, [(0, 40)] * 5, "less", interval="bootstrap")
    assert r["test"].startswith("bootstrap (seeds, then episodes)") and r["verdict"] == "cannot tell"
    assert r["p"] == 1.0 and r["lo"] == 0.0                       # A - B >= 0 in every replicate
    assert _test(a, [(0, 40)] * 5, "greater", interval="bootstrap")["p"] == pytest.approx(0.8 ** 5, abs=_mc_tol(0.33))


def test_crashes_spread_over_every_seed_decide():
    """4 ± 1 of 20 crashes in each of five seeds against none: Welch's interval excludes 0, as scipy's does; three of
    five seeds crashing in every episode against none is mean 0.6, se 0.245, t = 2.45 < t_4 = 2.78: not decided."""
    b = [(4, 20), (3, 20), (5, 20), (4, 20), (4, 20)]
    r = _test([(0, 20)] * 5, b, "less")
    (lo, hi), p = _welch([(0, 20)] * 5, b, "less")
    assert r["verdict"] == "supports" and (r["lo"], r["hi"], r["p"]) == pytest.approx((lo, hi, p)) and hi < 0
    assert r["estimate"] == pytest.approx(-0.2) and "seeds with crashes 0/5 vs 5/5" in r["note"]
    assert _test([(0, 20)] * 5, b, "greater")["verdict"] == "contradicts"
    three = _test([(0, 20)] * 5, [(20, 20)] * 3 + [(0, 20)] * 2, "less")
    assert three["verdict"] == "cannot tell" and three["estimate"] == pytest.approx(-0.6)
    assert (three["lo"], three["hi"]) == pytest.approx(_welch([(0, 20)] * 5, [(20, 20)] * 3 + [(0, 20)] * 2, "less")[0])


def test_no_crashes_on_either_side_states_the_upper_bound():
    import scipy.stats as sps
    r = _test([(0, 50)] * 3, [(0, 60)] * 3)
    assert r["verdict"] == "cannot tell" and (r["lo"], r["hi"], r["estimate"]) == (0, 0, 0)
    assert r["p"] == 1.0 and "no crashes on either side" in r["note"]
    upper = sps.beta.ppf(0.975, 1, 150)           # Clopper-Pearson's upper end for 0 of 150 (the smaller side)
    assert f"below {upper:.2g} " in r["note"] and "0 of 150" in r["note"]


def test_one_seed_per_side_falls_back_to_the_pooled_exact_test_and_says_so():
    r = _test([(0, 100)], [(20, 100)] * 1)
    assert r["p"] == pytest.approx(barnard_exact(0, 100, 20, 100, "less")) and r["verdict"] == "supports"
    assert "fallback: < 2 seeds on a side" in r["test"] and r["test"].startswith("barnard exact")
    assert "needs >= 2 seeds per side, here 1 vs 1" in r["note"] and math.isnan(r["lo"])
    r = _test([(0, 100)], [(20, 100)] * 3)             # one side short is enough to fall back
    assert "fallback" in r["test"] and "here 1 vs 3" in r["note"]


def test_pooled_modes_decide_by_the_exact_test():
    for mode, fn in (("barnard", barnard_exact), ("fisher", fisher_exact)):
        r = _test([(1, 40)] * 3, [(4, 40)] * 3, "less", mode=mode)
        p, q = fn(3, 120, 12, 120, "less"), fn(3, 120, 12, 120, "greater")
        assert (r["p"], r["p_pooled"], r["p_pooled_opposite"]) == pytest.approx((p, p, q))
        assert r["verdict"] == ("supports" if p < 0.05 else "cannot tell") and "fallback" not in r["test"]
        assert r["test"] == f"{mode} exact on episodes pooled over seeds, one-sided"
        assert r["note"] == f"3/120 vs 12/120 crashed; seeds with crashes 3/3 vs 3/3; p in the opposite direction {q:.3g}"
    with pytest.raises(ValueError, match="seeds"):
        _test([(1, 40)] * 2, [(1, 40)] * 2, mode="chi2")


def test_conditions_counts_give_the_same_test_as_episode_flags():
    a, b = [(2, 30), (0, 30), (1, 30)], [(5, 30), (3, 30), (4, 30)]
    r1, r2 = _test(a, b), _test(a, b, conditions=True)
    assert {k: r1[k] for k in ("lo", "hi", "p", "verdict", "note")} == {k: r2[k] for k in ("lo", "hi", "p", "verdict", "note")}


def test_invalid_crash_test_names_every_valid_value():
    from synbench.stages.report import _settings
    rc = {"alpha": 0.05, "crash_test": "chi2", "n_boot": 200, "boot_seed": 0, "noisy_level": 0.1,
          "multiplicity": "holm", "interval": "welch"}
    with pytest.raises(UserError) as e:
        _settings(OmegaConf.create({"report": rc}))
    assert str(e.value) == "config key report.crash_test='chi2'; valid: " + ", ".join(CRASH_MODES)
    assert tuple(CRASH_MODES) == ("seeds", "barnard", "fisher")
    for key, bad in (("converge_tol", -0.1), ("outlier_factor", 0.5)):
        with pytest.raises(UserError, match=f"report.{key}"):
            _settings(OmegaConf.create({"report": {**rc, "crash_test": "seeds", key: bad}}))


# ------------------------------------------------------------------------------ training convergence
def _hist(val) -> pd.DataFrame:
    return pd.DataFrame({"epoch": np.arange(1, len(val) + 1), "train_loss": val, "val_loss": val})


def test_convergence_of_one_history():
    c = convergence(_hist([3.0, 2.0, 1.5, 1.2]))                 # still falling: 20 % below the best before
    assert (c["epochs"], c["best_epoch"], c["best_val_mse"]) == (4, 4, 1.2)
    assert c["last_gain"] == pytest.approx(0.3 / 1.5) and c["still_falling"]
    c = convergence(_hist([3.0, 2.0, 1.5, 1.5, 1.499]))           # best is last, but by 0.07 % < 2 %: flat
    assert c["best_epoch"] == 5 and c["last_gain"] == pytest.approx(0.001 / 1.5) and not c["still_falling"]
    assert convergence(_hist([3.0, 2.0, 1.5, 1.499]), converge_tol=0.0)["still_falling"]
    c = convergence(_hist([3.0, 1.0, 1.1]))                       # went back up: best epoch 2
    assert c["best_epoch"] == 2 and c["last_gain"] == pytest.approx(-0.1) and not c["still_falling"]
    c = convergence(_hist([3.0]))                                 # one epoch: no best before it, no flag
    assert c["epochs"] == 1 and math.isnan(c["last_gain"]) and not c["still_falling"]
    c = convergence(None)
    assert c["epochs"] == 0 and math.isnan(c["best_val_mse"]) and not c["still_falling"]


def test_convergence_table_flags_the_outlier_and_the_falling_curve():
    """Five seeds with best val MSE 0.9, 0.85, 2.05, 0.98, 0.93 (the old study's LTC NCP-19): median 0.93,
    2.05 / 0.93 = 2.2 > 1.5; seed 2's curve still falls at its last epoch, the others are flat."""
    best = [0.9, 0.85, 2.05, 0.98, 0.93]
    runs = []
    for s, b in enumerate(best):
        r = RunData(A, s, Path(f"/nonexistent/{A}-s{s}"))
        r.history = _hist([3.0, 2.3, 2.2, 2.05] if s == 2 else [3.0, 1.2, b, b])
        runs.append(r)
    runs.append(RunData(A, 5, Path("/nonexistent/no-history")))
    num, disp = table_convergence({A: runs})
    assert list(num["seed"]) == [0, 1, 2, 3, 4, 5] and len(disp) == 6
    assert list(num["outlier"]) == [False, False, True, False, False, False]
    assert list(num["still_falling"]) == [False, False, True, False, False, False]
    assert num.loc[2, "network_median"] == pytest.approx(0.93) and num.loc[2, "ratio_to_median"] == pytest.approx(2.05 / 0.93)
    assert num.loc[2, "last_gain"] == pytest.approx(0.15 / 2.2) and num.loc[0, "best_epoch"] == 3
    assert disp.loc[2, "flags"] == "still falling, outlier" and disp.loc[5, "best val MSE"] == "—"
    lines = flagged_instances(num)
    assert len(lines) == 1 and lines[0].startswith("LTC NCP-19 seed 2: still falling (best at its last epoch, 4, 6.8 %")
    assert "outlier (best val MSE 2.05, 2.20× its network's median 0.93)" in lines[0]
    # a stricter factor flags nobody; a looser tolerance unflags the falling curve
    num2, _ = table_convergence({A: runs}, converge_tol=0.1, outlier_factor=2.5)
    assert not num2["outlier"].any() and not num2["still_falling"].any()


def test_holm_keeps_the_strong_difference_and_drops_the_marginal_one(monkeypatch):
    """Three distinct crash tests (one shared by two claims): a difference no adjustment removes, one whose
    pooled exact p lies between alpha / 2 and alpha (raw: supports; Holm, second smallest of 3: times 2, cannot
    tell), and a null."""
    from synbench.metrics.stats import adjust_p
    from synbench.report import claims as C
    nets = ("ltc-ncp19", "ltc-fully19", "ctrnn-ncp19", "ctrnn-ncp64", "ctrnn-fully64")
    counts = {nets[0]: [(0, 30)], nets[1]: [(15, 30)], nets[2]: [(4, 30)], nets[3]: [(10, 30)], nets[4]: [(5, 30)]}
    data = {n: _runs(n, c) for n, c in counts.items()}
    strong, marginal, null = (ClaimTest("crash", nets[0], nets[1], "less"), ClaimTest("crash", nets[2], nets[3], "less"),
                              ClaimTest("crash", nets[4], nets[2], "less"))
    monkeypatch.setattr(C, "CLAIMS", (C.Claim("x", "x", "", (strong, marginal)), C.Claim("y", "y", "", (strong,)),
                                      C.Claim("z", "z", "", (marginal, null))))
    p_marginal = barnard_exact(4, 30, 10, 30, "less")
    assert 0.05 / 2 < p_marginal < 0.05
    tests, claims = C.evaluate_claims(data, 0.05, "barnard", 200, 0, "holm")
    assert len(tests) == 5                              # rows per claim; the shared test computed once
    distinct = tests.drop_duplicates(["a", "b"])
    assert len(distinct) == 3
    np.testing.assert_allclose(distinct["p_adj"], adjust_p(distinct["p_test"], "holm"))
    row = dict(zip(zip(tests["a"], tests["b"]), tests.to_dict("records")))
    assert row[(nets[0], nets[1])]["verdict"] == row[(nets[0], nets[1])]["verdict_adj"] == "supports"
    assert row[(nets[2], nets[3])]["p_test"] == pytest.approx(p_marginal)
    assert row[(nets[2], nets[3])]["verdict"] == "supports" and row[(nets[2], nets[3])]["verdict_adj"] == "cannot tell"
    assert row[(nets[4], nets[2])]["verdict_adj"] == "cannot tell"
    v = claims.set_index("claim")
    assert list(v["verdict"]) == ["supported", "supported", "supported"]
    assert list(v["verdict_adj"]) == ["supported", "supported", "cannot tell"]
    _, none = C.evaluate_claims(data, 0.05, "barnard", 200, 0, "none")
    assert list(none["verdict_adj"]) == list(none["verdict"])
    with pytest.raises(ValueError, match="holm"):
        C.evaluate_claims(data, 0.05, "barnard", 200, 0, "sidak")


def test_a_test_whose_network_is_missing_is_not_tested_and_counts_in_no_adjustment(monkeypatch):
    """Three networks of five: the tests naming a missing one are "not tested" (no estimate, no p), Holm adjusts
    over the tested ones only, a claim of only untested tests is "not tested", and one with a tested test keeps
    that test's verdict."""
    from synbench.metrics.stats import adjust_p
    from synbench.report import claims as C
    data = {"ltc-ncp19": _runs("ltc-ncp19", [(0, 30)]), "ltc-fully19": _runs("ltc-fully19", [(15, 30)]),
            "ctrnn-ncp19": _runs("ctrnn-ncp19", [(4, 30)])}
    tested, other = ClaimTest("crash", "ltc-ncp19", "ltc-fully19", "less"), ClaimTest("crash", "ctrnn-ncp19", "ltc-fully19", "less")
    gone, gone2 = ClaimTest("crash", "ltc-ncp19", "ctrnn-fully64", "less"), ClaimTest("mse", "ctrnn-ncp64", "ltc-ncp19", "less")
    monkeypatch.setattr(C, "CLAIMS", (C.Claim("x", "x", "", (tested, gone)), C.Claim("y", "y", "", (gone, gone2)),
                                      C.Claim("z", "z", "", (other,))))
    tests, claims = C.evaluate_claims(data, 0.05, "barnard", 200, 0, "holm")
    row = dict(zip(zip(tests["a"], tests["b"]), tests.to_dict("records")))
    for a, b in ((gone.a, gone.b), (gone2.a, gone2.b)):
        r = row[(a, b)]
        assert r["verdict"] == r["verdict_adj"] == "not tested" and "is not in this experiment" in r["note"]
        assert math.isnan(r["estimate"]) and math.isnan(r["p_test"]) and math.isnan(r["p_adj"])
    ps = [barnard_exact(0, 30, 15, 30, "less"), barnard_exact(4, 30, 15, 30, "less")]
    np.testing.assert_allclose([row[(tested.a, tested.b)]["p_adj"], row[(other.a, other.b)]["p_adj"]], adjust_p(ps, "holm"))
    v = claims.set_index("claim")
    assert list(v["verdict"]) == ["supported", "not tested", "supported"]
    assert list(v["not_tested"]) == [1, 2, 0] and list(v["cannot_tell"]) == [0, 0, 0]
    assert C.claim_verdict(["not tested", "cannot tell"]) == "cannot tell"


def test_replication_compares_only_what_both_studies_tested():
    from synbench.report.replication import KEYS, compare_claims, compare_tests
    key = dict(metric="crash", a="x", b="y", direction="less", noise="all", season="both", family="")
    here = pd.DataFrame([{**key, "claim": c, "verdict": v} for c, v in (("p", "supports"), ("q", "not tested"),
                                                                        ("r", "cannot tell"), ("s", "supports"))])
    there = pd.DataFrame([{**key, "claim": c, "verdict": v} for c, v in (("p", "supports"), ("q", "supports"),
                                                                         ("r", "not tested"), ("s", "cannot tell"))])
    t = compare_tests(here, there)
    assert list(t["compared"]) == [True, False, False, True] and list(t["agree"]) == [True, False, False, False]
    assert set(KEYS) <= set(t.columns)
    c = compare_claims(here[["claim", "verdict"]], there[["claim", "verdict"]])
    assert list(c["status"]) == ["replicated", "not tested here", "not tested there", "fragile"]


def test_the_lineage_claims_join_only_where_both_lrc_networks_ran():
    from synbench.report.claims import CLAIMS, claims_for
    five = {n: _runs(n, [(0, 20)] * 2) for n in ("ltc-ncp19", "ltc-fully19", "ctrnn-ncp19", "ctrnn-ncp64", "ctrnn-fully64")}
    assert claims_for(five) == CLAIMS
    seven = {**five, "lrc-ncp19": _runs("lrc-ncp19", [(0, 20)] * 2), "lrc-fully19": _runs("lrc-fully19", [(1, 20)] * 2)}
    extra = claims_for(seven)[len(CLAIMS):]
    assert [c.id for c in extra] == ["lrc-ncp", "lrc-fully"]
    assert {(t.a, t.b) for t in extra[0].tests} == {("lrc-ncp19", "ltc-ncp19")}
    assert {t.metric for t in extra[1].tests} >= {"crash", "lipschitz", "similarity", "mse", "breaking", "mce"}


def test_the_smooth_claim_also_tests_the_lipschitz_constant_after_the_warm_up():
    """A start transient that makes A's whole-episode Lipschitz constant as high as B's hides that A steers
    less smoothly afterwards: the lipschitz row cannot tell, the lipschitz_warm row contradicts "A smoother", with
    Welch's interval over the per-seed means (scipy's, exactly)."""
    from scipy.stats import ttest_ind

    from synbench.report.claims import CLAIMS
    smooth = next(c for c in CLAIMS if c.id == "smooth")
    assert {t.metric for t in smooth.tests} == {"lipschitz", "lipschitz_warm"}
    rng = np.random.default_rng(0)
    warm = {A: 0.012 + 0.001 * rng.standard_normal(5), B: 0.008 + 0.001 * rng.standard_normal(5)}
    data = {}
    for net in (A, B):
        data[net] = []
        for s in range(5):
            r = RunData(net, s, Path(f"/nonexistent/{net}-s{s}"))
            r.episodes = pd.DataFrame({"season": ["summer"] * 8, "noise": [0.0, 0.1] * 4,
                                       "lipschitz": 0.02 + 0.002 * rng.standard_normal(8), "lipschitz_warm": warm[net][s]})
            data[net].append(r)
    whole = run_test(ClaimTest("lipschitz", A, B, "less", (0.0, 0.1)), data, 0.05, "seeds", N_BOOT, 0)
    after = run_test(ClaimTest("lipschitz_warm", A, B, "less", (0.0, 0.1)), data, 0.05, "seeds", N_BOOT, 0)
    assert whole["verdict"] == "cannot tell" and after["verdict"] == "contradicts"
    ci = ttest_ind(warm[A], warm[B], equal_var=False).confidence_interval(0.95)
    assert (after["lo"], after["hi"]) == pytest.approx((ci.low, ci.high), rel=1e-9)
