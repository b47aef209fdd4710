"""One reproduce per root and one training per run at a time (synbench.locks): a second is refused in one line,
exit 2, before any work; a lock dies with its holder, however it ends."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import run_cli
from synbench.errors import UserError
from synbench.locks import exclusive, lock_path

HOLD = "import sys, time; from pathlib import Path; from synbench.locks import exclusive\n" \
       "with exclusive(Path(sys.argv[1]), 'x'):\n    print('held', flush=True); time.sleep(60)\n"


def _holder(path: Path) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(path)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def test_a_held_lock_refuses_a_second_holder_and_dies_with_its_process(tmp_path):
    path = lock_path(tmp_path / "runs", "train-ltc-ncp19-s0")
    p = _holder(path)
    try:
        with pytest.raises(UserError, match=rf"training x is already running \(pid {p.pid}, lock {path}\)"):
            with exclusive(path, "training x"):
                pass
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait()
    with exclusive(path, "training x"):          # killed: the kernel dropped its lock
        with pytest.raises(UserError, match="already running"):
            with exclusive(path, "training x"):  # and one process's own second hold is refused too
                pass


def test_train_and_reproduce_refuse_while_another_holds_their_lock(tmp_path):
    runs = tmp_path / "runs"
    for name, cmd in (("train-ltc-ncp19-s0", ["train", "model=ltc", "wiring=ncp", "size=19"]),
                      ("reproduce", ["reproduce"])):
        p = _holder(lock_path(runs, name))
        try:
            t0 = time.perf_counter()
            r = run_cli(*cmd, "experiment=smoke", f"root={tmp_path}")
            assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
            assert f"already running (pid {p.pid}, lock {lock_path(runs, name)})" in r.stderr
            assert not (tmp_path / "data").exists() and time.perf_counter() - t0 < 60   # before any work
        finally:
            p.kill()
            p.wait()
