"""report stage on fake artifacts whose statistics are known by construction."""
from __future__ import annotations

import math
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import last_json, run_cli
from synbench.config import compose
from synbench.io import read_parquet, write_parquet
from synbench.metrics.stats import wilson_interval
from synbench.networks import label, network_id
from synbench.report import paper

NETS = list(paper.NETWORKS)
N_EP = 40  # episodes per (season, noise) per seed
#: designed crash counts per seed at (noise 0, 0.1, 0.2), both seasons alike
CRASHES = {"ltc-ncp19": (0, 0, 0), "ltc-fully19": (0, 0, 1), "ctrnn-ncp19": (0, 0, 2),
           "ctrnn-ncp64": (0, 0, 0), "ctrnn-fully64": (0, 6, 25)}
#: designed per-episode Lipschitz level (LTC NCP-19 is *rougher* than LTC fully-19: a contradiction)
LIP = {"ltc-ncp19": 0.030, "ltc-fully19": 0.010, "ctrnn-ncp19": 0.031, "ctrnn-ncp64": 0.02, "ctrnn-fully64": 0.02}
MSE = {"ltc-ncp19": (0.5, 0.7)}  # per seed; others 0.3, 0.31


def test_one_spelling_of_network_names():
    """The paper's five networks get its spelling, every other network the same spelling rules."""
    assert [label(n) for n in NETS] == ["LTC NCP-19", "LTC fully-19", "CT-RNN NCP-19", "CT-RNN NCP-64", "CT-RNN fully-64"]
    assert [network_id(*paper.NETWORKS[n]) for n in NETS] == NETS
    assert label("sltc-ncp19") == "sLTC NCP-19" and label("sctrnn-random32") == "sCT-RNN random-32"
    assert label("reference-expert") == "expert (reference)"


def _episodes(net: str, seed: int) -> pd.DataFrame:
    rng = np.random.default_rng(zlib.crc32(f"{net}-s{seed}".encode()))   # hash() of a str changes per process
    rows = []
    for season in ("summer", "winter"):
        for j, noise in enumerate((0.0, 0.1, 0.2)):
            k = CRASHES[net][j]
            for e in range(N_EP):
                rows.append({"season": season, "noise": noise, "episode": e, "crashed": e < k, "steps": 100,
                             "time_s": 10.0, "distance_m": 100.0, "seed": seed,
                             "lipschitz": LIP[net] + 0.001 * rng.standard_normal(),
                             "lipschitz_warm": LIP[net] / 2,                       # after the warm-up
                             "similarity": 0.9 + 0.01 * rng.standard_normal(),    # same law for all: no claim
                             "position_gap_m": 0.1, "activity_corr": (0.6 if net.startswith("ltc") else 0.3)
                             + 0.02 * rng.standard_normal()})
    return pd.DataFrame(rows)


def make_runs(root: Path, seeds=(0, 1)) -> None:
    for net in NETS:
        for seed in seeds:
            d = root / "runs" / f"{net}-s{seed}"
            write_parquet(pd.DataFrame({"epoch": [0, 1, 2], "train_loss": [3.0, 2.0, 1.5], "val_loss": [3.5, 2.5, 2.0],
                                        "val_wmse": [4.0, 3.0, 2.5], "lr": [1e-3, 5e-4, 0.0], "seconds": [1.0] * 3}),
                          d / "history.parquet")
            mse = MSE.get(net, (0.3, 0.31))[seed]
            write_parquet(pd.DataFrame({"season": ["summer", "winter"], "mse": [mse, mse], "wmse": [2 * mse, 2 * mse],
                                        "n_frames": [100, 300]}), d / "evaluate.parquet")
            write_parquet(_episodes(net, seed), d / "simulate" / "episodes.parquet")
            ssim = 0.9 if net == "ltc-ncp19" else 0.5
            write_parquet(pd.DataFrame({"season": ["summer", "winter"] * 10, "noise": [0.1] * 20, "frame": range(20),
                                        "ssim": ssim + 0.01 * np.sin(np.arange(20)),
                                        "ssim_noabs": ssim + 0.01 * np.sin(np.arange(20)), "ssim_abs": [0.8] * 20}),
                          d / "saliency" / "ssim.parquet")


