"""reproduce: the job graph, skip/rerun/resume decisions and override pass-through, with fake stages."""
from __future__ import annotations

import json
import os
import sys
import time
import types
from pathlib import Path

import pandas as pd
import pytest
from omegaconf import OmegaConf

from synbench.config import compose
from synbench.errors import UserError
from synbench.io import write_json, write_parquet
from synbench.jobs import JOB_KEYS, STAGE_ORDER, format_value, passthrough_overrides, plan, status
from synbench.stages import reproduce

TWO_NETS = "networks=[{model:ltc,wiring:ncp,size:19},{model:ctrnn,wiring:fully,size:64}]"


def _cfg(root: Path, *extra: str):
    return compose(["experiment=smoke", f"root={root}", TWO_NETS, "seeds=[0,1]", "reproduce.progress=false", *extra])


def test_plan_has_every_stage_in_order(root):
    jobs = plan(_cfg(root))
    stages = [j.stage for j in jobs]
    assert stages == sorted(stages, key=STAGE_ORDER.index)
    count = {s: stages.count(s) for s in STAGE_ORDER}
    assert count == {"ingest": 2, "augment": 2, "render": 1, "wiring": 2, "train": 4, "export": 4, "evaluate": 4,
                     "simulate": 4, "stress": 4, "trace": 0, "vista": 0, "references": 1, "saliency": 4, "ssim": 4,
                     "report": 1}
    train = [j for j in jobs if j.stage == "train"]
    assert {j.name for j in train} == {f"train {n}-s{s}" for n in ("ltc-ncp19", "ctrnn-fully64") for s in (0, 1)}
    assert "season=all" in train[0].overrides
    assert root / "data" / "sim-winter-aug" / "frames.parquet" in train[0].inputs
    only = plan(_cfg(root, "reproduce.stages=[ingest,train]"))
    assert [j.stage for j in only] == ["ingest"] * 2 + ["train"] * 4
    assert root / "data" / "sim-winter-aug" / "frames.parquet" not in only[-1].inputs   # no augment, no -aug input
    with pytest.raises(UserError, match="reproduce.stages"):
        plan(_cfg(root, "reproduce.stages=[ingest,dance]"))


@pytest.mark.parametrize("value", [None, True, 3, 0.001, "ltc", "with space", "it's", "true", "0", "a=b",
                                   [0.0, 0.2], ["summer"], {"a": 1}])
def test_format_value_round_trips_through_hydra(value):
    from hydra.core.override_parser.overrides_parser import OverridesParser
    parsed = OverridesParser.create().parse_override(f"key={format_value(value)}").value()
    assert parsed == value and type(parsed) is type(value)


def test_passthrough_recomposes_the_users_config(root):
    extra = ["train.epochs=3", "simulate.noise_levels=[0.0,0.2]", "report.crash_test=fisher", "threads=1",
             "data.name='my data'", "model=ctrnn", "seed=7"]
    cfg = compose(["experiment=smoke", f"root={root}", *extra])
    base = compose(["experiment=smoke"])
    ov = passthrough_overrides(cfg, base)
    assert not any(o.startswith(("model", "seed=")) for o in ov)   # jobs set those themselves
    again = OmegaConf.to_container(compose(["experiment=smoke", *ov]), resolve=True)
    want = OmegaConf.to_container(cfg, resolve=True)
    for k in JOB_KEYS:
        again.pop(k, None), want.pop(k, None)
    assert again == want


# ------------------------------------------------------------------------------ fake stages
CALLS: list[tuple[str, str, bool, bool]] = []
NOTES: list[str] = []      # report.notes as the report job got them


