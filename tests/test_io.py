"""Writes that the filesystem refuses (a full disk or quota, a read-only or vanished folder): one line naming the
path, exit code 2, nothing half-written."""
from __future__ import annotations

import sys

import pandas as pd
import pyarrow.parquet as pq
import pytest

from synbench.errors import UserError
from synbench.io import atomic_path, write_parquet


def _full(*args, **kw):
    raise OSError("[errno 28] Error writing bytes to file. Detail: [errno 28] No space left on device")  # as pyarrow


def test_a_full_disk_names_the_file_and_leaves_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(pq, "write_table", _full)
    out = tmp_path / "d" / "frames.parquet"
    with pytest.raises(UserError, match=r"frames.parquet: cannot write it \(No space left on device\); nothing was "):
        write_parquet(pd.DataFrame({"a": [1]}), out)
    assert list((tmp_path / "d").iterdir()) == []                 # no temporary folder, no half file


def test_a_vanished_folder_names_the_path(tmp_path):
    blocker = tmp_path / "runs"
    blocker.write_text("a file where the folder was")
    with pytest.raises(UserError, match=r"runs/x/metrics.json: cannot write it \(Not a directory\)"):
        with atomic_path(blocker / "x" / "metrics.json") as p:
            p.write_text("{}")


def test_other_errors_inside_a_write_stay_what_they_are(tmp_path):
    with pytest.raises(FileNotFoundError):                     # e.g. a missing input read inside the block: not ours
        with atomic_path(tmp_path / "out.txt"):
            open(tmp_path / "missing.txt").read()


def test_the_cli_ends_a_full_disk_on_one_line_with_exit_2(tmp_path, monkeypatch, capsys):
    from synbench.cli.main import main

    monkeypatch.setattr(pq, "write_table", _full)
    monkeypatch.setattr(sys, "argv", ["synbench", "ingest", "experiment=smoke", f"root={tmp_path}", "season=summer"])
    with pytest.raises(SystemExit) as e:
        main()
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and "No space left on device" in err[0] and "frames.parquet" in err[0]
    assert not (tmp_path / "data" / "sim-summer" / "frames.parquet").exists()
