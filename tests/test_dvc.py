"""dvc.yaml: from a fresh clone, `dvc repro --dry` lists every job of the reproduce graph; `dvc repro` runs the
smoke preset end to end, reruns nothing the second time, and after a changed param reruns exactly the stages
downstream of it; `dvc metrics show`, `dvc exp show` and `dvc plots show` show what the stages wrote.

dvc is found as SYNBENCH_DVC, on PATH or beside this Python (the venv `make install` builds, which installs
the dvc extra). Where it is genuinely absent the tests skip with a reason, except under CI (CI=true),
where .ci/run installs it: there a missing dvc fails."""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
import yaml

from synbench.config import compose
from synbench.io import read_parquet
from synbench.jobs import plan

REPO = Path(__file__).resolve().parents[1]


def _dvc() -> str:
    for c in (os.environ.get("SYNBENCH_DVC"), str(Path(sys.executable).with_name("dvc")), shutil.which("dvc")):
        if c and Path(c).is_file():
            return c
    if os.environ.get("CI"):
        pytest.fail("CI: dvc is not installed (make install installs the dvc extra)")
    pytest.skip("dvc is not installed (pip install 'synbench[dvc]', or SYNBENCH_DVC=/path/to/dvc)")


def test_dvc_yaml_stages_match_the_reproduce_graph():
    stages = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    want = {j.stage for j in plan(compose(["experiment=default"]))}
    assert set(stages) == want
    for name, st in stages.items():   # every command is the one-job runner, reading params.yaml
        assert st["cmd"].startswith(f"python -m synbench.stages.reproduce {name} --params params.yaml"), name
    # what reads a checkpoint depends on it, so a change of train's params reruns them (and the report, on runs/)
    ckpt = "runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/checkpoint.pt"
    assert {n for n, st in stages.items() if ckpt in st.get("deps", [])} == {"export", "evaluate", "simulate", "stress",
                                                                                 "saliency", "vista"}
    assert ckpt.replace("checkpoint.pt", "saliency/saliency.parquet") in stages["ssim"]["deps"]
    assert stages["report"]["deps"] == ["runs"] and {"train"} <= set(stages["train"]["params"])
    assert ckpt in stages["train"]["outs"]


def test_committed_params_yaml_is_the_default_config(tmp_path, monkeypatch):
    """dvc.yaml's params.yaml is the composed default config as `... reproduce params experiment=default`
    writes it now, so `dvc repro` runs the study `synbench reproduce` runs (it had gone stale: 7 epochs
    against the default's 10, and no VISTA step)."""
    from synbench.stages.reproduce import write_params

    for var in ("SYNBENCH_COMPILE", "SYNBENCH_THREADS"):     # defaults read from the environment (pytest-xdist sets threads)
        monkeypatch.delenv(var, raising=False)
    fresh = write_params(["experiment=default"], tmp_path / "params.yaml")
    assert (REPO / "params.yaml").read_text() == fresh.read_text(), \
        "params.yaml is stale: run `python -m synbench.stages.reproduce params experiment=default`"


@pytest.mark.slow
def test_dvc_repro_dry_from_a_fresh_clone_lists_every_stage(tmp_path):
    dvc = _dvc()
    assert subprocess.run(["git", "-C", str(REPO), "cat-file", "-e", "HEAD:dvc.yaml"]).returncode == 0, \
        "dvc.yaml is not committed"
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True)
    gen = subprocess.run([sys.executable, "-m", "synbench.stages.reproduce", "params", "experiment=smoke"],
                         cwd=clone, capture_output=True, text=True)
    assert gen.returncode == 0, gen.stderr
    # --force: a dry run cannot hash outputs that do not exist yet, so it would stop at the first dependent stage
    r = subprocess.run([dvc, "repro", "--dry", "--force"], cwd=clone, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    listed = re.findall(r"Running stage '([^']+)'", r.stdout)
    counts = Counter(s.split("@")[0] for s in listed)
    assert counts == Counter(j.stage for j in plan(compose(["experiment=smoke"])))
    assert len(set(listed)) == len(listed) and listed[-1] == "report"
    order = [s.split("@")[0] for s in listed]
    assert max(i for i, s in enumerate(order) if s == "ingest") < min(i for i, s in enumerate(order) if s == "train")
    assert max(i for i, s in enumerate(order) if s == "saliency") > min(i for i, s in enumerate(order) if s == "train")


# ------------------------------------------------------------------ dvc repro, for real, on the smoke preset
#: the stages a change of `simulate.*` reaches: simulate, stress and the references (their params: stress drives
#: simulate's spawns and metrics), then the report (their outputs). Not a `train.*` change: that reruns 6 of the 13 jobs (~2 min); that a checkpoint's readers depend on
#: it is checked on dvc.yaml itself (test_dvc_yaml_stages_match_the_reproduce_graph)
DOWNSTREAM_OF_SIMULATE = {"simulate", "stress", "references", "report"}
SMALL_NETWORKS = "[{model:ltc,wiring:ncp,size:19}]"   # one network: every stage kind, the fewest DVC jobs
GIT_ENV = {"GIT_AUTHOR_NAME": "synbench test", "GIT_AUTHOR_EMAIL": "test@synbench.invalid",
           "GIT_COMMITTER_NAME": "synbench test", "GIT_COMMITTER_EMAIL": "test@synbench.invalid"}


def _copy_of_the_working_tree(dst: Path) -> Path:
    """The repository's files as they are now (tracked and untracked, not ignored), in a new git repo."""
    ls = subprocess.run(["git", "-C", str(REPO), "ls-files", "-co", "--exclude-standard", "-z"],
                        capture_output=True, check=True)
    for rel in filter(None, ls.stdout.decode().split("\0")):
        src = REPO / rel
        if src.is_file() and not rel.startswith(("runs/", "data/")):
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / rel)
    env = {**os.environ, **GIT_ENV}
    for cmd in (["init", "-q", "-b", "main"], ["add", "-A"], ["commit", "-q", "-m", "snapshot"]):
        subprocess.run(["git", *cmd], cwd=dst, check=True, env=env)
    return dst


