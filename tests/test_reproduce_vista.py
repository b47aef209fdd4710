"""reproduce's cross-simulator step (reproduce.vista): the trace and vista jobs it plans with the step on and
off (no VISTA needed), and one real run of it on a tiny preset against VISTA itself (skipped with the
reason where VISTA or ffmpeg cannot be had; under CI=true that fails instead, as in test_vista_real.py)."""
from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
import yaml

from synbench.config import compose
from synbench.errors import UserError
from synbench.jobs import _net, plan, status
from synbench.stages import reproduce

REPO = Path(__file__).resolve().parents[1]
TWO_NETS = "networks=[{model:ltc,wiring:ncp,size:19},{model:ctrnn,wiring:fully,size:64}]"
ON = ["reproduce.vista.run=auto", "reproduce.vista.seasons=[summer]"]


def _cfg(root: Path, *extra: str, exp: str = "smoke"):
    return compose([f"experiment={exp}", f"root={root}", TWO_NETS, "seeds=[0,1]", "reproduce.progress=false", *extra])


def _jobs(cfg, stage):
    return [j for j in plan(cfg) if j.stage == stage]


def test_smoke_plans_no_vista_step_and_default_plans_one_per_network_and_seed(root):
    assert not _jobs(_cfg(root), "trace") and not _jobs(_cfg(root), "vista")        # smoke: off
    default = compose(["experiment=default", f"root={root}"])
    assert [j.name for j in _jobs(default, "trace")] == ["trace sim-summer-vista"]
    vista = _jobs(default, "vista")
    assert [j.name for j in vista] == [f"vista {n}-s{s}" for n in
                                       ("ltc-ncp19", "ltc-fully19", "ctrnn-ncp19", "ctrnn-ncp64", "ctrnn-fully64")
                                       for s in range(5)]          # every trained instance
    (refs,) = _jobs(default, "vista-references")      # the reference drivers at the same seeds, traces and settings
    assert refs.name == "vista references" and "seeds=[0,1,2,3,4]" in refs.overrides
    assert set(vista[0].overrides) - set(_net({"model": "ltc", "wiring": "ncp", "size": 19}, 0)) < set(refs.overrides)
    assert refs.outputs[0] == root / "runs" / "references-vista" / "expert-s0" / "simulate-vista" / "episodes.parquet"
    assert len(refs.outputs) == 2 * 3 * 5 and refs.inputs == (root / "data" / "sim-summer-vista" / "export.json",)
    stages = [j.stage for j in plan(default)]
    assert stages.index("trace") > max(i for i, s in enumerate(stages) if s == "train")   # after every checkpoint
    assert stages.index("report") > max(i for i, s in enumerate(stages) if s == "vista")


def test_vista_jobs_drive_the_exported_val_traces_with_reproduce_vistas_settings(root):
    cfg = _cfg(root, *ON, "reproduce.vista.seeds=[1]", "reproduce.vista.episodes=3", "reproduce.vista.seconds=6",
               "reproduce.vista.noise_levels=[0.0,0.2]")
    (tr,) = _jobs(cfg, "trace")
    assert tr.overrides == ("season=summer", "data.trace.split=val")
    assert tr.outputs == (root / "data" / "sim-summer-vista" / "export.json",)
    assert tr.inputs == (root / "data" / "sim-summer" / "frames.parquet",)
    vista = _jobs(cfg, "vista")
    assert [j.name for j in vista] == ["vista ltc-ncp19-s1", "vista ctrnn-fully64-s1"]
    job = vista[0]
    assert job.outputs[0] == root / "runs" / "ltc-ncp19-s1" / "simulate-vista" / "episodes.parquet"
    assert set(job.inputs) == {root / "runs" / "ltc-ncp19-s1" / "checkpoint.pt", tr.outputs[0]}
    c = compose(["experiment=smoke", f"root={root}", *job.overrides])   # what the job runs with
    assert c.sim.name == "vista" and [str(p) for p in c.sim.traces] == [str(root / "data" / "sim-summer-vista")]
    assert (c.simulate.episodes, c.simulate.seconds, list(c.simulate.noise_levels), c.seed) == (3, 6.0, [0.0, 0.2], 1)
    assert c.sim.season == "summer" and c.simulate.steps is None
    # roadsim's own simulate jobs are untouched by the step
    assert all("sim=vista" not in j.overrides for j in _jobs(cfg, "simulate"))


@pytest.mark.parametrize("off", [["reproduce.vista.run=false", "reproduce.vista.seasons=[summer]"],
                                 ["reproduce.vista.run=true", "reproduce.vista.seasons=[]"],
                                 ["reproduce.vista.run=auto", "reproduce.vista.seasons=[summer]",
                                  "reproduce.vista.seeds=[]"]])
def test_the_step_is_off_with_run_false_or_an_empty_list(root, off):
    cfg = _cfg(root, *off)
    assert not _jobs(cfg, "trace") and not _jobs(cfg, "vista")
    (rep,) = _jobs(cfg, "report")
    assert any(o.startswith("reproduce.vista.run=") for o in rep.overrides)


