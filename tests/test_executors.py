"""reproduce.executor: the same job graph on an existing engine (synbench.executors) gives the local executor's
tables; a job whose worker is killed mid-training is submitted again and its training resumes to the same numbers.
submitit's LocalExecutor runs real subprocesses and its DebugExecutor runs in this process; Ray, where installed,
on a local cluster of 2 CPUs started by the run."""
from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from synbench.config import compose
from synbench.errors import UserError
from synbench.executors import SubmititEngine
from synbench.stages import reproduce

NETS = "networks=[{model:ltc,wiring:ncp,size:19},{model:ctrnn,wiring:fully,size:64}]"
RUNS = ("ltc-ncp19-s0", "ctrnn-fully64-s0")
STAGES = "reproduce.stages=[ingest,train,evaluate]"     # simulate is one more stage through the same path
VOLATILE = {"seconds", "train_frames_per_s"}      # the columns of these tables that are wall-clock measurements


def _overrides(root, *extra):
    return ["experiment=smoke", f"root={root}", NETS, "seeds=[0]", "reproduce.progress=false", STAGES, "threads=2",
            *extra]


def _tables(root: Path) -> dict[str, pd.DataFrame]:
    out = {}
    for run in RUNS:
        for p in sorted((root / "runs" / run).rglob("*.parquet")):
            d = pd.read_parquet(p)
            out[str(p.relative_to(root))] = d.drop(columns=[c for c in d.columns if c in VOLATILE])
    return out


def _same_tables(a: Path, b: Path) -> None:
    ta, tb = _tables(a), _tables(b)
    assert ta.keys() == tb.keys() and len(ta) >= 2 * 3     # history, evaluate, predictions per run
    for k in ta:
        pd.testing.assert_frame_equal(ta[k], tb[k], check_exact=True, obj=k)


@pytest.fixture(scope="module")
def local(tmp_path_factory) -> Path:
    """The smoke graph (two networks: ingest, train, evaluate) on the local executor, two jobs at a time on one
    thread each."""
    root = tmp_path_factory.mktemp("local")
    t0 = time.perf_counter()
    out = reproduce.run(compose(_overrides(root, "reproduce.jobs=2")))
    print(f"local: {time.perf_counter() - t0:.1f} s (ingest included)")
    assert {r["status"] for r in out["jobs"]} == {"ran"}
    return root


def _with_data(local: Path, root: Path) -> Path:
    shutil.copytree(local / "data", root / "data")     # the same recordings (copy2 keeps their times)
    return root


@pytest.mark.slow
@pytest.mark.parametrize("cluster", ["local", "debug"])
def test_submitit_gives_the_local_executors_tables(local, tmp_path, cluster):
    root = _with_data(local, tmp_path)
    t0 = time.perf_counter()
    out = reproduce.run(compose(_overrides(root, "reproduce.executor=slurm", f"reproduce.slurm.cluster={cluster}",
                                           "reproduce.slurm.cpus=1", "reproduce.slurm.poll_s=0.2")))
    wall = time.perf_counter() - t0
    status = {r["job"]: r["status"] for r in out["jobs"]}
    assert status == {"ingest sim-summer": "skipped", "ingest sim-winter": "skipped",
                      **{f"{s} {n}": "ran" for s in ("train", "evaluate") for n in RUNS}}
    _same_tables(local, root)
    assert (root / "runs" / "logs" / "submitit").is_dir()
    print(f"submitit {cluster}: {wall:.1f} s")
    again = reproduce.run(compose(_overrides(root, "reproduce.executor=slurm", f"reproduce.slurm.cluster={cluster}")))
    assert {r["status"] for r in again["jobs"]} == {"skipped"}      # finished: nothing submitted


def _kill_tree(pid: int) -> None:
    """SIGKILL a process and its descendants (submitit's local job: a controller whose child runs the task)."""
    children = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    todo, tree = [pid], []
    while todo:
        p = todo.pop()
        tree.append(p)
        todo += children.get(p, [])
    for p in reversed(tree):
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass


