"""End to end: `synbench reproduce experiment=smoke` from nothing to results/report.md, then a rerun
that skips every finished job. It runs as on a fresh machine without ffmpeg (hidden from the PATH) and with the
VISTA step on as the default preset has it (reproduce.vista.run=auto): the study must skip that step, say why
at the start and in the report, and write everything else."""
from __future__ import annotations

import re
import shutil

import pytest

from conftest import last_json, path_without, run_cli
from synbench.io import read_parquet
from synbench.report.browser import find_chromium


HIDDEN = ("ffmpeg", "ffprobe")
VISTA_ON = ("reproduce.vista.run=auto", "reproduce.vista.seeds=[0]", "reproduce.vista.seasons=[summer]")


@pytest.mark.slow
def test_reproduce_smoke_end_to_end(root, tmp_path_factory, monkeypatch):
    monkeypatch.setenv("PATH", path_without(HIDDEN, tmp_path_factory.mktemp("bin") / "bin"))
    assert shutil.which("ffmpeg") is None and shutil.which("sh") is not None     # only ffmpeg is hidden
    r = run_cli("reproduce", "experiment=smoke", f"root={root}", "threads=1", *VISTA_ON, "--json", timeout=3600,
                fresh=True)   # a new interpreter, as a user runs it
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    why = "ffmpeg is not on the PATH"
    assert f"the VISTA step is skipped: {why}" in r.stderr and "Traceback" not in r.stderr
    out = last_json(r.stdout)
    step = {j["job"]: j for j in out["jobs"] if j["job"].split()[0] in ("trace", "vista")}
    assert sorted(step) == ["trace sim-summer-vista", "vista ctrnn-fully64-s0", "vista ctrnn-ncp19-s0",
                            "vista ctrnn-ncp64-s0", "vista ltc-fully19-s0", "vista ltc-ncp19-s0", "vista references"]
    assert all(j["status"] == "skipped" and why in j["why"] for j in step.values())
    assert out["skipped"] == len(step) and all(j["status"] == "ran" for j in out["jobs"] if j["job"] not in step)
    assert not (root / "data" / "sim-summer-vista").exists()
    res = root / "results"
    md = (res / "report.md").read_text()
    assert "## Missing from this run" in md and f"VISTA cannot run here: {why}" in md
    assert f"No VISTA runs were found (runs/<run>/simulate-vista/): VISTA cannot run here ({why}" in md
    for heading in ("Claims", "Table I", "Table II", "Table III", "Table IV", "Table V", "SSIM", "Figures"):
        assert heading in md, heading
    assert (res / "report.html").is_file() and (res / "figures" / "training.png").is_file()
    assert (res / "report.png").is_file() == (find_chromium() is not None)   # the first screen, with Chromium
    for run in (root / "runs").glob("*-s0"):                                 # DVC's views beside the Parquet
        for f in ("dvc_metrics.json", "history.csv", "conditions.json", "crash.csv", "saliency/ssim.json"):
            assert (run / f).is_file(), (run.name, f)
    t3 = read_parquet(res / "tables" / "table3.parquet")
    refs = t3["network"].str.startswith("reference-")
    assert (t3.loc[~refs, "episodes"] > 0).all()          # every network drove every condition
    assert set(t3.loc[refs & (t3["episodes"] > 0), "noise"]) == {0.0}   # the references: noise-free, all three
    assert set(t3.loc[refs, "network"]) == {"reference-expert", "reference-feedforward", "reference-zero"}
    assert (res / "figures" / "pred_vs_true.png").is_file()
    t1 = read_parquet(res / "tables" / "table1.parquet")
    assert (t1["source"] == "checkpoint").all() and (t1["params"] == t1["paper_params"]).all()
    # the stress stage drove every network up the smoke ladders (noise 0.3, 0.8; contrast) and one unseen look
    bp = read_parquet(res / "tables" / "breaking_points.parquet")
    assert set(bp["family"]) == {"noise", "contrast"} and set(bp["network"]) == set(t1["network"])
    looks = read_parquet(res / "tables" / "looks.parquet")
    assert set(looks["world"]) == {"summer", "fog"} and (looks["episodes"] == 2).all()
    assert "## Where each network breaks" in md and (res / "figures" / "stress_curves.png").is_file()
    tests = read_parquet(res / "tables" / "claim_tests.parquet")
    stress = tests[tests["family"] != ""]
    assert set(stress["metric"]) == {"breaking", "survival", "mce", "similarity"} and "no stress runs" not in " ".join(stress["note"])
    claims = read_parquet(res / "tables" / "claims.parquet")
    assert set(claims["verdict"]) <= {"supported", "contradicted", "mixed", "cannot tell"} and len(claims) == 10
    # every network's exported policy.onnx drives the smoke roads through onnxruntime with its checkpoint's crashes
    runs = sorted(d for d in (root / "runs").glob("*-s0") if (d / "checkpoint.pt").is_file())
    assert len(runs) == 5 and all((d / "policy.onnx").is_file() for d in runs)
    for d in runs:
        model, wiring, size = re.fullmatch(r"(\w+)-(ncp|fully|random)(\d+)-s0", d.name).groups()
        r = run_cli("simulate", "experiment=smoke", f"root={root}", "threads=1", f"model={model}", f"wiring={wiring}",
                    f"size={size}", f"checkpoint={d / 'policy.onnx'}", "simulate.figures=false", timeout=600)
        assert r.returncode == 0, (d.name, r.stderr[-2000:])
        key = ["season", "noise", "episode"]
        a = read_parquet(d / "simulate" / "episodes.parquet").sort_values(key).reset_index(drop=True)
        b = read_parquet(d / "simulate-onnx" / "episodes.parquet").sort_values(key).reset_index(drop=True)
        assert a[key + ["crashed"]].equals(b[key + ["crashed"]]), d.name
    # a second run finds every output complete and valid: only the report is rebuilt
    r = run_cli("reproduce", "experiment=smoke", f"root={root}", "threads=1", *VISTA_ON, "--json", timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    again = {j["job"]: j["status"] for j in last_json(r.stdout)["jobs"]}
    assert again.pop("report") == "ran" and set(again.values()) == {"skipped"}