def _ran(out: str) -> list[str]:
    return re.findall(r"Running stage '([^']+)'", out)


@pytest.mark.slow
def test_dvc_repro_smoke_end_to_end_then_nothing_then_exactly_the_downstream_stages(tmp_path):
    dvc = _dvc()
    repo = _copy_of_the_working_tree(tmp_path / "repo")
    # dvc.yaml's commands call `python`: this interpreter (the venv's), whatever PATH the tests got
    env = {**os.environ, **GIT_ENV, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
           "DVC_NO_ANALYTICS": "1", "OMP_NUM_THREADS": "1"}

    def sh(*args, timeout=900):
        r = subprocess.run(list(args), cwd=repo, capture_output=True, text=True, timeout=timeout, env=env)
        assert r.returncode == 0, " ".join(map(str, args)) + "\n" + r.stdout[-3000:] + r.stderr[-3000:]
        return r.stdout

    # the smoke preset on one of its five networks (the dry run above lists all 37 jobs; each real DVC job
    # is a fresh Python process, ~5 s before any work): 13 jobs, then 6 after the change
    overrides = ["experiment=smoke", "threads=1", f"networks={SMALL_NETWORKS}"]
    sh(sys.executable, "-m", "synbench.stages.reproduce", "params", *overrides)
    first = _ran(sh(dvc, "repro"))
    stages = _ran(sh(dvc, "repro", "--dry", "--force"))
    assert sorted(first) == sorted(stages) and len(set(first)) == len(first)
    assert Counter(s.split("@")[0] for s in first) == Counter(j.stage for j in plan(compose(overrides)))
    runs = sorted(p.parent.name for p in (repo / "runs").glob("*/checkpoint.pt"))
    assert len(runs) == len(compose(overrides).networks)

    # DVC's own views: flat numeric metrics per run, the training curves and crash bars as plots
    metrics = json.loads(sh(dvc, "metrics", "show", "--json"))
    m = _metrics_of(metrics)
    for run in runs:
        assert {"best_val_mse", "best_val_wmse"} <= set(m[f"runs/{run}/dvc_metrics.json"])
        cond = m[f"runs/{run}/conditions.json"]
        for key in ("crash_likelihood/summer/0", "crash_likelihood/winter/0.2", "lipschitz/summer/0",
                    "similarity/summer/0.1", "activity/summer/0"):
            assert isinstance(cond[key], (int, float)), (run, key)
        assert isinstance(m[f"runs/{run}/saliency/ssim.json"]["ssim/summer/0.1"], float)
    sh(dvc, "plots", "show", "-o", str(tmp_path / "plots"))
    page = (tmp_path / "plots" / "index.html").read_text()
    assert all(f"{run}: validation MSE per epoch" in page and f"{run}: crash likelihood" in page for run in runs)

    # a second repro: nothing changed, nothing runs
    again = sh(dvc, "repro")
    assert _ran(again) == [], again[-2000:]

    # a changed param (through DVC's Hydra composition of params.yaml): exactly its stages and their downstream
    episodes = compose(overrides).simulate.episodes + 1
    exp = sh(dvc, "exp", "run", *[f"-S{o}" for o in overrides], f"-Ssimulate.episodes={episodes}")
    rerun = set(_ran(exp))
    assert rerun == {s for s in stages if s.split("@")[0] in DOWNSTREAM_OF_SIMULATE}, sorted(rerun)
    for run in runs:
        per_condition = read_parquet(repo / "runs" / run / "simulate" / "episodes.parquet").groupby(["season", "noise"]).size()
        assert (per_condition == episodes).all(), (run, per_condition)

    # `dvc exp show` lists each network's crash likelihoods, for the experiment's commit as well as the workspace
    shown = json.loads(sh(dvc, "exp", "show", "--json"))
    exps = [r for b in shown for e in (b.get("experiments") or []) for r in e["revs"]]
    assert len(exps) == 1 and exps[0]["name"]
    for row in (shown[0], exps[0]):                          # workspace, the experiment
        m = {k: v["data"] for k, v in row["data"]["metrics"].items()}
        assert all(isinstance(m[f"runs/{run}/conditions.json"]["crash_likelihood/summer/0"], (int, float))
                   for run in runs), row["rev"]
    header = sh(dvc, "exp", "show", "--csv").splitlines()[0].split(",")
    # DVC names a column by its file only where files share the key (here one network: they do not)
    want = ({f"runs/{run}/conditions.json:crash_likelihood/winter/0.1" for run in runs} if len(runs) > 1
            else {"crash_likelihood/winter/0.1"})
    assert want <= set(header), header


