"""reproduce.jobs: training runs side by side, each in a spawned process, give the numbers the same runs
give one after another; a failing job stops the ones not yet started and its one-line error reaches the user."""
from __future__ import annotations

import shutil

import numba
import pandas as pd
import pytest
import torch

from synbench.config import compose
from synbench.errors import UserError
from synbench.seeding import set_threads
from synbench.stages import reproduce

NETS = "networks=[{model:ltc,wiring:ncp,size:19},{model:ctrnn,wiring:fully,size:64}]"
RUNS = ("ltc-ncp19-s0", "ctrnn-fully64-s0")


def _overrides(root, *extra):
    return ["experiment=smoke", f"root={root}", NETS, "seeds=[0]", "reproduce.progress=false", *extra]


def test_jobs_of_reads_auto_and_counts():
    cfg = compose(["experiment=smoke", "threads=3", "reproduce.jobs=auto"])
    assert reproduce.jobs_of(cfg) == 3
    for bad in ("0", "two", "-1"):
        with pytest.raises(UserError, match="reproduce.jobs"):
            reproduce.jobs_of(compose(["experiment=smoke", f"reproduce.jobs={bad}"]))


@pytest.mark.slow
def test_parallel_training_gives_the_numbers_of_sequential_training(tmp_path):
    seq, par = tmp_path / "seq", tmp_path / "par"
    # one after another in this process with one thread, then two at a time (one thread each)
    # (torch's and numba's thread counts are part of a run: with torch's alone at 1 the losses differ at 1e-7)
    threads = torch.get_num_threads(), numba.get_num_threads()
    set_threads(1)
    try:
        reproduce.run(compose(_overrides(seq, "reproduce.stages=[ingest,train]", "reproduce.jobs=1")))
    finally:
        torch.set_num_threads(threads[0])
        numba.set_num_threads(threads[1])
    shutil.copytree(seq / "data", par / "data")          # the same recordings (copy2 keeps their times)
    out = reproduce.run(compose(_overrides(par, "reproduce.stages=[ingest,train]", "reproduce.jobs=2", "threads=2")))
    status = {r["job"]: r["status"] for r in out["jobs"]}
    assert status == {"ingest sim-summer": "skipped", "ingest sim-winter": "skipped",
                      **{f"train {n}": "ran" for n in RUNS}}
    for name in RUNS:
        a = pd.read_parquet(seq / "runs" / name / "history.parquet")
        b = pd.read_parquet(par / "runs" / name / "history.parquet")
        cols = ["epoch", "train_loss", "val_loss", "val_wmse", "lr", "steps"]
        pd.testing.assert_frame_equal(a[cols], b[cols], check_exact=True)
        assert "epoch 2/2" in (par / "runs" / "logs" / f"train-{name}.log").read_text()
    again = reproduce.run(compose(_overrides(par, "reproduce.stages=[ingest,train]", "reproduce.jobs=2", "threads=2")))
    assert {r["status"] for r in again["jobs"]} == {"skipped"}      # finished runs: no process is started


def test_a_failing_parallel_job_stops_the_rest_with_its_error(tmp_path, capsys):
    # no recordings: every training job fails at once with the stage's own one-line error
    cfg = compose(_overrides(tmp_path, "seeds=[0,1]", "reproduce.stages=[train,evaluate]", "reproduce.jobs=2",
                             "threads=2"))
    with pytest.raises(UserError, match="frames.parquet"):
        reproduce.run(cfg)
    text = capsys.readouterr()
    status = [line for line in text.out.splitlines() if "train " in line or "evaluate " in line]
    assert sum("failed" in line for line in status) >= 1 and sum("not run" in line for line in status) >= 4
    assert "failed: " in text.err and "frames.parquet" in text.err and "(log " in text.err   # one line, its log
    assert "Traceback" not in text.err
    assert not (tmp_path / "runs" / "ltc-ncp19-s0" / "metrics.json").exists()


def test_failing_parallel_jobs_of_an_optional_stage_are_noted_and_the_others_still_run(tmp_path, monkeypatch):
    # VISTA "works here" (the workers never get that far): no checkpoints, so each of the four VISTA jobs fails in
    # its worker; an optional stage's failure stops nothing (as one after another), each is a note for the report
    from synbench.sim import vista_adapter
    monkeypatch.setattr(vista_adapter, "vista_missing", lambda: None)
    cfg = compose(_overrides(tmp_path, "seeds=[0,1]", "reproduce.stages=[vista]", "reproduce.vista.run=auto",
                             "reproduce.vista.seasons=[summer]", "reproduce.vista.seeds=[0,1]", "reproduce.jobs=2",
                             "threads=2"))
    out = reproduce.run(cfg)
    rows = {r["job"]: r for r in out["jobs"]}
    vista = [n for n in rows if n.startswith("vista ") and n != "vista references"]
    assert len(vista) == 4 and all(rows[n]["status"] == "failed" and "(log " in rows[n]["why"] for n in vista)
    assert set(out["failed_optional"]) >= {f"{n} failed: {rows[n]['why']}" for n in vista}    # and the references
