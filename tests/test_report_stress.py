"""The report's stress axis (synbench.report.stress and the stress rows of the claims) on synthetic ladders with
known breaking points: counts, the severity nearest 50 %, breaking points, corruption errors and verdicts."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from synbench.metrics import breaking as B
from synbench.report import stress as S
from synbench.report.claims import CLAIMS, run_test
from synbench.report.claims import Test as ClaimTest
from synbench.report.collect import RunData

LEVELS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8)


def _stress_frame(seed: int, m: float, episodes: int = 10, rng=None, width: float = 0.05,
                  families=("noise", "contrast")) -> pd.DataFrame:
    """Episodes of one trained instance whose crash probability at severity s is logistic((s - m) / width)
    on every family (contrast's severities are the same numbers), in two seasons, plus one look."""
    rng = rng or np.random.default_rng(seed)
    rows = []
    for season in ("summer", "winter"):
        for fam, lv in [("clean", 0.0)] + [(f, v) for f in families for v in LEVELS]:
            p = 1 / (1 + np.exp(-(lv - m) / width)) if lv > 0 else 0.0
            for e in range(episodes):
                crashed = bool(rng.random() < p)
                t = float(rng.uniform(1, 19)) if crashed else 20.0
                rows.append({"season": season, "family": fam, "level": lv, "episode": e, "crashed": crashed,
                             "time_s": t, "horizon_s": 20.0, "similarity": 1.0 - lv if fam != "clean" else 1.0,
                             "seed": seed})
    for e in range(episodes):
        rows.append({"season": "fog", "family": "look", "level": 0.0, "episode": e, "crashed": e < 3, "time_s": 20.0,
                     "horizon_s": 20.0, "similarity": 1.0, "seed": seed})
    return pd.DataFrame(rows)


def _net(name: str, m: float, seeds=5, episodes=10, spread=0.0, seed0=0) -> list[RunData]:
    rng = np.random.default_rng(seed0)
    runs = []
    for s in range(seeds):
        r = RunData(name, s, Path("/nonexistent") / f"{name}-s{s}")
        r.stress = _stress_frame(s, m + spread * rng.standard_normal(), episodes, rng)
        runs.append(r)
    return runs


def test_counts_and_levels_follow_the_episodes():
    data = {"ltc-ncp19": _net("ltc-ncp19", 0.35)}
    assert S.families_of(data) == ["noise", "contrast"] and S.seasons_of(data) == ["summer", "winter"]
    assert S.looks_of(data) == ["fog"]
    lv = S.levels_of(data, "noise")
    np.testing.assert_array_equal(lv, (0.0, *LEVELS))
    per = S.ladder_counts(data["ltc-ncp19"], "noise", lv)
    df = data["ltc-ncp19"][0].stress
    k, n = per[0]
    assert n[0] == 20 and n.sum() == 20 * len(lv)                   # clean and each level, two seasons x 10
    expect = df[(df.family == "noise") & np.isclose(df.level, 0.3)]["crashed"].sum()
    assert k[list(lv).index(0.3)] == expect
    summer = S.ladder_counts(data["ltc-ncp19"], "noise", lv, "summer")
    assert summer[0][1][0] == 10


def test_severity_near_half_and_breaking_points_find_the_truth():
    data = {"ltc-ncp19": _net("ltc-ncp19", 0.35, episodes=40), "ctrnn-ncp19": _net("ctrnn-ncp19", 0.55, episodes=40, seed0=1)}
    # pooled over both networks the 50 % crossing is between them; the level nearest 50 % crashes is 0.4 or 0.5
    assert S.severity_near_half(data, "noise") in (0.4, 0.5)
    num, disp = S.table_breaking(data, 0.5, 300, 0)
    both = num[(num.family == "noise") & (num.season == "both")].set_index("network")
    assert abs(both.loc["ltc-ncp19", "point"] - 0.35) < 0.03 and abs(both.loc["ctrnn-ncp19", "point"] - 0.55) < 0.03
    assert both.loc["ltc-ncp19", "lo"] <= both.loc["ltc-ncp19", "point"] <= both.loc["ltc-ncp19", "hi"]
    # the displayed cell is the pooled breaking point of the summed counts
    lv = S.levels_of(data, "noise")
    k = sum(k for k, _ in S.ladder_counts(data["ltc-ncp19"], "noise", lv))
    n = sum(n for _, n in S.ladder_counts(data["ltc-ncp19"], "noise", lv))
    assert list(disp["seasons"][:3]) == ["both", "summer", "winter"]
    assert disp.loc[0, "noise"].startswith(f"{B.breaking_point(lv, k, n):.3g}")
    assert float(disp.loc[0, "lowest crash rate at a ladder's top"]) >= 0.9


def test_a_network_that_never_breaks_is_beyond_the_ladder():
    data = {"ltc-ncp19": _net("ltc-ncp19", 5.0)}                  # never crashes
    num, disp = S.table_breaking(data, 0.5, 200, 0)
    assert np.isinf(num.loc[0, "point"]) and disp.loc[0, "noise"].startswith("> 0.8")


def test_corruption_error_is_one_for_identical_networks_and_ordered_otherwise():
    data = {"ctrnn-fully64": _net("ctrnn-fully64", 0.3, episodes=30), "ltc-fully19": _net("ltc-fully19", 0.3, episodes=30, seed0=0),
            "ctrnn-ncp64": _net("ctrnn-ncp64", 0.6, episodes=30, seed0=2)}
    num, _ = S.table_ce(data)
    ce = num.set_index("network")
    assert ce.loc["ctrnn-fully64", "mCE"] == pytest.approx(1.0)
    assert ce.loc["ltc-fully19", "contrast"] == pytest.approx(1.0)       # the same seeds and draws as the reference
    assert ce.loc["ctrnn-ncp64", "mCE"] < 0.8


def _row(t: ClaimTest, data) -> dict:
    return run_test(t, data, 0.05, "seeds", 400, 0)


def test_stress_rows_decide_a_clear_difference_and_state_power_for_a_tie():
    far = {"ltc-ncp19": _net("ltc-ncp19", 0.25, spread=0.02), "ctrnn-ncp19": _net("ctrnn-ncp19", 0.6, spread=0.02, seed0=1)}
    for metric in ("breaking", "survival"):
        r = _row(ClaimTest(metric, "ltc-ncp19", "ctrnn-ncp19", "less", family="noise"), far)
        assert r["verdict"] == "supports", r          # a breaks earlier / crashes sooner than b
        assert r["hi"] < 0
    r = _row(ClaimTest("mce", "ltc-ncp19", "ctrnn-ncp19", "greater", family="corruptions"), far)
    assert r["verdict"] == "supports" and r["lo"] > 0          # a's mCE against b is above 1
    assert (r["n_a"], r["n_b"]) == (5 * 2 * (len(LEVELS) + 1) * 10,) * 2   # seeds x seasons x (clean + levels) x episodes
    tie = {"ltc-ncp19": _net("ltc-ncp19", 0.4, spread=0.03), "ctrnn-ncp19": _net("ctrnn-ncp19", 0.4, spread=0.03, seed0=1)}
    r = _row(ClaimTest("breaking", "ltc-ncp19", "ctrnn-ncp19", "greater", family="noise"), tie)
    assert r["verdict"] == "cannot tell"
    assert 0 < r["detectable"] < 0.3 and "detectable at alpha 0.05" in r["note"]
    # the detectable difference is (t_.975 + t_.8) / t_.975 of the Welch interval's half-width
    from scipy import stats as sps
    q = sps.t.ppf(0.975, r["df"])
    assert r["detectable"] == pytest.approx((r["hi"] - r["lo"]) / 2 / q * (q + sps.t.ppf(0.8, r["df"])))


def test_stress_rows_without_stress_runs_say_so():
    runs = [RunData("ltc-ncp19", 0, Path("/nonexistent"))]
    r = _row(ClaimTest("breaking", "ltc-ncp19", "ctrnn-ncp19", "greater", family="noise"), {"ltc-ncp19": runs, "ctrnn-ncp19": runs})
    assert r["verdict"] == "not tested" and "no stress runs" in r["note"]


def test_crash_rows_without_crashes_state_a_detectable_difference_and_what_the_paper_would_need():
    def runs(name):
        out = []
        for s in range(5):
            r = RunData(name, s, Path("/nonexistent"))
            r.episodes = pd.DataFrame({"season": ["summer"] * 20, "noise": [0.2] * 20, "crashed": [False] * 20})
            out.append(r)
        return out
    data = {"ltc-ncp19": runs("ltc-ncp19"), "ltc-fully19": runs("ltc-fully19")}
    r = run_test(ClaimTest("crash", "ltc-ncp19", "ltc-fully19", "less", (0.2,)), data, 0.05, "seeds", 300, 0)
    assert r["verdict"] == "cannot tell" and np.isfinite(r["detectable"]) and r["detectable"] > 0
    assert "the paper's difference" in r["note"] and "seeds of 20 episodes" in r["note"]


def test_every_claim_that_needs_the_stress_axis_has_stress_tests():
    fams = {c.id: {t.family for t in c.tests} for c in CLAIMS}
    for cid in ("crash-order", "crash-noise", "similarity"):
        assert "noise" in fams[cid]
    assert {t.metric for t in next(c for c in CLAIMS if c.id == "crash-order").tests} >= {"crash", "breaking",
                                                                                            "survival", "mce"}


def test_figures_draw(tmp_path):
    data = {"ltc-ncp19": _net("ltc-ncp19", 0.35), "ctrnn-ncp19": _net("ctrnn-ncp19", 0.5, seed0=1)}
    assert S.crash_curves_figure(data, tmp_path / "c.png", 200, 0).stat().st_size > 10_000
    assert S.survival_figure(data, tmp_path / "s.png").stat().st_size > 5_000
    num, disp = S.table_looks(data)
    fog = num[(num.network == "ltc-ncp19") & (num.world == "fog")].iloc[0]
    assert fog["crashes"] == 15 and fog["episodes"] == 50 and fog["unseen"]


def test_the_season_holdout_table_sets_one_season_training_beside_both():
    data = {"ltc-ncp19": _net("ltc-ncp19", 0.5)}
    held = {"ltc-ncp19": _net("ltc-ncp19", 0.25, seed0=3)}      # trained on summer alone: breaks earlier in winter
    num, disp = S.table_holdout(data, held, "summer", 0.5, 200, 0)
    assert set(num["season"]) == {"winter"} and set(num["trained"]) == {"both seasons", "summer only"}
    noise = num[num.family == "noise"].set_index("trained")["point"]
    assert noise["summer only"] < noise["both seasons"]
    assert list(disp["trained on"]) == ["both seasons", "summer only"] and set(disp["driven in"]) == {"winter"}
    assert S.table_holdout(data, {"ltc-ncp19": [RunData("ltc-ncp19", 0, Path("/x"))]}, "summer", 0.5, 100, 0)[0].empty


def test_a_season_without_the_ladder_is_a_gap_and_a_crossing_below_the_first_severity_is_marked():
    data = {"ltc-ncp19": _net("ltc-ncp19", 0.35)}
    for r in data["ltc-ncp19"]:           # drop winter's contrast ladder: only its clean run is left there
        r.stress = r.stress[~((r.stress.season == "winter") & (r.stress.family == "contrast"))]
    num, disp = S.table_breaking(data, 0.5, 200, 0)
    assert np.isnan(num[(num.family == "contrast") & (num.season == "winter")]["point"]).all()
    assert disp.loc[2, "contrast"] == S.DASH and disp.loc[1, "contrast"] != S.DASH
    early = {"ltc-ncp19": _net("ltc-ncp19", 0.03)}      # breaks before the first severity (0.1)
    assert "(< 0.1)" in S.table_breaking(early, 0.5, 200, 0)[1].loc[0, "noise"]
