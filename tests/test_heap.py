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

pytestmark = pytest.mark.skipif(seeding.glibc() is None, reason="keep_heap needs glibc's mallopt")

FAULTS = """
import resource, torch
from synbench.seeding import keep_heap
torch.manual_seed(0)
conv = torch.nn.Conv2d(3, 24, 5, 2, 2)


def steps():   # a train step's pattern: 48 MiB activations made, used backward, freed
    counts = []
    for _ in range(6):
        f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        y = torch.relu(conv(torch.rand(128, 3, 78, 200)))
        y.square().mean().backward()
        del y
        counts.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
    return sum(counts[3:])


out = []
for keep in {modes}:
    out.append(keep_heap(keep))
    out.append(steps())
print(*out)
"""


def _faults(*modes: bool) -> list:
    """[keep_heap's answer, page faults of the last three of six steps] per mode, in one fresh interpreter."""
    out = subprocess.run([sys.executable, "-c", FAULTS.format(modes=list(modes))], capture_output=True, text=True,
                         check=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    return [{"True": True, "False": False}.get(v, v) if not v.isdigit() else int(v) for v in out.stdout.split()]


def test_the_steps_reuse_their_pages_only_while_the_heap_is_kept():
    block = 48 * 2**20 // 4096               # pages of one 48 MiB activation (4 KiB pages)
    state, off = _faults(False)
    assert state is False
    assert off >= 3 * 2 * block              # each step maps several of its 48 MiB blocks afresh
    on_state, on, back_state, back = _faults(True, False)
    # kept: no block is faulted in afresh (3 900-5 900 faults a step on the machines seen, from small allocations)
    assert on_state is True and on < 3 * block and on < off / 10
    assert back_state is False and back >= 3 * 2 * block    # undone: the blocks are mapped afresh again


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