def _report(root: Path, *extra: str) -> dict:
    from synbench.stages import report
    return report.run(compose(["experiment=smoke", "seeds=[0,1]", f"root={root}", *extra]))


def test_report_tables_and_claims(root):
    make_runs(root)
    write_parquet(pd.DataFrame({"epoch": [0, 1, 2], "train_loss": [9.0, 8.0, 8.0], "val_loss": [9.0, 8.0, 8.0],
                                "val_wmse": [9.0, 8.0, 8.0], "lr": [1e-3] * 3, "seconds": [1.0] * 3}),
                  root / "runs" / "ltc-ncp19-s1" / "history.parquet")
    out = _report(root, "report.n_boot=400")
    res = root / "results"
    md = (res / "report.md").read_text()
    assert (res / "report.html").read_text().startswith("<!doctype html>")
    assert "Table III" in md and "Claims" in md

    t2 = read_parquet(res / "tables" / "table2.parquet").set_index("network")
    assert t2.loc["ltc-ncp19", "mse_mean"] == pytest.approx(0.6)
    assert t2.loc["ltc-ncp19", "mse_std"] == pytest.approx(np.std([0.5, 0.7], ddof=1))
    assert t2.loc["ltc-ncp19", "paper_mse_mean"] == paper.TABLE2["ltc-ncp19"]["mse"][0]
    assert "0.600 ± 0.141" in md
    # the paper's formula divides synbench's wMSE (2 x MSE here) by the run's 400 frames once more
    assert t2.loc["ltc-ncp19", "wmse_paper_mean"] == pytest.approx(np.mean([2 * 0.5 / 400, 2 * 0.7 / 400]))

    t4 = read_parquet(res / "tables" / "table4_lipschitz.parquet").set_index(["network", "season", "noise"])
    row = t4.loc[("ltc-ncp19", "winter", 0.1)]
    assert row["warm_mean"] == pytest.approx(LIP["ltc-ncp19"] / 2) and row["paper_mean"] == 0.0113
    assert "S 0 after warm-up" in md
    sa = read_parquet(res / "tables" / "ssim_abs.parquet").set_index(["network", "metric"])
    assert sa.loc[("ltc-ncp19", "ssim_abs"), "mean"] == pytest.approx(0.8)
    assert sa.loc[("ltc-ncp19", "ssim_noabs"), "mean"] == pytest.approx(0.9 + 0.01 * np.sin(np.arange(20)).mean())
    assert "0.1 abs=true (paper text)" in md and "saliency.abs=false" in md

    t3 = read_parquet(res / "tables" / "table3.parquet")
    row = t3[(t3.network == "ctrnn-fully64") & (t3.season == "winter") & np.isclose(t3.noise, 0.2)].iloc[0]
    assert (row.crashes, row.episodes) == (50, 80)  # 25 per seed, 2 seeds
    assert (row.wilson_lo, row.wilson_hi) == pytest.approx(wilson_interval(50, 80))
    assert row.paper_rate == paper.TABLE3["ctrnn-fully64"][("winter", 0.2)]

    tests = read_parquet(res / "tables" / "claim_tests.parquet")

    def verdict(claim, metric, a, b):
        r = tests[(tests.claim == claim) & (tests.metric == metric) & (tests.a == a) & (tests.b == b)]
        assert len(r) == 1
        return r.iloc[0]

    assert verdict("crash-noise", "crash", "ctrnn-ncp64", "ctrnn-fully64").verdict == "supports"
    # 0/160 vs 4/160 at noise 0.2 (both seasons, 2 seeds of 0/80 vs 2/80 each): every seed of a side crashed alike,
    # so Welch's interval over the seeds' likelihoods has no width and Barnard on the pooled table decides, saying so
    from synbench.metrics.stats import barnard_exact
    r = verdict("crash-noise", "crash", "ltc-ncp19", "ltc-fully19")
    ref = barnard_exact(0, 160, 4, 160, "less")
    assert (r.n_a, r.n_b) == (160, 160) and r.p_pooled == pytest.approx(ref, rel=1e-4) == r.p
    assert r.test == "barnard exact on episodes pooled over seeds, one-sided (fallback: no spread between seeds on " \
                     "either side)" and "Welch's interval has no width" in r.note
    assert "seeds with crashes 0/2 vs 2/2" in r.note and (r.seeds_a, r.crash_seeds_b) == (2, 2)
    assert r.verdict == ("supports" if ref < 0.05 else "cannot tell")
    r = verdict("crash-order", "crash", "ltc-ncp19", "ctrnn-fully64")   # 0/320 vs 24/320 at noise <= 0.1
    assert r.verdict == "supports" and r.estimate == pytest.approx(-24 / 320)
    assert verdict("ncp-ltc", "lipschitz", "ltc-ncp19", "ltc-fully19").verdict == "contradicts"
    assert verdict("ncp-ltc", "similarity", "ltc-ncp19", "ltc-fully19").verdict == "cannot tell"
    assert verdict("ssim", "ssim", "ltc-ncp19", "ctrnn-fully64").verdict == "supports"
    r = verdict("ncp-ltc", "mse", "ltc-ncp19", "ltc-fully19")     # seeds (0.5, 0.7) vs (0.3, 0.31)
    from scipy.stats import ttest_ind
    ci = ttest_ind([0.5, 0.7], [0.3, 0.31], equal_var=False).confidence_interval(0.95)
    assert (r.lo, r.hi) == pytest.approx((ci.low, ci.high)) and r.estimate == pytest.approx(0.295)
    assert r.verdict == ("contradicts" if ci.low > 0 else "cannot tell")
    assert r.p_test == pytest.approx(ttest_ind([0.5, 0.7], [0.3, 0.31], equal_var=False).pvalue)
    distinct = tests.drop_duplicates(["metric", "a", "b", "direction", "noise", "season", "family"])
    from synbench.metrics.stats import adjust_p
    np.testing.assert_allclose(distinct["p_adj"], adjust_p(distinct["p_test"], "holm"))   # report.multiplicity=holm
    kept = distinct[~distinct.verdict.isin(["cannot tell", "not tested"])]
    untested = distinct[distinct.verdict == "not tested"]
    assert len(untested) and (untested.family != "").all() and untested.p_adj.isna().all()  # no stress runs here
    assert ((kept.verdict_adj == kept.verdict) == (kept.p_adj < 0.05)).all()
    assert "Adjusted for the number of tests (report.multiplicity=holm)" in md and "verdict, Holm" in md
    act = verdict("activity", "activity_corr", "ltc-fully19", "ctrnn-fully64")
    assert act.verdict == "supports" and act.estimate == pytest.approx(0.3, abs=0.01)
    claims = read_parquet(res / "tables" / "claims.parquet").set_index("claim")
    assert claims.loc["ncp-ltc", "verdict"] == "mixed"       # SSIM supports, Lipschitz contradicts
    assert claims.loc["ssim", "verdict"] == "supported"
    assert out["claims"]["ssim"] == "supported" and out["runs"] == 10
    assert (res / "figures" / "training.png").exists() and (res / "figures" / "crashes.png").exists()

    # training convergence: every fake history falls 2.5 -> 2.0 (20 %) at its last epoch, except LTC NCP-19
    # seed 1's, flat and 4x worse (median of its network's two seeds (2 + 8) / 2 = 5: 8 / 5 = 1.6 > 1.5)
    conv = read_parquet(res / "tables" / "convergence.parquet").set_index(["network", "seed"])
    assert len(conv) == 10 and conv.loc[("ltc-ncp19", 1), "outlier"] and not conv.loc[("ltc-ncp19", 1), "still_falling"]
    assert conv.loc[("ltc-ncp19", 1), "ratio_to_median"] == pytest.approx(1.6)
    others = conv.drop(("ltc-ncp19", 1))
    assert others["still_falling"].all() and not others["outlier"].any()
    assert others["last_gain"].to_numpy() == pytest.approx(0.2)
    claims_part = md[md.index("## Claims"):md.index("| claim |")]    # above the claims table
    assert "LTC NCP-19 seed 1: outlier (best val MSE 8" in claims_part and "LTC fully-19 seed 0: still falling" in claims_part
    assert "## Training convergence" in md


