"""A real training process killed mid-run (mid-epoch too), then resumed, ends bit-identical to an
uninterrupted run; --resume before the first checkpoint starts the run."""
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import torch

from tests.conftest import run_cli
from tests.test_train_support import make_dataset, tiny_overrides

COLS = ["epoch", "train_loss", "val_loss", "val_wmse", "lr", "steps"]


def _args(root):
    return ["train", *tiny_overrides(root, "train.epochs=6", "train.max_steps_per_epoch=3", "train.checkpoint_every=1",
                                     "train.warmup_steps=8", "run_name=r")]     # 18 steps: a kill often lands in the rise


def test_killed_run_resumes_to_identical_metrics(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for r in (a, b):
        make_dataset(r, episodes=6, length=48)
    run = a / "runs" / "r"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    p = subprocess.Popen([sys.executable, "-m", "synbench.cli.main", *_args(a)], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while not (run / "last.pt").exists() and p.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert not (run / "metrics.json").exists(), "the run finished before it could be killed"
    last = torch.load(run / "last.pt", weights_only=True)
    at = (last["resume_epoch"], last["resume_step"])            # checkpoint_every=1: any step of any epoch
    assert at < (6, 0)

    # the resumed run and an uninterrupted one (another root), side by side
    whole = subprocess.Popen([sys.executable, "-m", "synbench.cli.main", *_args(b)], env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    # a new interpreter, as the two others: bit-for-bit equality also needs the same memory layout (BLAS kernels may
    # round differently on differently aligned inputs; a child forked from run_cli's server has another heap)
    resumed = run_cli(*_args(a), "--resume", fresh=True)
    assert resumed.returncode == 0, resumed.stderr
    assert f"at epoch {at[0] + 1} step {at[1]}" in resumed.stderr
    assert whole.wait(timeout=600) == 0, whole.stderr.read()

    ha = pd.read_parquet(run / "history.parquet")[COLS]
    hb = pd.read_parquet(b / "runs" / "r" / "history.parquet")[COLS]
    pd.testing.assert_frame_equal(ha, hb, check_exact=True)
    ca = torch.load(run / "checkpoint.pt", weights_only=True)
    cb = torch.load(b / "runs" / "r" / "checkpoint.pt", weights_only=True)
    assert ca["epoch"] == cb["epoch"] and ca["val_loss"] == cb["val_loss"]
    for k in cb["model"]:
        assert torch.equal(ca["model"][k], cb["model"][k]), k


def test_resume_before_the_first_checkpoint_starts_the_run(tmp_path):
    make_dataset(tmp_path, episodes=4, length=32)
    (tmp_path / "runs" / "r").mkdir(parents=True)               # killed before last.pt was written
    res = run_cli("train", *tiny_overrides(tmp_path, "train.epochs=1", "train.max_steps_per_epoch=1", "run_name=r"),
                  "--resume")
    assert res.returncode == 0, res.stderr
    assert "no checkpoint yet" in res.stderr and "starting the run" in res.stderr
    assert (tmp_path / "runs" / "r" / "metrics.json").exists()
