"""bench train on crafted step times (the timer faked, so the answers are known): throughput = frames /
step time, cell overhead and cell share relative to the head-alone step, per frame size, the 25 % target
judged on both sides and exactly on its boundary."""
import pytest

from synbench.bench import train as bench_train
from synbench.config import compose
from tests.test_train_support import make_dataset, tiny_overrides

STEP_S = {"head": 0.100, "ctrnn-ncp19": 0.124, "eec-fully8": 0.126}   # crafted medians, s
# second frame size: ctrnn exactly +25 % (0.125 / 0.100 - 1 is 0.25000000000000006 in floats), eec just over
STEP_S2 = {"head": 0.100, "ctrnn-ncp19": 0.125, "eec-fully8": 0.1251}


def test_bench_train_figures_from_known_step_times(root, monkeypatch):
    make_dataset(root, size=(16, 24))                 # bench takes its input size from the data
    calls = []

    def fake_medians(fns, repeats, warmup):
        calls.append(set(fns))
        return {k: (STEP_S, STEP_S2)[len(calls) - 1][k] for k in fns}
    monkeypatch.setattr(bench_train, "interleaved_medians", fake_medians)
    cfg = compose(tiny_overrides(root, "bench.what=train", "bench.repeats=1", "train.batch_size=2", "train.seq_len=3",
                                 "bench.train_sizes=[[16,24],[20,32]]",   # the data's size is not timed twice
                                 "bench.train_cells=[]", "bench.train_parts=false",
                                 "networks=[{model:ctrnn,wiring:ncp,size:19},{model:eec,wiring:fully,size:8}]"))
    r = bench_train.run(cfg)
    assert calls == [set(STEP_S), set(STEP_S)] and list(r["by_size"]) == ["16x24", "20x32"]
    assert r["input_size"] == [16, 24] and r["batch"] == 2 and r["seq_len"] == 3
    assert r["networks"]["ctrnn-ncp19"]["params"] == 482            # Table I row 3
    assert r["head_step_s"] == 0.100 and r["head_frames_per_s"] == pytest.approx(60.0)   # 2 x 3 frames / 0.1 s
    ok, over = r["networks"]["ctrnn-ncp19"], r["networks"]["eec-fully8"]
    assert ok["frames_per_s"] == pytest.approx(6 / 0.124) and over["frames_per_s"] == pytest.approx(6 / 0.126)
    assert ok["cell_overhead"] == pytest.approx(0.24) and over["cell_overhead"] == pytest.approx(0.26)
    assert ok["cell_share"] == pytest.approx(0.024 / 0.124)
    assert ok["meets_target"] is True and over["meets_target"] is False   # target: overhead <= 0.25
    assert r["by_size"]["16x24"]["networks"] == r["networks"]
    two = r["by_size"]["20x32"]
    assert two["input_size"] == [20, 32] and two["head_step_s"] == 0.100
    assert two["networks"]["ctrnn-ncp19"]["cell_share"] == pytest.approx(0.2)       # 0.025 of a 0.125 s step
    assert two["networks"]["ctrnn-ncp19"]["meets_target"] is True                  # exactly 25 %: on target
    assert two["networks"]["eec-fully8"]["meets_target"] is False


def test_target_boundary_is_exact_safe():
    assert bench_train.meets((0.125 - 0.1) / 0.1) and bench_train.meets((0.375 - 0.3) / 0.3)
    assert not bench_train.meets(0.2501) and bench_train.meets(0.0)


def test_bench_train_times_real_steps(root):
    make_dataset(root, size=(16, 24))
    cfg = compose(tiny_overrides(root, "bench.what=train", "bench.repeats=1", "train.batch_size=2", "perf.compile=false",
                                 "train.seq_len=3", "bench.train_sizes=[[24,40]]", "networks=[{model:ctrnn,wiring:ncp,size:19}]",
                                 "bench.train_cells=[sltc]"))
    r = bench_train.run(cfg)
    assert r["head_step_s"] > 0 and set(r["networks"]) == {"ctrnn-ncp19", "sltc-ncp19"}
    assert all(v["step_s"] > 0 for v in r["by_size"]["24x40"]["networks"].values())
    parts = r["by_size"]["24x40"]["step_by_part"]
    assert parts["network"] == "ctrnn-ncp19" and parts["compiled"] is False        # tiny_overrides: perf.compile=false
    rows = parts["parts"]
    assert all(rows[k]["ms"] > 0 for k in bench_train.PARTS)
    assert sum(rows[k]["share"] for k in bench_train.PARTS) == pytest.approx(1.0)
    assert rows["head"]["gflop"] > 0 and "gflop" not in rows["gather"]


def test_step_parts_figures_from_known_times():
    med = {"gather": 0.001, "augment": 0.009, "head": 0.100, "cell": 0.010, "loss": 0.0,
           "backward": 0.270, "optimiser": 0.010, "cell fwd+bwd": 0.030}                  # crafted medians, s
    rows = bench_train.part_rows(med, macs=1_000_000, first=100_000, frames=256, peak_gflops=10.0)
    assert sum(rows[k]["share"] for k in bench_train.PARTS) == pytest.approx(1.0)
    assert rows["head"]["share"] == pytest.approx(0.1 / 0.4)
    # the head's backward: all of backward but the cell's own (0.030 - 0.010 s)
    assert rows["head backward"]["ms"] == pytest.approx(250.0) and rows["head fwd+bwd"]["ms"] == pytest.approx(350.0)
    assert rows["head"]["gflop"] == pytest.approx(2 * 1e6 * 256 / 1e9)                       # 2 FLOP a multiply-add
    assert rows["head backward"]["gflop"] == pytest.approx(2 * (2e6 - 1e5) * 256 / 1e9)       # no first-layer input grad
    assert rows["head"]["gflops"] == pytest.approx(0.512 / 0.1)
    assert rows["head fwd+bwd"]["fraction_of_peak"] == pytest.approx((0.512 + 0.9728) / 0.35 / 10.0)
    assert "gflop" not in rows["optimiser"] and "gflop" not in rows["cell"]


def test_every_cell_gets_a_network_unless_the_experiment_has_one():
    from synbench.errors import UserError
    from synbench.neurons import CELLS

    cfg = compose(["experiment=paper"])
    nets = bench_train.bench_networks(cfg)
    assert nets[:5] == [dict(n) for n in cfg.networks]                  # the paper's five first, as given
    added = nets[5:]
    assert {n["model"] for n in added} == set(CELLS.names()) - {"ltc", "ctrnn"}
    assert all(n["wiring"] == "ncp" and n["size"] == 19 for n in added)
    assert bench_train.bench_networks(compose(["experiment=paper", "bench.train_cells=[]"])) == nets[:5]
    with pytest.raises(UserError, match="unknown model 'gru'; valid: cfc, ctrnn"):
        bench_train.bench_networks(compose(["bench.train_cells=[gru]"]))
