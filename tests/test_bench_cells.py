"""`synbench bench cells` runs every cell and both references, training (forward+backward) and the
closed-loop step; its ms and ratios are checked on crafted medians (the timer faked, so the answers are known), never against its own arithmetic."""
from __future__ import annotations

import pytest

from synbench.bench import cells as bench_cells
from synbench.config import compose
from synbench.neurons import CELLS


def test_bench_cells_ms_and_ratios_from_known_medians(root, monkeypatch):
    crafted = {"ltc": 0.002, "ltc_torch": 0.005, "torch_lstm64": 0.004, "ncps_ltc": 0.010}   # s, forward+backward
    crafted_step = {"ltc": 0.0003, "torch_lstm64": 0.0002, "eec": 0.0001}                  # s, closed-loop step
    calls = []

    def fake_medians(fns, repeats, warmup):
        calls.append(fns)
        if len(calls) == 2:   # the closed-loop steps: run each once, so they must work in inference mode
            for fn in fns.values():
                fn()
            return {k: crafted_step.get(k, 0.0004) for k in fns}
        return {k: crafted.get(k, 0.001) for k in fns}
    monkeypatch.setattr(bench_cells, "interleaved_medians", fake_medians)
    out = bench_cells.run(compose(["bench.what=cells", "bench.repeats=1", f"root={root}"]))
    ms, r = out["median_ms"], out["ratios"]
    assert len(calls) == 2
    assert set(ms) == set(CELLS.names()) | {"ltc_torch", "lrc_torch", "torch_lstm64", "ncps_ltc"}
    sm, sr = out["step_ms"], out["step_ratios"]
    assert set(sm) == set(CELLS.names()) | {"ltc_torch", "lrc_torch", "torch_lstm64"} and out["step_batch"] == 125
    assert sm["ltc"] == pytest.approx(0.3) and sm["cfc"] == pytest.approx(0.4)
    assert sr["ltc_vs_lstm64"] == pytest.approx(1.5) and sr["eec_vs_lstm64"] == pytest.approx(0.5)
    assert set(out["first_call_s_by_cell"]) == set(CELLS.names()) and min(out["first_call_s_by_cell"].values()) > 0
    assert ms["ltc"] == pytest.approx(2.0) and ms["cfc"] == pytest.approx(1.0)
    assert r["ltc_vs_lstm64"] == pytest.approx(0.5) and r["cfc_vs_lstm64"] == pytest.approx(0.25)
    assert r["ncps_ltc_over_ltc"] == pytest.approx(5.0) and r["ncps_ltc_over_ltc_torch"] == pytest.approx(2.0)
    assert out["first_call_s"] > 0 and (out["batch"], out["steps"], out["features"]) == (32, 32, 64)
    assert not any(root.iterdir())     # a benchmark writes nothing
