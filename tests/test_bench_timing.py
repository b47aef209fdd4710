"""The timing harness on cases with known answers: a fake clock, known samples, sleeps of known length."""
from __future__ import annotations

import time

import pytest

from synbench.bench.timing import interleaved_medians, median_time


class FakeClock:
    """A clock (s) that moves only when a timed function says how long it took."""

    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_median_time_is_the_median_of_the_timed_repeats_after_warmup():
    clock = FakeClock()
    costs = iter([9.0, 9.0, 9.0, 0.3, 0.1, 0.2, 5.0, 0.2])   # 3 warm-up calls (not timed), then 5 repeats, s

    def fn():
        clock.t += next(costs)
    assert median_time(fn, repeats=5, warmup=3, clock=clock) == pytest.approx(0.2)
    assert next(costs, None) is None                        # exactly 3 + 5 calls


def test_interleaved_medians_time_each_function_round_robin():
    clock, calls = FakeClock(), []

    def cost(name, seconds):
        def fn():
            calls.append(name)
            clock.t += seconds
        return fn
    med = interleaved_medians({"a": cost("a", 1.0), "b": cost("b", 4.0)}, repeats=3, warmup=1, clock=clock)
    assert med == {"a": pytest.approx(1.0), "b": pytest.approx(4.0)}
    assert calls == ["a", "b"] + ["a", "b"] * 3             # warm-up once each, then alternating


def test_real_clock_times_a_known_sleep_and_a_known_ratio():
    # sleep() never returns early; on a busy machine it may overrun by a few ms, hence the loose upper bounds
    assert 0.02 <= median_time(lambda: time.sleep(0.02), repeats=3, warmup=0) < 0.2
    med = interleaved_medians({"short": lambda: time.sleep(0.01), "long": lambda: time.sleep(0.04)},
                              repeats=3, warmup=0)
    assert med["short"] >= 0.01 and med["long"] >= 0.04
    assert 2.0 < med["long"] / med["short"] < 6.0              # 4 by construction
