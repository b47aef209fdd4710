"""`synbench bench cells` runs every cell and both references and reports consistent figures (no timed asserts)."""
from __future__ import annotations

import pytest

from synbench.config import compose
from synbench.neurons import CELLS


def test_bench_cells_reports_medians_and_ratios(root):
    pytest.importorskip("ncps")
    from synbench.bench.cells import run
    out = run(compose(["bench.what=cells", "bench.repeats=1", f"root={root}"]))
    ms = out["median_ms"]
    assert set(ms) == set(CELLS.names()) | {"ltc_torch", "torch_lstm64", "ncps_ltc"}
    assert all(v > 0 for v in ms.values())
    r = out["ratios"]
    assert r["ltc_vs_lstm64"] == pytest.approx(ms["ltc"] / ms["torch_lstm64"])
    assert r["ncps_ltc_over_ltc"] == pytest.approx(ms["ncps_ltc"] / ms["ltc"])
    assert out["first_call_s"] > 0 and (out["batch"], out["steps"], out["features"]) == (32, 32, 64)
    assert not any(root.iterdir())     # a benchmark writes nothing