@pytest.mark.parametrize("bad, match", [(["reproduce.vista.run=maybe"], "reproduce.vista.run"),
                                        (["reproduce.vista.seeds=[7]"], "seed 7 is not among"),
                                        (["reproduce.vista.seasons=[summer,winter]"], "one of summer"),
                                        (["reproduce.vista.seasons=[autumn]"], "one of summer")])
def test_bad_vista_settings_are_one_line_errors(root, bad, match):
    with pytest.raises(UserError, match=match):
        plan(_cfg(root, *ON, *bad))


def test_dvc_yaml_drops_the_step_with_empty_lists():
    st = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    assert st["trace"]["matrix"] == {"season": "${reproduce.vista.seasons}"}
    assert st["vista"]["matrix"] == {"net": "${networks}", "seed": "${reproduce.vista.seeds}",
                                     "season": "${reproduce.vista.seasons}"}
    smoke = compose(["experiment=smoke"])   # smoke's dvc matrices are empty, as its plan has no such job
    assert list(smoke.reproduce.vista.seasons) == [] and not _jobs(smoke, "vista")


def test_report_says_why_the_vista_table_is_empty(root):
    from synbench.stages.report import _no_vista_why
    from synbench.sim.vista_adapter import vista_missing

    assert "run=false" in _no_vista_why(_cfg(root))
    why = _no_vista_why(_cfg(root, *ON))
    assert (vista_missing() or "has not run") in why


# ------------------------------------------------------------------------------ for real
TINY = ["roadsim.dataset.train_episodes=2", "roadsim.dataset.val_episodes=1", "roadsim.dataset.frames=80",
        "networks=[{model:ctrnn,wiring:ncp,size:19}]", "seeds=[0]", "threads=1", "device=cpu",
        "train.epochs=1", "train.max_steps_per_epoch=2", "train.batch_size=4", "train.seq_len=8",
        "train.val_batch=8", "train.progress=false", "reproduce.progress=false",
        "reproduce.stages=[ingest,train,trace,vista]", "reproduce.vista.run=true",
        "reproduce.vista.seasons=[summer]", "reproduce.vista.episodes=2", "reproduce.vista.seconds=3"]


def test_reproduce_runs_the_vista_step_for_real_then_skips_it(root):
    from tests.test_vista_real import _vista

    _vista()    # skip (fail under CI) with the reason where VISTA or ffmpeg is missing
    from synbench.io import read_parquet

    cfg = compose(["experiment=smoke", f"root={root}", *TINY])
    out = reproduce.run(cfg)
    got = {r["job"]: r["status"] for r in out["jobs"]}
    assert got["trace sim-summer-vista"] == "ran" and got["vista ctrnn-ncp19-s0"] == "ran", out["jobs"]
    traces = sorted((root / "data" / "sim-summer-vista").glob("episode_*"))
    assert [p.name for p in traces] == ["episode_0002"]       # the val episode only (train: 0 and 1)
    eps = read_parquet(root / "runs" / "ctrnn-ncp19-s0" / "simulate-vista" / "episodes.parquet")
    assert len(eps) == 2 and set(eps["noise"]) == {0.0} and set(eps["season"].astype(str)) == {"summer"}
    # the reference drivers drove the same traces from the same start frames and spawns as the network
    assert got["vista references"] == "ran", out["jobs"]
    net = read_parquet(root / "runs" / "ctrnn-ncp19-s0" / "simulate-vista" / "steps.parquet")
    first = lambda s: s[s["noise"] == 0.0].groupby("episode").first()[["t", "x", "y", "yaw", "lateral_offset"]]
    for kind in ("expert", "feedforward", "zero"):
        d = root / "runs" / "references-vista" / f"{kind}-s0" / "simulate-vista"
        reps = read_parquet(d / "episodes.parquet")
        assert len(reps) == 2 and {"crashed_vista", "cut_short"} <= set(reps)
        pd.testing.assert_frame_equal(first(read_parquet(d / "steps.parquet")), first(net))
    again = reproduce.run(cfg)       # the stored config equals the job's: nothing reruns
    assert {r["status"] for r in again["jobs"]} == {"skipped"}, again["jobs"]
    job = [j for j in plan(cfg) if j.stage == "vista"][0]
    assert status(job, reproduce.Composer("smoke", reproduce.passthrough_overrides(
        cfg, compose(["experiment=smoke"])))(job))[0] == "skip"
    # another margin re-exports the traces (and so re-drives VISTA); the recording and training stay valid
    wider = compose(["experiment=smoke", f"root={root}", *TINY, "data.trace.margin.lateral_m=2.0"])
    compose_job = reproduce.Composer("smoke", reproduce.passthrough_overrides(wider, compose(["experiment=smoke"])))
    st = {j.stage: status(j, compose_job(j)) for j in plan(wider) if j.stage in ("ingest", "train", "trace")}
    assert st["trace"] == ("rerun", "config changed (data)") and st["ingest"][0] == st["train"][0] == "skip", st