def _metrics_of(shown: dict) -> dict[str, dict]:
    """`dvc metrics show --json` -> {file: {key: value}} for the workspace."""
    (ws,) = shown.values()
    return {path: v["data"] for path, v in ws["data"].items()}


def test_dvc_metrics_and_plots_are_the_files_the_stages_write_and_git_tracks_them(tmp_path):
    """Every metrics:/plots: path of dvc.yaml is one synbench.dvc_files writes, and .gitignore lets git
    track it (else `dvc exp show` has nothing for an experiment's commit); the Parquet beside stays ignored."""
    import pandas as pd

    from synbench.dvc_files import write_simulate_files, write_ssim_file, write_train_files
    from synbench.io import write_parquet

    stages = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    declared = {k: sorted(next(iter(o)) for kind in ("metrics", "plots") for o in stages[k].get(kind, []))
                for k in ("train", "simulate", "ssim")}
    run = "runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}"
    d = tmp_path / "ltc-ncp19-s0"
    write_parquet(pd.DataFrame({"epoch": [1, 2], "train_loss": [3.0, 2.0], "val_loss": [2.5, 2.0]}), d / "history.parquet")
    wrote = {"train": write_train_files(d, {"best_val_loss": 2.0, "best_val_wmse": 3.0, "best_epoch": 2, "epochs": 2}),
             "simulate": write_simulate_files(d, pd.DataFrame({
                 "season": ["summer", "summer"], "noise": [0.0, 0.1], "episodes": [3, 3], "crashes": [0, 1],
                 "crash_rate": [0.0, 1 / 3], "lipschitz_mean": [0.1, 0.2], "similarity_mean": [float("nan"), 0.9],
                 "activity_corr_mean": [0.5, 0.4]})),
             "ssim": [write_ssim_file(d / "saliency", [{"season": "summer", "noise": 0.1, "ssim_mean": 0.8}])]}
    for stage, paths in wrote.items():
        assert declared[stage] == sorted(run + "/" + p.relative_to(d).as_posix() for p in paths), stage
    assert json.loads((d / "conditions.json").read_text()) == {
        "crash_likelihood/summer/0": 0.0, "crash_likelihood/summer/0.1": 1 / 3, "lipschitz/summer/0": 0.1,
        "lipschitz/summer/0.1": 0.2, "similarity/summer/0.1": 0.9, "activity/summer/0": 0.5, "activity/summer/0.1": 0.4}
    assert all(isinstance(v, (int, float)) for p in (d / "dvc_metrics.json", d / "saliency" / "ssim.json")
               for v in json.loads(p.read_text()).values())
    concrete = [p.replace(run, "runs/ltc-ncp19-s0") for ps in declared.values() for p in ps]
    ignored = lambda p: subprocess.run(["git", "-C", str(REPO), "check-ignore", "-q", "--no-index", p]).returncode == 0
    assert not any(ignored(p) for p in concrete), [p for p in concrete if ignored(p)]
    assert all(ignored(f"runs/ltc-ncp19-s0/{p}") for p in ("checkpoint.pt", "history.parquet", "simulate/episodes.parquet",
                                                          "saliency/ssim.parquet", "saliency/maps.npz"))