def _fake(stage: str):
    def run(cfg):
        CALLS.append((stage, str(cfg.run_name) if stage not in ("ingest", "augment") else str(cfg.season),
                      bool(cfg.overwrite), bool(cfg.resume)))
        if stage == "train" and str(cfg.model.name) == "ctrnn" and os.environ.get("FAKE_TRAIN_FAILS") == "disk":
            raise OSError(28, "No space left on device", str(cfg.paths.runs))
        if stage == "train" and str(cfg.model.name) == "ctrnn" and os.environ.get("FAKE_TRAIN_FAILS"):
            raise UserError("fake: training data broken")
        if stage == os.environ.get("FAKE_FAILS"):    # a program missing from the PATH, as subprocess says it
            raise FileNotFoundError(2, "No such file or directory", "ffmpeg")
        if stage == "report":
            NOTES[:] = list(cfg.report.notes)
        for job in plan(cfg):   # write what the matching job of the plan expects
            if job.stage == stage and job.overrides == _job_overrides(job, cfg):
                for p in job.outputs:
                    _write(p, cfg)
        return {}
    return run


def _job_overrides(job, cfg):
    if job.stage in ("ingest", "augment"):
        return (f"season={cfg.season}",)
    if job.stage == "report":
        return job.overrides      # reproduce.vista's switch, for the report's one line on an empty VISTA table
    if job.stage in ("render", "references"):
        return ()
    ov = (f"model={cfg.model.name}", f"wiring={cfg.wiring.name}", f"size={cfg.size}", f"seed={cfg.seed}")
    return ov if job.stage in ("wiring", "export") else ov + ("season=all",)


def _write(p: Path, cfg):
    conf = OmegaConf.to_container(cfg, resolve=True)
    if p.suffix == ".parquet":
        write_parquet(pd.DataFrame({"x": [1]}), p, {"config": conf})
    elif p.name == "summary.json":
        write_json({"config": conf}, p)
    elif p.suffix == ".pt":
        import torch
        p.parent.mkdir(parents=True, exist_ok=True)
        torch.save({"config": conf}, p)
    else:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("x")


@pytest.fixture
def fake_stages(monkeypatch):
    CALLS.clear()
    mods = {}
    for stage in reproduce.MODULES:
        m = types.ModuleType(f"synbench.stages.fake_{stage}")
        m.run = _fake(stage)
        monkeypatch.setitem(sys.modules, m.__name__, m)
        mods[stage] = f"fake_{stage}"
    monkeypatch.setattr(reproduce, "MODULES", mods)
    return CALLS


def _status(out: dict) -> dict[str, str]:
    return {r["job"]: r["status"] for r in out["jobs"]}


def test_reproduce_runs_skips_and_rebuilds_stale(root, fake_stages):
    out = reproduce.run(_cfg(root))
    assert set(_status(out).values()) == {"ran"} and len(fake_stages) == 37
    assert all(not ow for _, _, ow, _ in fake_stages[:-1])          # fresh outputs: no overwrite asked
    fake_stages.clear()
    out = reproduce.run(_cfg(root))
    st = _status(out)
    assert st.pop("report") == "ran" and set(st.values()) == {"skipped"}
    assert [c[0] for c in fake_stages] == ["report"]
    # a newer winter recording makes its augment, every training run and everything after it stale
    time.sleep(0.05)
    frames = root / "data" / "sim-winter" / "frames.parquet"
    os.utime(frames, (time.time() + 5, time.time() + 5))
    fake_stages.clear()
    st = _status(reproduce.run(_cfg(root)))
    assert st["ingest sim-winter"] == "skipped" and st["augment sim-summer"] == "skipped"
    assert st["augment sim-winter"] == "ran" and st["train ltc-ncp19-s1"] == "ran" and st["ssim ctrnn-fully64-s0"] == "ran"
    assert st["render roadsim"] == "skipped"
    assert all(ow for s, _, ow, _ in fake_stages if s == "train")   # stale outputs are overwritten


def test_config_change_reruns_only_what_it_shapes(root, fake_stages):
    reproduce.run(_cfg(root))
    fake_stages.clear()
    st = _status(reproduce.run(_cfg(root, "simulate.episodes=5")))
    assert st["simulate ltc-ncp19-s0"] == "ran" and st["train ltc-ncp19-s0"] == "skipped"
    assert st["evaluate ltc-ncp19-s0"] == "skipped"
    st = _status(reproduce.run(_cfg(root, "simulate.episodes=5", "train.epochs=1")))
    assert st["train ctrnn-fully64-s1"] == "ran" and st["ingest sim-summer"] == "skipped"


