"""``reproduce.jobs=auto``: how many jobs run at once, from train steps measured on this machine.

With a CPU budget of n threads, the per-run stages can run k jobs at once on n / k threads each, for every k
that divides n. Which k is fastest depends on the machine (cores, caches, memory bandwidth, the head's path),
so for each k, k spawned processes time ``STEPS`` train steps of the study's batch (train.batch_size x
train.seq_len frames of the data's size, random pixels, the first network, the head compiled for training
unless perf.compile=false and the heap kept where perf.keep_heap says, as the trainings run) at the same
moment, after ``WARMUP`` steps each (the first compiles); a process's rate is its median step. The candidates
are timed in ``ROUNDS`` alternating rounds (k = 1, 2, 1, 2 ...) and each keeps its best round: a shared
host's cores slow down and speed up by up to 1.6x within seconds (a 2-core Zen 5 EPYC guest: one training
on two threads 1 284 then 1 663 frames/s a minute apart), and noise only ever slows a round down. The
aggregate frames/s decides, and a k within ``TIE`` of the best loses to a smaller one (fewer processes,
less memory). On that Zen 5 with the compiled head (two measurements): one training on two threads 1 582 and
1 837 frames/s, two on one thread each 2 228 and 2 284 together, so it runs two at a time (before the heap was
kept and the rounds alternated, it read 1 068 and 1 185, half of what the trainings then ran at).

The choice is kept in runs/logs/schedule.json under this CPU (model name and ISA flags), the budget and the
step's shape, so a machine measures it once (about a minute for both candidates at the default size on 2
cores, 46-49 s with inductor's cache warm).
"""
from __future__ import annotations

import multiprocessing as mp
import queue
import time
from pathlib import Path

from synbench.io import machine, read_json_dict, write_json
from synbench.perception.compiled import compile_mode

SCHEDULE = "schedule.json"
WARMUP = 2         # untimed train steps per process first (the first compiles; the second allocates the optimiser's state)
STEPS = 8          # timed train steps per process (its rate: the median step)
ROUNDS = 2         # alternating rounds of every candidate (each keeps its best)
TIE = 0.03         # a k this close (relative) to the best throughput loses to a smaller k
WAIT_S = 600.0     # the longest a timing process waits for the others (its compile included)


def candidates(budget: int) -> list[int]:
    """Jobs at once that split ``budget`` threads evenly: every divisor of it, smallest first."""
    return [k for k in range(1, budget + 1) if budget % k == 0]


def choose(throughput: dict[int, float], tie: float = TIE) -> int:
    """The k of the highest aggregate frames/s, a smaller k where it is within ``tie`` of the best."""
    best = max(throughput.values())
    return min(k for k, v in throughput.items() if v >= best * (1.0 - tie))


def cpu_key() -> str:
    """This CPU in the record: its model name and ISA flags (a Zen 2 and a Zen 5 EPYC guest both say "AMD EPYC")."""
    m = machine()
    return f"{m['cpu']} ({' '.join(m['isa'])})"


def key(budget: int, shape: tuple[int, ...]) -> str:
    return f"{budget} threads, steps of " + "x".join(str(int(s)) for s in shape)


def _worker(cfg: dict, size: tuple[int, int], threads: int, steps: int, barrier, results) -> None:
    """One process of a candidate: a train step's frames/s on ``threads`` threads, timed after the barrier (or
    the error, as one line)."""
    try:
        results.put(_time_steps(cfg, size, threads, steps, barrier))
    except Exception as e:  # noqa: BLE001 - measure() reports it as one line
        barrier.abort()
        results.put(f"{type(e).__name__}: {e}")