def test_paper_numbers_never_in_measured_columns(root):
    # only LTC NCP-19 has runs: every other network's measured cells must be gaps, its paper cells filled
    make_runs(root)
    for net in NETS[1:]:
        for s in (0, 1):
            import shutil
            shutil.rmtree(root / "runs" / f"{net}-s{s}")
    _report(root, "report.n_boot=200")
    res = root / "results"
    t4 = read_parquet(res / "tables" / "table4_lipschitz.parquet")
    other = t4[t4.network != "ltc-ncp19"]
    assert other["mean"].isna().all() and other["paper_mean"].notna().all()
    t5 = read_parquet(res / "tables" / "table5.parquet")
    assert t5[t5.network == "ctrnn-ncp19"]["mean"].isna().all()
    md = (res / "report.md").read_text()
    assert "`ltc-fully19-s1`: no run folder" in md   # the gaps section names the missing runs
    t2 = read_parquet(res / "tables" / "table2.parquet").set_index("network")
    assert math.isnan(t2.loc["ctrnn-ncp64", "mse_mean"]) and t2.loc["ctrnn-ncp64", "paper_mse_mean"] == 0.163


def test_report_refuses_overwrite_and_cli_errors(root):
    make_runs(root, seeds=(0,))
    r = run_cli("report", "experiment=smoke", f"root={root}", "report.n_boot=200", "--json")
    assert r.returncode == 0, r.stderr
    assert last_json(r.stdout)["runs"] == 5
    r = run_cli("report", "experiment=smoke", f"root={root}")
    assert r.returncode == 2 and "overwrite" in r.stderr
    r = run_cli("report", "experiment=smoke", f"root={root}", "--overwrite", "report.crash_test=chi2")
    assert r.returncode == 2 and "report.crash_test" in r.stderr
    assert "valid: seeds, barnard, fisher" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_table1_counts_from_wiring_match_paper(root):
    _report(root, "report.n_boot=200")
    t1 = read_parquet(root / "results" / "tables" / "table1.parquet").set_index("network")
    for net, p in paper.TABLE1.items():
        assert (t1.loc[net, "neurons"], t1.loc[net, "synapses"], t1.loc[net, "params"]) == \
               (p["neurons"], p["synapses"], p["params"]), net
    assert math.isnan(read_parquet(root / "results" / "tables" / "table2.parquet")["mse_mean"].iloc[0])