def test_interrupted_training_resumes(root, fake_stages):
    reproduce.run(_cfg(root))
    d = root / "runs" / "ltc-ncp19-s1"
    (d / "metrics.json").unlink()
    (d / "last.pt").write_text("x")
    cfg = _cfg(root)
    job = next(j for j in plan(cfg) if j.name == "train ltc-ncp19-s1")
    assert status(job, cfg)[0] == "resume"
    fake_stages.clear()
    reproduce.run(_cfg(root))
    assert ("train", "ltc-ncp19-s1", False, True) in fake_stages


def test_failure_is_summarised_and_raised(root, fake_stages, monkeypatch, capsys):
    monkeypatch.setenv("FAKE_TRAIN_FAILS", "1")
    with pytest.raises(UserError, match="training data broken"):
        reproduce.run(_cfg(root))
    text = capsys.readouterr().out
    assert "failed" in text and "not run" in text
    assert not any(s == "evaluate" for s, *_ in fake_stages)     # nothing runs after the failure


VISTA_ON = ("reproduce.vista.run=auto", "reproduce.vista.seasons=[summer]", "reproduce.vista.seeds=[0]")


@pytest.mark.parametrize("stage", ["trace", "vista", "export"])
def test_an_optional_job_that_fails_skips_only_what_needs_it(root, fake_stages, monkeypatch, capsys, stage):
    from synbench.sim import vista_adapter
    monkeypatch.setattr(vista_adapter, "vista_missing", lambda: None)     # VISTA "works here"
    monkeypatch.setenv("FAKE_FAILS", stage)
    out = reproduce.run(_cfg(root, *VISTA_ON))        # the study goes on: no error
    st = _status(out)
    failed = {j for j, s in st.items() if s == "failed"}
    assert failed == {j.name for j in plan(_cfg(root, *VISTA_ON)) if j.stage == stage}
    needs = {"trace": {"vista ltc-ncp19-s0", "vista ctrnn-fully64-s0", "vista references"}}.get(stage, set())
    assert {j for j, s in st.items() if s == "not run"} == needs          # the jobs that read its outputs
    assert all(s == "ran" for j, s in st.items() if j not in failed | needs) and st["report"] == "ran"
    job, why = next((r["job"], r["why"]) for r in out["jobs"] if r["status"] == "failed")
    log = root / "runs" / "logs" / f"{job.replace(' ', '-')}.log"
    assert why.startswith("FileNotFoundError: [Errno 2] No such file or directory: 'ffmpeg'") and str(log) in why
    assert "Traceback" in log.read_text()                                 # the traceback is in the log ...
    text = capsys.readouterr()
    assert "Traceback" not in text.out + text.err                          # ... never on the console
    assert len(NOTES) == len(failed) and all(" failed: FileNotFoundError" in n for n in NOTES)
    assert out["failed_optional"] == NOTES


def test_a_required_job_that_meets_a_full_disk_is_one_line(root, fake_stages, monkeypatch, capsys):
    monkeypatch.setenv("FAKE_TRAIN_FAILS", "disk")
    with pytest.raises(UserError, match=r"train ctrnn-fully64-s0 failed: OSError: \[Errno 28\] No space left on "
                                        r"device: .* \(traceback: .*train-ctrnn-fully64-s0.log\)"):
        reproduce.run(_cfg(root))
    assert "Traceback" not in capsys.readouterr().err
    assert "Traceback" in (root / "runs" / "logs" / "train-ctrnn-fully64-s0.log").read_text()


