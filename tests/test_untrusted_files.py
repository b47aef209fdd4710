"""Files from others are data: a crafted checkpoint runs no code whichever stage reads it, and a
params.xml with a DTD is refused. Each refusal is one line naming the file, exit code 2, nothing written."""
from __future__ import annotations

import os
import pickle
import shlex
import zipfile
from pathlib import Path

import pandas as pd
import pytest
import torch

from synbench.data.vista_trace import read_params
from synbench.errors import UserError
from synbench.io import write_json, write_parquet
from tests.conftest import run_cli
from tests.test_train_support import make_dataset, tiny_overrides


class Payload:
    """Unpickling this calls os.system, which creates ``marker``: what a malicious checkpoint does."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return os.system, (f"touch {shlex.quote(self.marker)}",)


def craft(path: Path, marker: Path) -> Path:
    """A checkpoint with synbench's keys and the payload in one of them."""
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"config": {}, "model": {}, "input_size": [24, 32], "counts": Payload(marker)}, path)
    return path


def snapshot(root: Path) -> dict[Path, int]:
    return {p: p.stat().st_mtime_ns for p in root.rglob("*")}


def test_the_crafted_checkpoint_is_malicious(tmp_path):
    # the control: unpickled without torch's allow-list of data types, the file runs its payload
    marker = tmp_path / "ran"
    with zipfile.ZipFile(craft(tmp_path / "c.pt", marker)) as z:
        pickle.loads(z.read(next(n for n in z.namelist() if n.endswith("data.pkl"))))
    assert marker.exists()


def _report(root):
    ckpt = craft(root / "runs" / "ltc-ncp19-s0" / "checkpoint.pt", root.parent / "ran")
    return ckpt, ["report", "experiment=smoke", f"root={root}"]


def _reproduce(root):
    # a finished train run whose checkpoint reproduce reads to judge whether the run is stale
    run = root / "runs" / "ltc-ncp19-s0"
    ckpt = craft(run / "checkpoint.pt", root.parent / "ran")
    write_parquet(pd.DataFrame({"epoch": [0], "val_loss": [1.0]}), run / "history.parquet")
    write_json({"best_epoch": 0}, run / "metrics.json")
    return ckpt, ["reproduce", "experiment=smoke", f"root={root}", "reproduce.dry_run=true", "reproduce.progress=false"]


def _through_load_policy(stage):
    def setup(root):
        ckpt = craft(root / "runs" / "x" / "checkpoint.pt", root.parent / "ran")
        return ckpt, [stage, "experiment=smoke", f"root={root}", f"checkpoint={ckpt}", "device=cpu"]
    return setup


def _resume(root):
    make_dataset(root, episodes=4, length=24)
    ckpt = craft(root / "runs" / "r" / "last.pt", root.parent / "ran")
    return ckpt, ["train", *tiny_overrides(root, "run_name=r"), "--resume"]


@pytest.mark.parametrize("setup", [_report, _reproduce, _through_load_policy("evaluate"),
                                   _through_load_policy("simulate"), _through_load_policy("saliency"), _resume],
                         ids=["report", "reproduce", "evaluate", "simulate", "saliency", "train-resume"])
def test_crafted_checkpoint_runs_nothing_and_is_refused(tmp_path, setup):
    root = tmp_path / "root"
    ckpt, args = setup(root)
    before = snapshot(root)
    r = run_cli(*args)
    assert not (tmp_path / "ran").exists(), "the checkpoint's payload ran"
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [f"error: {ckpt}: not a readable checkpoint of tensors and plain data "
                                             "(UnpicklingError)"]
    assert snapshot(root) == before


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [
 <!ENTITY lol "lol">
 <!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
 <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
 <!ENTITY lol4 "&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;">
 <!ENTITY lol5 "&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;&lol4;">
 <!ENTITY lol6 "&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;&lol5;">
 <!ENTITY lol7 "&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;&lol6;">
 <!ENTITY lol8 "&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;&lol7;">
 <!ENTITY lol9 "&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;&lol8;">
]>
<sensors><camera name="camera_front"><property name="width" value="&lol9;"/></camera></sensors>
"""
EXTERNAL = """<?xml version="1.0"?>
<!DOCTYPE sensors [<!ENTITY secret SYSTEM "file:///etc/hostname">]>
<sensors><camera name="camera_front"><property name="width" value="&secret;"/></camera></sensors>
"""


@pytest.mark.parametrize("text", [BILLION_LAUGHS, EXTERNAL], ids=["billion-laughs", "external-entity"])
def test_params_xml_with_a_dtd_is_refused(tmp_path, text):
    path = tmp_path / "params.xml"
    path.write_text(text)
    with pytest.raises(UserError, match=f"{path}: has a DTD"):
        read_params(path)
