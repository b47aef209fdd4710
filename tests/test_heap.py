"""perf.keep_heap (synbench.seeding.keep_heap): steps that free and make big blocks reuse their pages instead of
faulting fresh ones in, and a training computes the same bits with the heap kept or not."""
import os
import subprocess
import sys

import pytest
import torch

from synbench import seeding
from tests.conftest import run_cli
from tests.test_train_support import make_dataset, tiny_overrides

pytestmark = pytest.mark.skipif(seeding._glibc() is None, reason="keep_heap needs glibc's mallopt")

FAULTS = """
import resource, torch
from synbench.seeding import keep_heap
print(keep_heap({keep}))
torch.manual_seed(0)
conv = torch.nn.Conv2d(3, 24, 5, 2, 2)
counts = []
for _ in range(6):               # a train step's pattern: 48 MiB activations made, used backward, freed
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    y = torch.relu(conv(torch.rand(128, 3, 78, 200)))
    y.square().mean().backward()
    del y
    counts.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
print(sum(counts[3:]))
"""


def _faults(keep: bool) -> tuple[str, int]:
    """(keep_heap's answer, page faults of the last three of six steps) in a fresh interpreter."""
    out = subprocess.run([sys.executable, "-c", FAULTS.format(keep=keep)], capture_output=True, text=True, check=True,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    state, faults = out.stdout.split("\n")[:2]
    return state, int(faults)


def test_the_steps_reuse_their_pages_only_when_the_heap_is_kept():
    state, off = _faults(False)
    assert state == "False"
    assert off >= 3 * 12000                  # each step maps its 48 MiB blocks afresh (4 KiB pages)
    state, on = _faults(True)
    assert state == "True"
    assert on < off / 20


def test_keep_heap_false_restores_only_what_it_set():
    assert seeding.keep_heap(False) is seeding._KEPT is False      # nothing set in this process: nothing to undo


def test_training_gives_the_same_bits_with_the_heap_kept_or_not(tmp_path):
    ckpts = []
    for keep in ("false", "true"):
        root = tmp_path / keep
        make_dataset(root, episodes=4, length=48)
        r = run_cli("train", *tiny_overrides(root, f"perf.keep_heap={keep}", "run_name=r"), fresh=True)
        assert r.returncode == 0, r.stderr
        ckpts.append(torch.load(root / "runs" / "r" / "checkpoint.pt", weights_only=True)["model"])
    assert ckpts[0].keys() == ckpts[1].keys()
    for k in ckpts[0]:
        assert torch.equal(ckpts[0][k], ckpts[1][k]), k