def _time_steps(cfg: dict, size: tuple[int, int], threads: int, steps: int, barrier) -> float:
    import numpy as np
    import torch
    from omegaconf import OmegaConf

    from synbench.policy import build_policy
    from synbench.seeding import keep_heap
    torch.set_num_threads(threads)
    c = OmegaConf.create(cfg)
    keep_heap(bool(c.get("perf", {}).get("keep_heap", False)))    # as synbench.training does (a spawned process)
    b, t = int(c.train.batch_size), int(c.train.seq_len)
    torch.manual_seed(0)
    policy = build_policy(c, size, "cpu").train()
    if compile_mode(c) == "true":
        policy.compile_head("training", cfg=c)
    x = torch.from_numpy(np.random.default_rng(0).random((b, t, 3, *size), dtype=np.float32))
    y = torch.zeros(b, t)
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-4)

    def step():
        opt.zero_grad(set_to_none=True)
        ((policy.forward_sequence(x)[0] - y) ** 2).mean().backward()
        opt.step()
    for _ in range(WARMUP):
        step()
    barrier.wait()
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        step()
        times.append(time.perf_counter() - t0)
    return b * t / sorted(times)[len(times) // 2]


def measure(cfg: dict, size: tuple[int, int], budget: int, steps: int = STEPS,
            rounds: int = ROUNDS) -> dict[int, float]:
    """Aggregate train frames/s of every candidate k (k processes of budget // k threads, at once), the best of
    ``rounds`` alternating rounds."""
    out: dict[int, float] = {}
    for k in candidates(budget) * rounds:
        out[k] = max(out.get(k, 0.0), _round(cfg, size, budget, k, steps))
    return out


def _round(cfg: dict, size: tuple[int, int], budget: int, k: int, steps: int) -> float:
    """One round of candidate k: k spawned processes of budget // k threads at once; their frames/s summed."""
    ctx = mp.get_context("spawn")
    barrier, results = ctx.Barrier(k, timeout=WAIT_S), ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(cfg, size, budget // k, steps, barrier, results)) for _ in range(k)]
    for p in procs:
        p.start()
    rates = []
    while len(rates) < k:
        try:
            r = results.get(timeout=5)
        except queue.Empty:
            if any(p.is_alive() for p in procs):
                continue
            r = f"a timing process ended without a result (exit codes {[p.exitcode for p in procs]})"
        if isinstance(r, str):
            for p in procs:
                p.kill()
            raise OSError(f"reproduce.jobs=auto: timing {k} train steps at once failed: {r}; "
                          "set reproduce.jobs to a number instead")
        rates.append(r)
    for p in procs:
        p.join()
    return float(sum(rates))


def jobs_auto(cfg: dict, size: tuple[int, int], budget: int, logs: Path, may_measure: bool = True,
              log=None) -> tuple[int | None, str]:
    """(jobs at once, why) for reproduce.jobs=auto: the recorded choice for this CPU and step, else measured now
    and recorded (``may_measure``; else (None, why)). ``log(text)`` is told when a measurement starts."""
    if budget <= 1:
        return 1, "reproduce.jobs=auto: a CPU budget of one thread"
    shape = (int(cfg["train"]["batch_size"]), int(cfg["train"]["seq_len"]), *size)
    cpu, k_ = cpu_key(), key(budget, shape)
    path = Path(logs) / SCHEDULE
    data = read_json_dict(path)
    mine = data.get(cpu) if isinstance(data.get(cpu), dict) else {}
    rec = mine.get(k_)
    if not (isinstance(rec, dict) and isinstance(rec.get("throughput"), dict)):
        if not may_measure:
            return None, f"reproduce.jobs=auto: not measured on this CPU yet (the run measures it first); {budget} at a time assumed"
        if log is not None:
            log(f"reproduce.jobs=auto: timing train steps {', '.join(f'{k} x {budget // k} threads' for k in candidates(budget))}")
        compiled = compile_mode(cfg) != "false"          # as the trainings will run (auto compiles every real one)
        rec = {"throughput": {str(k): v for k, v in measure({**cfg, "perf": {**cfg.get("perf", {}), "compile": compiled}},
                                                             size, budget).items()}}
        data[cpu] = {**mine, k_: rec}
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json(data, path)
        where = "measured now"
    else:
        where = f"measured before ({path})"
    tp = {int(k): float(v) for k, v in rec["throughput"].items()}
    k = choose(tp)
    rates = ", ".join(f"{j} x {budget // j} threads {v:.0f}" for j, v in sorted(tp.items()))
    return k, f"reproduce.jobs=auto: {k} at a time on {budget // k} threads each (train frames/s {rates}; {where})"