@pytest.mark.slow
def test_a_worker_killed_mid_training_is_submitted_again_and_resumes(local, tmp_path, monkeypatch):
    root = _with_data(local, tmp_path)
    jobs, killed = [], []
    submit = SubmititEngine.submit

    def recording(self, fn, *args):
        job = submit(self, fn, *args)
        jobs.append((args[0].name, job))
        return job
    monkeypatch.setattr(SubmititEngine, "submit", recording)

    def killer():       # the first training's worker, SIGKILLed once its first epoch's last.pt is written
        last = root / "runs" / RUNS[0] / "last.pt"
        deadline = time.time() + 300
        while time.time() < deadline and not killed:
            for name, job in list(jobs):
                if name == f"train {RUNS[0]}" and last.exists() and job._process is not None:
                    _kill_tree(job._process.pid)
                    killed.append(name)
            time.sleep(0.05)
    t = threading.Thread(target=killer, daemon=True)
    t.start()
    out = reproduce.run(compose(_overrides(root, "reproduce.executor=slurm", "reproduce.slurm.cluster=local",
                                           "reproduce.slurm.cpus=1", "reproduce.slurm.poll_s=0.2",
                                           "reproduce.stages=[ingest,train]")))
    t.join(1)
    assert killed == [f"train {RUNS[0]}"]
    row = {r["job"]: r for r in out["jobs"]}[f"train {RUNS[0]}"]
    assert row["status"] == "ran" and "submitted 2 times (worker lost)" in row["why"]
    assert "interrupted run" in row["why"]              # the second worker found last.pt and resumed
    for run in RUNS:
        a, b = (pd.read_parquet(r / "runs" / run / "history.parquet") for r in (local, root))
        cols = ["epoch", "train_loss", "val_loss", "val_wmse", "lr", "steps"]
        pd.testing.assert_frame_equal(a[cols], b[cols], check_exact=True)


def test_a_lost_worker_past_its_retries_fails_the_study_in_one_line(tmp_path, monkeypatch, capsys):
    """The retry loop alone: every submission's worker is lost (an engine whose jobs never run)."""
    from synbench import executors

    submitted = []
    monkeypatch.setattr(executors.SubmititEngine, "submit", lambda self, fn, *a: submitted.append(a[0].name) or object())
    monkeypatch.setattr(executors.SubmititEngine, "finished", lambda self, handles: handles[:1])

    def lost(self, handle):
        raise executors.Lost("the node went away")
    monkeypatch.setattr(executors.SubmititEngine, "result", lost)
    cfg = compose(_overrides(tmp_path, "reproduce.executor=slurm", "reproduce.slurm.cluster=debug",
                             "reproduce.retries=1", "reproduce.stages=[train]"))
    with pytest.raises(UserError, match="worker lost 2 times: the node went away"):
        reproduce.run(cfg)
    assert sorted(submitted) == sorted([f"train {n}" for n in RUNS] * 2)   # each submitted again once, then it stops
    assert "submitted again (1 of 1)" in capsys.readouterr().err


def test_a_bad_executor_is_refused_before_any_work(tmp_path):
    with pytest.raises(UserError, match="reproduce.executor.*local, ray, slurm"):
        reproduce.run(compose(_overrides(tmp_path, "reproduce.executor=k8s")))
    assert not (tmp_path / "data").exists()


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ray") is None and os.environ.get("CI") != "true",
                    reason="Ray is not installed (pip install 'synbench[ray]')")
def test_ray_gives_the_local_executors_tables(local, tmp_path):
    root = _with_data(local, tmp_path)
    t0 = time.perf_counter()
    out = reproduce.run(compose(_overrides(root, "reproduce.executor=ray", "reproduce.ray.cpus=1",
                                           "reproduce.ray.memory_gb=0")))
    print(f"ray: {time.perf_counter() - t0:.1f} s")
    assert {r["job"]: r["status"] for r in out["jobs"] if not r["job"].startswith("ingest")} == \
        {f"{s} {n}": "ran" for s in ("train", "evaluate") for n in RUNS}
    _same_tables(local, root)


def _dies_once(marker: str) -> str:
    """A job whose first run kills its worker process (as the kernel's out-of-memory killer would)."""
    if not os.path.exists(marker):
        Path(marker).touch()
        os._exit(9)
    return "done"


def test_a_local_worker_that_dies_is_lost_and_its_job_runs_again_on_a_new_pool(tmp_path):
    from synbench.executors import LocalEngine, Lost

    eng = LocalEngine(2, 1)
    try:
        first = eng.submit(_dies_once, str(tmp_path / "marker"))
        with pytest.raises(Lost, match="ended abruptly"):
            eng.result(eng.finished([first])[0])
        again = eng.submit(_dies_once, str(tmp_path / "marker"))       # the broken pool is replaced
        assert eng.result(eng.finished([again])[0]) == "done"
    finally:
        eng.close()
