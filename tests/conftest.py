"""Shared fixtures: a temporary artifact root and a CLI runner that returns (exit code, stdout, stderr)."""
from __future__ import annotations

import atexit
import json
import multiprocessing
import os
import subprocess
import sys
import tempfile
import threading
import traceback
from pathlib import Path

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")
if os.environ.get("PYTEST_XDIST_WORKER"):   # one pytest worker per core (make test): one thread each, not two
    os.environ.setdefault("SYNBENCH_THREADS", "1")


@pytest.fixture
def root(tmp_path: Path) -> Path:
    """An empty folder to pass as root=... so nothing is written into the checkout."""
    return tmp_path


#: imported once per pytest worker by the fork server: each CLI call then forks a process that has them
PRELOAD = ["numpy", "pandas", "torch", "torch._dynamo", "numba", "omegaconf", "hydra", "matplotlib.pyplot",
           "synbench.cli.main", "synbench.training", "synbench.sim.closedloop",
           "synbench.config", "synbench.io"]
_FORKS = None


def path_without(programs, folder: Path) -> str:
    """A PATH that finds every program of this one but ``programs`` (a machine without them): ``folder``, made
    here, of links to every other program on the PATH."""
    folder.mkdir()
    for d in os.environ.get("PATH", "").split(os.pathsep):
        for p in Path(d).glob("*") if Path(d).is_dir() else ():
            if p.name not in programs and not (folder / p.name).exists() and os.access(p, os.X_OK):
                (folder / p.name).symlink_to(p)
    return str(folder)


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 600, fresh: bool = False) -> subprocess.CompletedProcess:
    """Run ``synbench ARGS`` in a process of its own (entry point, exit code, stdout and stderr as the command
    line gives them). fresh: a new interpreter (``python -m synbench.cli.main``); else a fork of a server that
    has the heavy modules imported (multiprocessing's forkserver: one process, never running torch, forks a
    child per call), so a call does not pay the ~5 s of imports. The child gets this process's environment
    and cwd at the call, as a subprocess would."""
    if fresh:
        return subprocess.run([sys.executable, "-m", "synbench.cli.main", *args], capture_output=True, text=True,
                              cwd=cwd, timeout=timeout)
    global _FORKS
    if _FORKS is None:
        _FORKS = multiprocessing.get_context("forkserver")
        _FORKS.set_forkserver_preload(PRELOAD)
    with tempfile.TemporaryDirectory(prefix="synbench-cli-") as tmp:
        out, err = Path(tmp) / "stdout", Path(tmp) / "stderr"
        child = _FORKS.Process(target=_cli_child, args=(list(map(str, args)), str(cwd or os.getcwd()),
                                                        dict(os.environ), str(out), str(err)))
        child.start()
        child.join(timeout)
        if child.is_alive():
            child.kill()
            child.join()
            raise subprocess.TimeoutExpired(["synbench", *args], timeout, out.read_text(), err.read_text())
        return subprocess.CompletedProcess(["synbench", *args], child.exitcode, out.read_text(), err.read_text())


def _cli_child(args: list, cwd: str, env: dict, out: str, err: str) -> None:
    """In the forked child: the caller's environment and cwd, stdout/stderr into files, then the entry point."""
    os.environ.clear()
    os.environ.update(env)
    os.chdir(cwd)
    for fd, path in ((1, out), (2, err)):
        f = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        os.dup2(f, fd)
        os.close(f)
    sys.stdout = open(1, "w", closefd=False)
    sys.stderr = open(2, "w", closefd=False)
    sys.argv = ["synbench", *args]
    code = 0
    try:
        from synbench.cli.main import main
        main()
    except SystemExit as e:        # as the interpreter exits: None 0, an int itself, anything else printed and 1
        if e.code is None or isinstance(e.code, int):
            code = e.code or 0
        else:
            print(e.code, file=sys.stderr)
            code = 1
    except BaseException:          # noqa: BLE001 - an uncaught error: its traceback and 1, as python's exit
        traceback.print_exc()
        code = 1
    threading._shutdown()          # then the interpreter's exit: non-daemon threads joined (loky's executors
    atexit._run_exitfuncs()        # stop their workers here), then atexit
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def last_json(stdout: str) -> dict:
    """The JSON object on the last non-empty line of ``stdout`` (the --json contract)."""
    return json.loads([l for l in stdout.splitlines() if l.strip()][-1])


@pytest.fixture
def cli():
    return run_cli


def pytest_collection_modifyitems(config, items):
    """Files with a ``slow`` test first (stable otherwise): pytest-xdist's loadfile hands out files in this order,
    so the end-to-end runs start at once beside the rest instead of finishing the suite alone."""
    slow = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow)
