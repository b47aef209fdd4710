"""bench simulate: the grid it reports is the grid it drove (counts); its rates, projection and the
target (5 min with native bf16, 15 without) are checked on a faked drive and clock whose answers are known."""
from __future__ import annotations

import types

import numpy as np
import pandas as pd
import pytest

from synbench.bench import simulate as bench_simulate
from synbench.config import compose
from tests.conftest import last_json


def test_bench_simulate_counts_the_grid(cli, root):
    r = cli("bench", "simulate", "experiment=smoke", "device=cpu", "threads=1", f"root={root}",
            "networks=[{model:ltc,wiring:ncp,size:19},{model:ctrnn,wiring:fully,size:8}]",
            "simulate.episodes=2", "simulate.steps=3", "simulate.noise_levels=[0.0,0.1]", "bench.simulate_vista=false",
            "--json")
    assert r.returncode == 0, r.stderr
    out = last_json(r.stdout)
    assert out["grid"] == "2 networks x 2 seasons x 2 noise x 2 episodes"
    assert out["episodes"] == 16 and [n["network"] for n in out["networks"]] == ["ltc-ncp19", "ctrnn-fully8"]
    assert all(n["episodes"] == 8 and 0 < n["car_steps"] <= 8 * 3 for n in out["networks"])
    assert out["car_steps"] == sum(n["car_steps"] for n in out["networks"])
    assert out["resolution"] == [32, 80] and not out["is_paper_grid"]
    assert out["target_judged_on"] == "projection"    # 3 of 40 steps were run
    assert not any(root.iterdir())            # a benchmark writes nothing


@pytest.mark.parametrize("steps, car_steps, projected, judged_on, bf16, meets", [
    (3, 20, 320.0, "projection", False, True),    # 40 car-steps in 20 s: 2/s; 16 episodes x 40 steps = 640 -> 320 s
    (3, 20, 320.0, "projection", True, False),    # ... over the 300 s target of a CPU with native bf16
    (3, 10, 640.0, "projection", False, True),    # 1 car-step/s -> 640 s, under the 900 s target without bf16
    (3, 5, 1280.0, "projection", False, False),   # 0.5 car-steps/s -> 1280 s, over it
    ("null", 320, 20.0, "measurement", True, True),  # every car drove every step: the measured 20 s is judged
    ("null", 10, 640.0, "projection", False, True),  # full length, but cars crashed early: still a projection
])
def test_bench_simulate_rates_and_target_on_a_known_drive(root, monkeypatch, steps, car_steps, projected,
                                                          judged_on, bf16, meets):
    clock = types.SimpleNamespace(t=0.0)
    clock.perf_counter = lambda: clock.t

    def fake_drive(cfg, policy, device, parts=None):      # each network: 8 episodes, ``car_steps`` steps, 10 s on the clock
        clock.t += 10.0
        return None, pd.DataFrame({"crashed": [True] + [False] * 7}), None, {"episodes": 8, "car_steps": car_steps}
    monkeypatch.setattr(bench_simulate, "time", clock)
    monkeypatch.setattr(bench_simulate, "cpu_bf16", lambda: (bf16, "stated by the test"))
    monkeypatch.setattr("synbench.sim.closedloop.simulate_policy", fake_drive)
    cfg = compose(["experiment=smoke", "device=cpu", f"root={root}", "simulate.episodes=2", f"simulate.steps={steps}",
                   "simulate.noise_levels=[0.0,0.1]", "bench.simulate_vista=false",
                   "networks=[{model:ltc,wiring:ncp,size:19},{model:ctrnn,wiring:fully,size:8}]"])
    out = bench_simulate.run(cfg)
    assert out["wall_s"] == 20.0 and out["episodes"] == 16 and out["car_steps"] == 2 * car_steps
    assert [n["wall_s"] for n in out["networks"]] == [10.0, 10.0] and out["networks"][0]["crash_rate"] == 0.125
    assert out["episodes_per_s"] == pytest.approx(0.8) and out["car_steps_per_s"] == pytest.approx(car_steps / 10)
    assert out["projected_full_length_s"] == pytest.approx(projected)
    assert out["target_judged_on"] == judged_on and out["meets_target"] is meets
    assert out["target_s"] == (300.0 if bf16 else 900.0)


