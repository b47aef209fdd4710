"""Shared fixtures: a temporary artifact root and a CLI runner that returns (exit code, stdout, stderr)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture
def root(tmp_path: Path) -> Path:
    """An empty folder to pass as root=... so nothing is written into the checkout."""
    return tmp_path


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run ``synbench ARGS`` in a subprocess (the real entry point, exit codes and all)."""
    return subprocess.run([sys.executable, "-m", "synbench.cli.main", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout)


def last_json(stdout: str) -> dict:
    """The JSON object on the last non-empty line of ``stdout`` (the --json contract)."""
    return json.loads([l for l in stdout.splitlines() if l.strip()][-1])


@pytest.fixture
def cli():
    return run_cli
