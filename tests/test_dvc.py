"""dvc.yaml: from a fresh clone, `dvc repro --dry` lists every job of the reproduce graph."""
from __future__ import annotations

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
from synbench.jobs import plan

REPO = Path(__file__).resolve().parents[1]


def _dvc() -> str:
    for c in (os.environ.get("SYNBENCH_DVC"), shutil.which("dvc"), str(Path(sys.executable).with_name("dvc"))):
        if c and Path(c).is_file():
            return c
    pytest.skip("dvc is not installed (pip install 'synbench[dvc]', or SYNBENCH_DVC=/path/to/dvc)")


def test_dvc_yaml_stages_match_the_reproduce_graph():
    stages = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    want = {j.stage for j in plan(compose(["experiment=default"]))}
    assert set(stages) == want
    for name, st in stages.items():   # every command is the one-job runner, reading params.yaml
        assert st["cmd"].startswith(f"python -m synbench.stages.reproduce {name} --params params.yaml"), name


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