def test_dvc_jobs_of_the_step_run_as_reproduce_plans_them(root, monkeypatch, tmp_path):
    import types

    seen = {}
    for stage in ("trace", "vista", "vista-references"):
        m = types.ModuleType(f"synbench.stages.fake_{stage}")
        m.run = lambda cfg, s=stage: seen.__setitem__(s, cfg)
        monkeypatch.setitem(__import__("sys").modules, m.__name__, m)
    monkeypatch.setattr(reproduce, "MODULES", {**reproduce.MODULES, "trace": "fake_trace", "vista": "fake_vista",
                                               "vista-references": "fake_vista-references"})
    monkeypatch.chdir(tmp_path)
    reproduce.dvc_job(["params", "experiment=smoke", f"root={root}", *ON, "reproduce.vista.episodes=3"])
    assert reproduce.dvc_job(["trace", "--params", "params.yaml"]) == 0
    assert (seen["trace"].season, seen["trace"].data.trace.split) == ("summer", "val")
    assert reproduce.dvc_job(["vista", "--params", "params.yaml", "model=ltc", "wiring=ncp", "size=19", "seed=0"]) == 0
    c = seen["vista"]
    (job,) = [j for j in plan(compose(["experiment=smoke", f"root={root}", *ON, "reproduce.vista.episodes=3",
                                       "networks=[{model:ltc,wiring:ncp,size:19}]", "seeds=[0]"])) if j.stage == "vista"]
    want = compose(["experiment=smoke", f"root={root}", *job.overrides])
    assert (c.sim.name, list(c.sim.traces), c.simulate.episodes, c.overwrite) == \
        ("vista", list(want.sim.traces), 3, True)
    assert reproduce.dvc_job(["vista-references", "--params", "params.yaml"]) == 0
    r = seen["vista-references"]
    assert (r.sim.name, list(r.sim.traces), list(r.seeds), r.simulate.episodes) == ("vista", list(want.sim.traces), [0], 3)
    reproduce.dvc_job(["params", "experiment=smoke", f"root={root}"])     # smoke as it is: the step is off
    with pytest.raises(UserError, match="reproduce.vista is off"):
        reproduce.dvc_job(["vista", "--params", "params.yaml", "model=ltc", "wiring=ncp", "size=19", "seed=0"])


@pytest.mark.parametrize("mode", ["auto", "true"])
def test_without_vista_auto_skips_with_the_reason_and_true_refuses(root, monkeypatch, mode):
    from synbench.sim import vista_adapter
    from synbench.stages import vista as vista_stage

    monkeypatch.setattr(vista_adapter, "vista_missing", lambda: "no module named 'vista' (test)")
    cfg = _cfg(root, f"reproduce.vista.run={mode}", "reproduce.vista.seasons=[summer]")
    job = _jobs(cfg, "vista")[0]
    c = compose(["experiment=smoke", f"root={root}", *job.overrides])
    if mode == "true":
        with pytest.raises(UserError, match="reproduce.vista.run=true but VISTA cannot run: no module"):
            vista_stage.run(c)
    else:
        assert vista_stage.run(c) == {"skipped": True, "reason": "no module named 'vista' (test)", "sim": "vista"}
        assert not (root / "runs" / job.name.split()[1] / "simulate-vista").exists()
    from synbench.stages import references
    (rj,) = _jobs(cfg, "vista-references")      # the reference drivers in VISTA: the same rule
    rc = compose(["experiment=smoke", f"root={root}", *rj.overrides])
    if mode == "true":
        with pytest.raises(UserError, match="reproduce.vista.run=true but VISTA cannot run: no module"):
            references.run(rc)
    else:
        assert references.run(rc)["skipped"] is True and not (root / "runs" / "references-vista").exists()
    assert "no module named 'vista' (test)" in __import__("synbench.stages.report", fromlist=["x"])._no_vista_why(cfg)


def test_the_same_traces_named_from_another_working_directory_are_the_same_config():
    """`synbench reproduce root=/abs/study` after `cd /abs/study && synbench reproduce`: the stored sim.traces
    (./data/...) and the job's (/abs/study/data/...) are the same folder, so VISTA is not driven again; a trace
    folder outside the data folder, or another one inside it, still differs."""
    from synbench.jobs import _shaping
    here = {"paths": {"data": "./data"}, "sim": {"name": "vista", "traces": ["./data/sim-summer-vista"]}}
    there = {"paths": {"data": "/abs/study/data"}, "sim": {"name": "vista", "traces": ["/abs/study/data/sim-summer-vista"]}}
    assert _shaping("vista", here)["sim"] == _shaping("vista", there)["sim"]
    other = {"paths": {"data": "/abs/study/data"}, "sim": {"name": "vista", "traces": ["/abs/study/data/sim-winter-vista"]}}
    outside = {"paths": {"data": "/abs/study/data"}, "sim": {"name": "vista", "traces": ["/elsewhere/sim-summer-vista"]}}
    assert _shaping("vista", other)["sim"] != _shaping("vista", here)["sim"]
    assert _shaping("vista", outside)["sim"]["traces"] == ["/elsewhere/sim-summer-vista"]
