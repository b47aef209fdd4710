"""bench train reports consistent figures (no timed assertions): throughput = frames / step time,
cell overhead relative to the head-alone step, one row per network of the preset."""
import pytest

from synbench.bench import train as bench_train
from synbench.config import compose
from tests.test_train_support import make_dataset, tiny_overrides


def test_bench_train_figures_are_consistent(root):
    make_dataset(root, size=(16, 24))                 # bench takes its input size from the data
    cfg = compose(tiny_overrides(root, "bench.what=train", "bench.repeats=1", "train.batch_size=2",
                                 "train.seq_len=3", "networks=[{model:ctrnn,wiring:ncp,size:19},{model:eec,wiring:fully,size:8}]"))
    r = bench_train.run(cfg)
    assert r["input_size"] == [16, 24] and r["batch"] == 2 and r["seq_len"] == 3
    assert set(r["networks"]) == {"ctrnn-ncp19", "eec-fully8"}
    assert r["networks"]["ctrnn-ncp19"]["params"] == 482            # Table I row 3
    for row in r["networks"].values():
        assert row["frames_per_s"] == pytest.approx(6 / row["step_s"])
        assert row["cell_overhead"] == pytest.approx(row["step_s"] / r["head_step_s"] - 1)
        assert row["meets_target"] == (row["cell_overhead"] <= 0.25)
