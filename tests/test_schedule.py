"""reproduce.jobs=auto picks jobs x threads from train steps measured on this machine (synbench.schedule): the choice
rule on crafted throughputs, the record that makes a machine measure once, a real measurement of spawned
processes, and reproduce using the recorded count."""
import json

import pytest

from synbench import schedule
from synbench.config import compose
from tests.test_train_support import make_dataset, tiny_overrides


def test_candidates_split_the_budget_evenly():
    assert schedule.candidates(1) == [1]
    assert schedule.candidates(2) == [1, 2]
    assert schedule.candidates(12) == [1, 2, 3, 4, 6, 12]


def test_the_fastest_count_wins_and_a_near_tie_goes_to_fewer_jobs():
    assert schedule.choose({1: 580.0, 2: 500.0}) == 1            # one on two threads 16 % faster
    assert schedule.choose({1: 964.0, 2: 1146.0}) == 2           # a quiet 2-core EPYC, compiled head
    assert schedule.choose({1: 400.0, 2: 500.0}) == 2
    assert schedule.choose({1: 490.0, 2: 500.0}) == 1            # within 3 %: fewer processes, less memory
    assert schedule.choose({1: 480.0, 2: 500.0}) == 2            # 4 % slower: the faster one
    assert schedule.choose({1: 100.0, 2: 300.0, 4: 305.0}) == 2


def _cfg(root):
    from omegaconf import OmegaConf
    return OmegaConf.to_container(compose(tiny_overrides(root, "train.batch_size=2", "train.seq_len=3")), resolve=True)


def test_a_machine_measures_once_and_reads_its_record_after(root, monkeypatch):
    calls = []

    def fake(cfg, size, budget, steps=schedule.STEPS):
        calls.append((size, budget, cfg["perf"]["compile"]))
        return {1: 580.0, 2: 500.0}
    monkeypatch.setattr(schedule, "measure", fake)
    logs = root / "runs" / "logs"
    cfg = _cfg(root)
    assert schedule.jobs_auto(cfg, (16, 24), 2, logs, may_measure=False)[0] is None     # a dry run: no record, no timing
    assert calls == []
    k, why = schedule.jobs_auto(cfg, (16, 24), 2, logs)
    assert k == 1 and calls == [((16, 24), 2, True)] and "measured now" in why and "2 x 1 threads 500" in why
    rec = json.loads((logs / schedule.SCHEDULE).read_text())
    assert rec[schedule.cpu_key()]["2 threads, steps of 2x3x16x24"]["throughput"] == {"1": 580.0, "2": 500.0}
    k, why = schedule.jobs_auto(cfg, (16, 24), 2, logs)
    assert k == 1 and len(calls) == 1 and "measured before" in why
    schedule.jobs_auto(cfg, (20, 32), 2, logs)                   # another frame size: its own measurement
    assert len(calls) == 2
    assert schedule.jobs_auto(cfg, (16, 24), 1, logs) == (1, "reproduce.jobs=auto: a CPU budget of one thread")


def test_two_cpus_of_one_model_name_keep_their_own_records(monkeypatch):
    zen2 = {"cpu": "AMD EPYC", "isa": ["avx2", "fma"]}
    zen5 = {"cpu": "AMD EPYC", "isa": ["avx2", "fma", "avx512f", "avx512_bf16"]}
    monkeypatch.setattr(schedule, "machine", lambda: zen2)
    a = schedule.cpu_key()
    monkeypatch.setattr(schedule, "machine", lambda: zen5)
    assert schedule.cpu_key() != a and a == "AMD EPYC (avx2 fma)"


def test_the_rounds_alternate_and_each_candidate_keeps_its_best(monkeypatch):
    """Rounds of k = 1, 2, 1, 2 in that order; a round slowed by the host (k=2's first, k=1's second) does not
    decide: each k keeps its fastest round."""
    script = iter([1000.0, 900.0, 700.0, 1300.0])
    order = []

    def fake(cfg, size, budget, k, steps):
        order.append(k)
        return next(script)
    monkeypatch.setattr(schedule, "_round", fake)
    assert schedule.measure({}, (16, 24), 2, rounds=2) == {1: 1000.0, 2: 1300.0}
    assert order == [1, 2, 1, 2]


def test_a_real_measurement_times_every_candidate_at_once(root):
    cfg = _cfg(root)
    tp = schedule.measure({**cfg, "perf": {**cfg["perf"], "compile": False}}, (16, 24), 2, steps=2)
    assert set(tp) == {1, 2} and all(v > 0 for v in tp.values())


def test_reproduce_runs_the_recorded_count(root, monkeypatch):
    from synbench.jobs import plan
    from synbench.stages import reproduce
    make_dataset(root, size=(16, 24))
    cfg = compose(["experiment=smoke", f"root={root}", "threads=2", "reproduce.jobs=auto"])
    monkeypatch.setattr(schedule, "measure", lambda cfg, size, budget, steps=3: {1: 100.0, 2: 300.0})
    jobs = plan(cfg)
    make = reproduce.Composer("smoke", [f"root={root}", "threads=2"])
    assert reproduce.jobs_of(cfg, jobs, make) == 2                  # a dry run on a new machine: the budget, unmeasured
    assert not (root / "runs" / "logs" / schedule.SCHEDULE).exists()
    assert reproduce.jobs_of(cfg, jobs, make, measure=True) == 2
    monkeypatch.setattr(schedule, "measure", lambda cfg, size, budget, steps=3: pytest.fail("measured twice"))
    rec = json.loads((root / "runs" / "logs" / schedule.SCHEDULE).read_text())
    (key, val), = rec[schedule.cpu_key()].items()
    val["throughput"] = {"1": 300.0, "2": 100.0}                  # as if this machine had timed one at a time faster
    (root / "runs" / "logs" / schedule.SCHEDULE).write_text(json.dumps(rec))
    assert reproduce.jobs_of(cfg, jobs, make, measure=True) == 1
    assert reproduce.jobs_of(compose(["experiment=smoke", f"root={root}", "threads=2", "reproduce.jobs=3"]), jobs, make) == 3


def test_a_timing_process_that_fails_is_one_line_not_a_hang(root):
    cfg = _cfg(root)
    cfg["model"]["name"] = "gru"                    # the worker's build_policy raises: no such cell
    with pytest.raises(OSError, match=r"reproduce.jobs=auto: timing 1 train steps at once failed: .*gru"):
        schedule.measure({**cfg, "perf": {**cfg["perf"], "compile": False}}, (16, 24), 2, steps=1)
