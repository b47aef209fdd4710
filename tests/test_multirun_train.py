"""`synbench train -m ...` runs a Hydra multirun with the joblib launcher: one folder per job."""
from tests.conftest import run_cli
from tests.test_train_support import make_dataset, tiny_overrides


def test_joblib_sweep_trains_one_run_per_job(root):
    make_dataset(root)
    base = [o for o in tiny_overrides(root, "train.epochs=1", "train.max_steps_per_epoch=1")
            if not o.startswith("model=")]
    r = run_cli("train", "-m", *base, "model=ctrnn,eec", "train.lr=0.001,0.0005",
                "hydra/launcher=joblib", "hydra.launcher.n_jobs=2")
    assert r.returncode == 0, r.stderr[-2000:]
    runs = sorted(p.name for p in (root / "runs").iterdir())
    assert runs == ["ctrnn-ncp19-s0-train.lr=0.0005", "ctrnn-ncp19-s0-train.lr=0.001",
                    "eec-ncp19-s0-train.lr=0.0005", "eec-ncp19-s0-train.lr=0.001"]
    for name in runs:
        assert (root / "runs" / name / "metrics.json").exists() and (root / "runs" / name / "checkpoint.pt").exists()
    jobs = [p for p in (root / "multirun").iterdir() if p.is_dir()]
    assert len(jobs) == 4 and all((j / ".hydra" / "config.yaml").exists() for j in jobs)
