"""The cost before the run (synbench.eta): reproduce records each job's seconds per CPU model, and the dry run
expects a job from its own record, its family's or its stage's, and a stage run n at a time at its sum over n."""
from __future__ import annotations

import json
import shutil

import pytest

from synbench import eta
from synbench.config import compose
from synbench.io import machine
from synbench.stages import reproduce


def test_family_drops_the_seed_only():
    assert eta.family("train ltc-ncp19-s3") == "train ltc-ncp19"
    assert eta.family("train ltc-ncp19-s3-summeronly") == "train ltc-ncp19-summeronly"
    assert eta.family("ingest sim-summer") == "ingest sim-summer"


def test_expected_falls_back_from_the_job_to_its_family_to_its_stage():
    times = {"train ltc-ncp19-s0": {"seconds": 100.0}, "train ltc-ncp19-s1": {"seconds": 140.0},
             "train ctrnn-fully64-s0": {"seconds": 300.0}}
    assert eta.expected("train ltc-ncp19-s1", "train", times) == (140.0, "this job")
    assert eta.expected("train ltc-ncp19-s7", "train", times) == (120.0, "its family")
    assert eta.expected("train lrc-ncp19-s0", "train", times) == (140.0, "its stage")
    assert eta.expected("simulate ltc-ncp19-s0", "simulate", times) == (None, "no record")


def test_wall_divides_a_stage_by_the_jobs_it_runs_at_once():
    assert eta.wall({"train": [100.0, 100.0, 100.0], "report": [30.0]}, {"train": 2}) == pytest.approx(180.0)
    assert eta.wall({"train": [100.0]}, {"train": 4}) == pytest.approx(100.0)      # one job: no speed-up


def test_records_are_kept_per_cpu_model(tmp_path):
    eta.record(tmp_path, [{"job": "ingest sim-summer", "status": "ran", "seconds": 3.14159},
                          {"job": "train x-s0", "status": "skipped", "seconds": 0.0}], 2)
    data = json.loads((tmp_path / eta.TIMES).read_text())
    assert data == {str(machine()["cpu"]): {"ingest sim-summer": {"seconds": 3.14, "jobs_at_once": 2}}}
    data["another CPU"] = {"ingest sim-winter": {"seconds": 1.0, "jobs_at_once": 1}}
    (tmp_path / eta.TIMES).write_text(json.dumps(data))
    assert eta.load(tmp_path) == {"ingest sim-summer": {"seconds": 3.14, "jobs_at_once": 2}}   # this CPU's only
    (tmp_path / eta.TIMES).write_text("{not json")
    assert eta.load(tmp_path) == {}


def test_the_dry_run_expects_each_job_from_the_records_of_an_earlier_run(tmp_path, capsys):
    over = ["experiment=smoke", f"root={tmp_path}", "reproduce.progress=false", "reproduce.stages=[ingest]"]
    out = reproduce.run(compose(over))
    took = {r["job"]: r["seconds"] for r in out["jobs"]}
    times = eta.load(tmp_path / "runs" / "logs")
    assert set(times) == set(took) and all(abs(times[j]["seconds"] - took[j]) < 0.01 for j in took)
    shutil.rmtree(tmp_path / "data" / "sim-winter")
    capsys.readouterr()
    dry = reproduce.run(compose(over + ["reproduce.dry_run=true"]))
    rows = {r["job"]: r for r in dry["jobs"]}
    assert rows["ingest sim-summer"]["status"] == "would skip" and rows["ingest sim-summer"]["seconds"] == 0
    assert rows["ingest sim-winter"]["seconds"] == pytest.approx(times["ingest sim-winter"]["seconds"])
    assert "expected from this job" in rows["ingest sim-winter"]["why"]
    assert dry["expected_s"] == pytest.approx(times["ingest sim-winter"]["seconds"]) and dry["unknown"] == []
    assert "expected: " in capsys.readouterr().out