def test_provenance_is_read_from_the_runs_records_not_from_this_machine(root):
    import torch

    from synbench.io import ISA_FLAGS, provenance
    mine = provenance()
    assert set(mine["machine"]["isa"]) <= set(ISA_FLAGS) and mine["machine"]["threads"] == torch.get_num_threads()
    import subprocess
    repo = Path(__file__).resolve().parents[1]
    diff = subprocess.run(["git", "diff", "--quiet", "HEAD"], cwd=repo).returncode   # 0 clean, 1 changes, else none
    assert mine["git_dirty"] == {0: False, 1: True}.get(diff) and mine["numba"] == __import__("numba").__version__
    make_runs(root)
    other = {"synbench": "0.1.0", "git_rev": "abc1234", "git_dirty": True, "torch": "2.13.0+cpu", "numba": "0.61.0",
             "numpy": "2.2.0", "machine": {"cpu": "Other CPU", "isa": ["avx2", "avx512f", "avx512_bf16"], "cores": 2,
                                           "threads": 1}, "head_path": "bf16 autocast + channels_last on cpu"}
    for net in ("ltc-ncp19", "ctrnn-fully64"):      # two runs simulated elsewhere, the other eight record nothing
        p = root / "runs" / f"{net}-s0" / "simulate" / "episodes.parquet"
        write_parquet(_episodes(net, 0), p, other)
    _report(root, "report.n_boot=200")
    prov = read_parquet(root / "results" / "tables" / "provenance.parquet")
    row = prov[prov["CPU"] == "Other CPU"]
    assert len(row) == 1 and row.iloc[0]["runs"] == 2 and row.iloc[0]["stage"] == "simulate"
    assert row.iloc[0]["ISA"] == "avx2 avx512f avx512_bf16" and row.iloc[0]["git"] == "abc1234 (dirty)"
    assert row.iloc[0]["which"] == "LTC NCP-19 s0, CT-RNN fully-64 s0"
    rest = prov[prov["CPU"] != "Other CPU"]          # the runs that recorded nothing: one row of gaps, never this CPU
    assert len(rest) == 1 and rest.iloc[0]["runs"] == 8 and rest["CPU"].isna().all()
    md = (root / "results" / "report.md").read_text()
    assert "## Provenance" in md and "abc1234 (dirty)" in md and "Other CPU" in md