@pytest.mark.parametrize("mode", ["auto", "true"])
def test_where_vista_cannot_run_auto_skips_the_step_at_the_start_and_true_refuses(root, fake_stages, monkeypatch,
                                                                                   capsys, mode):
    from synbench.sim import vista_adapter
    monkeypatch.setattr(vista_adapter, "vista_missing", lambda: "ffmpeg is not on the PATH (test)")
    cfg = _cfg(root, *VISTA_ON, f"reproduce.vista.run={mode}")
    if mode == "true":                 # refused before any job runs
        with pytest.raises(UserError, match=r"reproduce.vista.run=true but VISTA cannot run here: ffmpeg is not"):
            reproduce.run(cfg)
        assert not fake_stages
        return
    out = reproduce.run(cfg)
    assert "the VISTA step is skipped: ffmpeg is not on the PATH (test)" in capsys.readouterr().err
    rows = {r["job"]: r for r in out["jobs"]}
    step = [j for j in rows if j.split()[0] in ("trace", "vista")]
    assert len(step) == 4 and all(rows[j]["status"] == "skipped" for j in step)
    assert all(rows[j]["why"] == "VISTA cannot run here: ffmpeg is not on the PATH (test)" for j in step)
    assert not any(s in ("trace", "vista", "vista-references") for s, *_ in fake_stages)
    assert rows["report"]["status"] == "ran" and NOTES == [
        "the cross-simulator step (trace, vista): VISTA cannot run here: ffmpeg is not on the PATH (test)"]
    dry = reproduce.run(_cfg(root, *VISTA_ON, "reproduce.dry_run=true"))
    assert {r["status"] for r in dry["jobs"] if r["job"] in step} == {"would skip"}


def test_dry_run_runs_nothing(root, fake_stages):
    out = reproduce.run(_cfg(root, "reproduce.dry_run=true"))
    assert out["dry_run"] and out["would_run"] == 37 and not fake_stages


def test_dvc_job_applies_params_file(root, fake_stages, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    assert reproduce.dvc_job(["params", "experiment=smoke", "train.epochs=5", f"root={root}"]) == 0
    params = OmegaConf.load(tmp_path / "params.yaml")
    assert params.train.epochs == 5 and params.experiment_name == "smoke"
    seen = {}
    monkeypatch.setitem(sys.modules["synbench.stages.fake_train"].__dict__, "run", lambda cfg: seen.update(cfg=cfg))
    assert reproduce.dvc_job(["train", "--params", "params.yaml", "model=ctrnn", "wiring=fully", "size=64", "seed=1"]) == 0
    cfg = seen["cfg"]
    assert (cfg.train.epochs, cfg.model.name, cfg.size, cfg.seed, cfg.overwrite) == (5, "ctrnn", 64, 1, True)
    assert cfg.roadsim.camera.height == compose(["experiment=smoke"]).roadsim.camera.height   # the preset's scale
    with pytest.raises(UserError, match="STAGE one of"):
        reproduce.dvc_job(["dance"])


def test_the_season_holdout_adds_one_season_trainings_and_their_stress_in_the_other(root):
    jobs = plan(_cfg(root, "reproduce.holdout=summer"))
    held = [j for j in jobs if j.name.endswith("-summeronly")]
    assert sorted(j.name for j in held) == sorted(f"{s} {n}-s{k}-summeronly" for s in ("train", "stress")
                                                  for n in ("ltc-ncp19", "ctrnn-fully64") for k in (0, 1))
    train = next(j for j in held if j.stage == "train")
    assert "season=summer" in train.overrides and f"run_name={train.name.split()[1]}" in train.overrides
    assert {p.parent.name for p in train.inputs} == {"sim-summer", "sim-summer-aug"}       # winter never seen
    stress = next(j for j in held if j.stage == "stress")
    assert "stress.seasons=[winter]" in stress.overrides and stress.inputs[0].name == "checkpoint.pt"
    assert stress.inputs[0].parent.name == stress.name.split()[1]
    assert len(plan(_cfg(root))) == len(jobs) - len(held)            # reproduce.holdout=null: none of them
    with pytest.raises(UserError, match="reproduce.holdout"):
        from synbench.config import validate
        validate(_cfg(root, "reproduce.holdout=spring"))