def test_the_projection_counts_each_compile_once(root, monkeypatch):
    """Two networks, each 10 s on the clock of which 4 s compile its head, 20 car-steps of 16 episodes x 3 steps: the
    full-length grid (16 x 40 = 640 car-steps) is projected as the 8 s of compiles plus 640 car-steps at the
    40 / 12 s driven, 200 s, not 640 / (40 / 20 s) = 320 s."""
    clock = types.SimpleNamespace(t=0.0)
    clock.perf_counter = lambda: clock.t

    def fake_drive(cfg, policy, device, parts=None):
        clock.t += 10.0
        return None, pd.DataFrame({"crashed": [False] * 8}), None, {"episodes": 8, "car_steps": 20, "compile_s": 4.0}
    monkeypatch.setattr(bench_simulate, "time", clock)
    monkeypatch.setattr("synbench.sim.closedloop.simulate_policy", fake_drive)
    cfg = compose(["experiment=smoke", "device=cpu", f"root={root}", "simulate.episodes=2", "simulate.steps=3",
                   "simulate.noise_levels=[0.0,0.1]", "bench.simulate_vista=false",
                   "networks=[{model:ltc,wiring:ncp,size:19},{model:ctrnn,wiring:fully,size:8}]"])
    out = bench_simulate.run(cfg)
    assert out["compile_s"] == 8.0 and out["full_length_car_steps"] == 640
    assert out["projected_full_length_s"] == pytest.approx(200.0)


def test_a_short_run_compiles_the_head_as_its_full_length_grid_would(root):
    """perf.compile=auto: 2 seasons x 3 noise x 125 episodes x 20 steps is 15 000 frames, under the 20 000 that
    pay for a compile, but the full-length grid (200 steps) is 150 000: the projection's head is compiled."""
    from synbench.bench.simulate import full_length_compile
    base = ["experiment=smoke", f"root={root}", "perf.compile=auto", "simulate.episodes=125", "simulate.seasons=[summer,winter]",
            "simulate.noise_levels=[0.0,0.1,0.2]", "simulate.seconds=20", "roadsim.dt=0.1"]
    assert full_length_compile(compose(base + ["simulate.steps=20"])) is True
    assert full_length_compile(compose(base + ["simulate.steps=20", "simulate.episodes=1"])) is False   # 1 200 frames
    assert full_length_compile(compose(base + ["simulate.steps=null"])) is None       # full length: auto decides
    assert full_length_compile(compose(base + ["simulate.steps=20", "perf.compile=false"])) is None


def test_steered_policies_compute_their_commands_on_the_experts_trajectory(root):
    """bench.steer=expert: the cars follow the noise-free expert exactly (same trajectory as the expert
    alone, no crash in 20 s), while every policy step still runs and its neurons are recorded."""
    from synbench.policy import build_policy
    from synbench.roadsim import Camera, Fleet, make_roads
    from synbench.sim.closedloop import drive
    from synbench.sim.reference import ReferenceDriver

    cfg = compose(["experiment=smoke", f"root={root}"])
    rc = cfg.roadsim
    cam = Camera.from_cfg(rc.camera)
    size = (int(cam.height), int(cam.width))
    policy = build_policy(cfg, size).eval()
    rollouts = {}
    for name, driver in (("expert", ReferenceDriver("expert", size)),
                         ("steered", bench_simulate.Steered(policy, ReferenceDriver("expert", size)))):
        fleet = Fleet(make_roads(rc, "test", 3, seed=0) * 2, cam, rc, season="summer", seed=0,
                      episodes=np.tile(np.arange(3), 2))
        parts: dict = {}
        rollouts[name] = drive(fleet, driver, [0.0, 0.1], 3, 200, 0.1, 0, parts=parts)
    e, s = rollouts["expert"], rollouts["steered"]
    np.testing.assert_array_equal(s.fields["x"], e.fields["x"])
    np.testing.assert_array_equal(s.kappa_pred, e.kappa_pred)
    assert (s.crash_step < 0).all() and s.alive.all() and s.alive.shape == (200, 6)
    assert s.states.shape == (200, 6, policy.net.neurons) and np.isfinite(s.states).all() and s.states.std() > 0
    assert parts["head"] > 0 and parts["cell"] > 0 and policy.timer is None     # timed as the policy's, then unset


def test_unknown_network_is_one_line(cli, root):
    r = cli("bench", "simulate", "experiment=smoke", f"root={root}", "networks=[{model:nope,wiring:ncp,size:19}]")
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [r.stderr.strip()]
    assert "unknown model 'nope'" in r.stderr


@pytest.mark.parametrize("mode", ["auto", "true"])
def test_without_vista_the_bench_says_why_in_one_line_or_refuses(root, monkeypatch, capsys, mode):
    from synbench.errors import UserError
    from synbench.sim import vista_adapter
    monkeypatch.setattr(vista_adapter, "vista_missing", lambda: "VISTA is not importable (test)")
    cfg = compose(["experiment=smoke", "device=cpu", f"root={root}", f"bench.simulate_vista={mode}"])
    net = {"model": "ltc", "wiring": "ncp", "size": 19}
    if mode == "true":
        with pytest.raises(UserError, match=r"bench.simulate_vista=true but VISTA is not importable \(test\)"):
            bench_simulate.vista_rows(cfg, net, "cpu", required=True)
    else:
        assert bench_simulate.vista_rows(cfg, net, "cpu") == {"skipped": True, "reason": "VISTA is not importable (test)"}
        lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.strip()]
        assert lines == ["skipped VISTA in bench simulate: VISTA is not importable (test)"]