def test_a_root_without_runs_is_said_at_the_top_of_the_report(root):
    _report(root, "report.n_boot=200")
    md = (root / "results" / "report.md").read_text()
    first = md.split("## Claims")[0]
    assert f"**No runs were found** under `{root / 'runs'}`" in first
    make_runs(root)
    _report(root, "report.n_boot=200", "overwrite=true")
    assert "No runs were found" not in (root / "results" / "report.md").read_text()


def test_report_compare_sets_another_studys_verdicts_beside_and_marks_the_fragile(root, tmp_path):
    """The same runs reported twice agree everywhere; a copy of the first report with one claim's and one test's
    verdict changed makes that claim fragile and lists that test, with both studies' intervals."""
    make_runs(root)
    _report(root, "report.n_boot=200", "report.figures=false", "report.html=false")
    other = tmp_path / "other"
    for name in ("claims", "claim_tests"):
        df = read_parquet(root / "results" / "tables" / f"{name}.parquet")
        if name == "claims":
            df.loc[df.claim == "ssim", "verdict"] = "contradicted"
        else:
            df.loc[(df.claim == "ssim") & (df.b == "ctrnn-fully64"), "verdict"] = "contradicts"
        write_parquet(df, other / "tables" / f"{name}.parquet")
    out = _report(root, "report.n_boot=200", "report.figures=false", "report.html=false", "overwrite=true",
                  f"report.compare={root / 'results'}", f"paths.results={tmp_path / 'again'}")
    assert set(out["replication"].values()) == {"replicated"}
    rt = read_parquet(tmp_path / "again" / "tables" / "replication_tests.parquet")
    assert len(rt) == len(read_parquet(root / "results" / "tables" / "claim_tests.parquet"))
    assert rt.loc[rt.compared, "agree"].all() and (~rt.compared == (rt.verdict == "not tested")).all()   # stress: none here
    out = _report(root, "report.n_boot=200", "report.figures=false", "report.html=false", "overwrite=true",
                  f"report.compare={other}", f"paths.results={tmp_path / 'again'}")
    assert out["replication"]["ssim"] == "fragile" and out["replication"]["ncp-ltc"] == "replicated"
    rt = read_parquet(tmp_path / "again" / "tables" / "replication_tests.parquet")
    flip = rt[rt["compared"] & ~rt["agree"]]
    assert list(zip(flip.claim, flip.b, flip.verdict_other)) == [("ssim", "ctrnn-fully64", "contradicts")]
    assert (flip.estimate == flip.estimate_other).all()
    md = (tmp_path / "again" / "report.md").read_text()
    assert "## Replication" in md and "fragile: ssim" in md and f"{rt.compared.sum() - 1} of {rt.compared.sum()} test rows that both studies tested agree" in md
    r = run_cli("report", "experiment=smoke", f"root={root}", "--overwrite", f"report.compare={tmp_path / 'none'}")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert f"report.compare={tmp_path / 'none'}: no {tmp_path / 'none' / 'tables' / 'claims.parquet'}" in r.stderr
    r = run_cli("report", "experiment=smoke", f"root={root}", "--overwrite", f"report.compare={root / 'results'}")
    assert r.returncode == 2 and "this report's own results folder" in r.stderr
