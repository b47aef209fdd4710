"""bench simulate: the grid it reports is the grid it drove (counts), with timings and the target flag."""
from __future__ import annotations

import pytest

from tests.conftest import last_json

pytest.importorskip("synbench.roadsim.fleet")


def test_bench_simulate_counts_the_grid(cli, root):
    r = cli("bench", "simulate", "experiment=smoke", "device=cpu", "threads=1", f"root={root}",
            "networks=[{model:ltc,wiring:ncp,size:19},{model:ctrnn,wiring:fully,size:8}]",
            "simulate.episodes=2", "simulate.steps=3", "simulate.noise_levels=[0.0,0.1]", "--json")
    assert r.returncode == 0, r.stderr
    out = last_json(r.stdout)
    assert out["grid"] == "2 networks x 2 seasons x 2 noise x 2 episodes"
    assert out["episodes"] == 16 and [n["network"] for n in out["networks"]] == ["ltc-ncp19", "ctrnn-fully8"]
    assert all(n["episodes"] == 8 and 0 < n["car_steps"] <= 8 * 3 for n in out["networks"])
    assert out["car_steps"] == sum(n["car_steps"] for n in out["networks"])
    assert out["wall_s"] == pytest.approx(sum(n["wall_s"] for n in out["networks"]))
    assert out["episodes_per_s"] == pytest.approx(16 / out["wall_s"])
    assert out["resolution"] == [32, 80] and not out["is_paper_grid"]
    # 3 of 40 steps were run: the target is judged on the projected full-length grid, not the short run
    assert out["target_judged_on"] == "projection"
    assert out["meets_target"] == (out["projected_full_length_s"] < 600)
    # smoke episodes are 4 s at 0.1 s: 40 steps each, 16 episodes, at the measured car-steps/s
    assert out["projected_full_length_s"] == pytest.approx(16 * 40 / out["car_steps_per_s"])
    assert not any(root.iterdir())            # a benchmark writes nothing


def test_unknown_network_is_one_line(cli, root):
    r = cli("bench", "simulate", "experiment=smoke", f"root={root}", "networks=[{model:nope,wiring:ncp,size:19}]")
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [r.stderr.strip()]
    assert "unknown model 'nope'" in r.stderr
