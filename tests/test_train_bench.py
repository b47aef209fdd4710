"""bench train on crafted step times (the timer faked, so the answers are known): throughput = frames /
step time, cell overhead relative to the head-alone step, the 25 % target judged on both sides."""
import pytest

from synbench.bench import train as bench_train
from synbench.config import compose
from tests.test_train_support import make_dataset, tiny_overrides

STEP_S = {"head": 0.100, "ctrnn-ncp19": 0.124, "eec-fully8": 0.126}   # crafted medians, s


def test_bench_train_figures_from_known_step_times(root, monkeypatch):
    make_dataset(root, size=(16, 24))                 # bench takes its input size from the data
    timed = {}

    def fake_medians(fns, repeats, warmup):
        timed.update(fns)
        return {k: STEP_S[k] for k in fns}
    monkeypatch.setattr(bench_train, "interleaved_medians", fake_medians)
    cfg = compose(tiny_overrides(root, "bench.what=train", "bench.repeats=1", "train.batch_size=2",
                                 "train.seq_len=3", "networks=[{model:ctrnn,wiring:ncp,size:19},{model:eec,wiring:fully,size:8}]"))
    r = bench_train.run(cfg)
    assert set(timed) == set(STEP_S)
    assert r["input_size"] == [16, 24] and r["batch"] == 2 and r["seq_len"] == 3
    assert r["networks"]["ctrnn-ncp19"]["params"] == 482            # Table I row 3
    assert r["head_step_s"] == 0.100 and r["head_frames_per_s"] == pytest.approx(60.0)   # 2 x 3 frames / 0.1 s
    ok, over = r["networks"]["ctrnn-ncp19"], r["networks"]["eec-fully8"]
    assert ok["frames_per_s"] == pytest.approx(6 / 0.124) and over["frames_per_s"] == pytest.approx(6 / 0.126)
    assert ok["cell_overhead"] == pytest.approx(0.24) and over["cell_overhead"] == pytest.approx(0.26)
    assert ok["cell_share"] == pytest.approx(0.024 / 0.124)
    assert ok["meets_target"] is True and over["meets_target"] is False   # target: overhead <= 0.25


def test_bench_train_times_real_steps(root):
    make_dataset(root, size=(16, 24))
    cfg = compose(tiny_overrides(root, "bench.what=train", "bench.repeats=1", "train.batch_size=2",
                                 "train.seq_len=3", "networks=[{model:ctrnn,wiring:ncp,size:19}]"))
    r = bench_train.run(cfg)
    assert r["head_step_s"] > 0 and r["networks"]["ctrnn-ncp19"]["step_s"] > 0
