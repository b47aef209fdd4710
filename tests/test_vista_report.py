"""The report's roadsim-beside-VISTA table: counts, Wilson intervals and crashes per km from hand-made episodes."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from synbench.metrics.stats import wilson_interval
from synbench.report import tables as T
from synbench.report.collect import RunData


def _eps(crashed, distance, noise=0.0, season="summer", **flags):
    return pd.DataFrame({"season": season, "noise": noise, "crashed": crashed, "distance_m": distance, **flags})


def test_cross_sim_table_pools_the_same_seeds_and_leaves_cut_short_episodes_out():
    a = RunData("ltc-ncp19", 0, Path("a"), episodes=pd.concat([_eps([True, False], [100.0, 400.0]),
                                                               _eps([False], [50.0], season="winter")]),
                vista_episodes=_eps([True, False, False], [200.0, 300.0, 10.0], crashed_vista=[True, True, False],
                                    cut_short=[False, False, True]))
    b = RunData("ltc-ncp19", 1, Path("b"), episodes=_eps([False, False], [250.0, 250.0]),
                vista_episodes=_eps([False], [500.0], crashed_vista=[False], cut_short=[False]))
    c = RunData("ltc-ncp19", 2, Path("c"), episodes=_eps([True, True], [10.0, 10.0]))   # never drove in VISTA
    num, disp = T.table_cross_sim({"ltc-ncp19": [a, b, c], "ctrnn-ncp19": [RunData("ctrnn-ncp19", 0, Path("c"))]})
    assert len(num) == 1                       # the network without a VISTA run has no row
    r = num.iloc[0]
    # roadsim, summer only (the traces' season), seeds 0 and 1 (seed 2 has no VISTA run): 1 crash in 4 episodes, 1.0 km
    assert (r.roadsim_crashes, r.roadsim_episodes, r.seeds) == (1, 4, 2) and r.roadsim_per_km == pytest.approx(1.0)
    assert disp.iloc[0]["roadsim km/episode"] == "0.25" and disp.iloc[0]["VISTA km/episode"] == "0.33"
    # VISTA: the cut-short episode is left out (3 episodes, 1.0 km) and counted apart
    assert (r.vista_crashes, r.vista_episodes, r.vista_cut_short) == (1, 3, 1)
    assert r.vista_per_km == pytest.approx(1.0) and r.vista_rule_crashes == 2 and r.vista_rule_per_km == pytest.approx(2.0)
    assert (r.vista_wilson_lo, r.vista_wilson_hi) == pytest.approx(wilson_interval(1, 3))
    assert disp.iloc[0]["VISTA crash likelihood"].startswith("0.33 (1/3)")
    assert disp.iloc[0]["VISTA cut short"] == "1"
    # older outputs have no offset_rms_m: a gap, never a number from part of the episodes
    assert disp.iloc[0]["VISTA lane offset rms, m"] == "—" and np.isnan(r.roadsim_offset_rms)


def test_cross_sim_lane_offset_is_the_mean_episode_rms_of_the_episodes_counted():
    a = RunData("ltc-ncp19", 0, Path("a"), episodes=_eps([False, False], [100.0, 100.0], offset_rms_m=[0.1, 0.3]),
                vista_episodes=_eps([False, False], [50.0, 50.0], offset_rms_m=[0.2, 0.9], crashed_vista=[False] * 2,
                                    cut_short=[False, True]))
    num, disp = T.table_cross_sim({"ltc-ncp19": [a]})
    r = num.iloc[0]
    assert r.roadsim_offset_rms == pytest.approx(0.2) and r.vista_offset_rms == pytest.approx(0.2)   # cut short: out
    assert disp.iloc[0]["roadsim lane offset rms, m"] == "0.200"


def test_cross_sim_table_is_empty_without_vista_runs():
    num, disp = T.table_cross_sim({"ltc-ncp19": [RunData("ltc-ncp19", 0, Path("a"), episodes=_eps([True], [1.0]))]})
    assert num.empty and disp.empty
    assert np.isnan(T._crash_cells([], 0.0, None)["rate"])


def test_report_shows_the_table_or_says_there_is_no_vista_run(root):
    from synbench.io import read_parquet, write_parquet
    from test_report import N_EP, _report, make_runs
    make_runs(root)
    fast = ("report.n_boot=100", "report.html=false", "report.figures=false", "report.screenshot=false")
    _report(root, *fast)
    assert "No VISTA runs were found" in (root / "results" / "report.md").read_text()
    # ltc-ncp19, seed 0, in VISTA: 1 crash by synbench's rule, 2 by VISTA's, in 4 episodes of 250 m
    write_parquet(_eps([True, False, False, False], [250.0] * 4, crashed_vista=[True, True, False, False],
                       cut_short=[False] * 4), root / "runs" / "ltc-ncp19-s0" / "simulate-vista" / "episodes.parquet")
    _report(root, *fast, "overwrite=true")
    md = (root / "results" / "report.md").read_text()
    assert "roadsim beside VISTA" in md and "No VISTA runs were found" not in md
    num = read_parquet(root / "results" / "tables" / "cross_sim.parquet")
    assert num["network"].tolist() == ["ltc-ncp19"]
    r = num.iloc[0]
    assert (r.vista_crashes, r.vista_episodes, r.vista_rule_crashes) == (1, 4, 2) and r.vista_per_km == 1.0
    assert (r.roadsim_crashes, r.roadsim_episodes) == (0, N_EP)      # summer, noise 0, seed 0 (the VISTA run's): no crash
    # the reference drivers' files (references stage at sim=roadsim and sim=vista) become rows of the same table
    runs = root / "runs"
    write_parquet(_eps([False, True, False], [300.0] * 3), runs / "references" / "zero-s0" / "simulate" / "episodes.parquet")
    write_parquet(_eps([True, True], [40.0, 60.0], crashed_vista=[True, False], cut_short=[False, False]),
                  runs / "references-vista" / "zero-s0" / "simulate-vista" / "episodes.parquet")
    write_parquet(_eps([False], [200.0], crashed_vista=[False], cut_short=[False]),      # VISTA only: no roadsim side
                  runs / "references-vista" / "expert-s0" / "simulate-vista" / "episodes.parquet")
    _report(root, *fast, "overwrite=true")
    num = read_parquet(root / "results" / "tables" / "cross_sim.parquet").set_index("network")
    assert num.index.tolist() == ["ltc-ncp19", "reference-expert", "reference-zero"]
    z, x = num.loc["reference-zero"], num.loc["reference-expert"]
    assert (z.roadsim_crashes, z.roadsim_episodes, z.vista_crashes, z.vista_episodes, z.vista_rule_crashes) == (1, 3, 2, 2, 1)
    assert z.vista_per_km == pytest.approx(20.0) and z.roadsim_per_km == pytest.approx(1 / 0.9)
    assert (x.vista_crashes, x.vista_episodes, x.roadsim_episodes) == (0, 1, 0)
    md = (root / "results" / "report.md").read_text()
    table = md[md.index("## roadsim beside VISTA"):md.index("## Table IV")]
    assert "zero command (reference)" in table and "expert (reference)" in table
