"""sim=vista: skips cleanly without VISTA; the adapter drives a stand-in with VISTA 2.0.6's API."""
from __future__ import annotations

import math
import types

import numpy as np
import pytest
from omegaconf import OmegaConf

from synbench.config import compose
from synbench.sim.closedloop import drive
from synbench.sim.vista_adapter import VistaWorld, vista_missing
from tests.conftest import last_json

H, W = 6, 8


class _State:
    def __init__(self):
        self.x = self.y = self.yaw = 0.0


class FakeCar:
    """Documented VISTA Car surface: spawn_camera, reset(trace, segment, frame, initial_dynamics_fn),
    step_dynamics([curvature, speed], dt), step_sensors, observations, relative_state, ego_dynamics,
    human_curvature, human_speed, speed, done. Here the human path is the straight line x = 0."""

    def __init__(self, n_frames):
        self.n_frames, self.stepped = n_frames, 0
        self.ego_dynamics = self.relative_state = _State()

    def spawn_camera(self, cfg):
        self.cam = cfg

    def reset(self, trace_index, segment_index, frame_index, initial_dynamics_fn=None):
        x, y, yaw, _, self.speed = initial_dynamics_fn(0.0, 0.0, 0.0, 0.0, 10.0)
        self.ego_dynamics.x, self.ego_dynamics.y, self.ego_dynamics.yaw = x, y, yaw
        self.frame, self.done, self.human_speed, self.human_curvature = frame_index, False, 10.0, 0.0
        self.step_sensors()

    def step_dynamics(self, action, dt):
        assert not self.done
        k, v = action
        s = self.ego_dynamics
        s.yaw += k * v * dt
        s.x += v * dt * math.sin(s.yaw)
        s.y += v * dt * math.cos(s.yaw)
        self.frame += 1
        self.stepped += 1
        self.done = self.frame >= self.n_frames

    def step_sensors(self):
        bgr = np.zeros((H, W, 3), np.uint8)
        bgr[..., 0], bgr[..., 2] = 200, min(self.frame, 255)       # blue high, red = frame number
        self.observations = {self.cam["name"]: bgr}


class FakeWorld:
    def __init__(self, trace_paths, trace_config):
        self.trace_config, self.agents = trace_config, []

    def spawn_agent(self, config):
        self.agents.append(FakeCar(n_frames=40))
        return self.agents[-1]

    def set_seed(self, seed):
        self.rng = np.random.default_rng(seed)

    def sample_new_location(self):
        return 0, 0, int(self.rng.integers(0, 20))


FAKE_VISTA = types.SimpleNamespace(World=FakeWorld)


def sim_cfg(**kw):
    """conf/sim/vista.yaml as composed (its road_width and wheel_base come from the platform preset)."""
    return OmegaConf.merge(OmegaConf.to_container(compose(["sim=vista"]).sim, resolve=True), kw)


class ConstPolicy:
    input_size = (H, W)

    def __init__(self, c):
        self.c = c

    def reset(self, b):
        self.b = b

    def step(self, frames, noise_std=0.0, generators=None):
        assert frames.shape == (self.b, H, W, 3)
        return np.full(self.b, self.c), frames[:, 0, 0, :].astype(np.float32)


def test_same_spawn_in_every_noise_group_and_rgb_frames():
    lat = np.array([0.3, -0.2, 0.1])
    w = VistaWorld(FAKE_VISTA, ["t"], sim_cfg(), episodes=3, groups=2, seed=5, input_size=(H, W), lateral=lat,
                   yaw=np.zeros(3))
    st = w.state()
    np.testing.assert_allclose(st["lateral_offset"], np.tile(lat, 2))
    frames = [c.frame for c in w.cars]
    assert frames[:3] == frames[3:]                        # same sampled location per episode
    rgb = w.observe()
    assert rgb.shape == (6, H, W, 3) and (rgb[..., 2] == 200).all()   # BGR -> RGB
    assert [int(v) for v in rgb[:, 0, 0, 0]] == frames


def test_crash_rule_and_finished_cars_are_not_stepped():
    dt, v, c = 0.1, 10.0, 0.05
    w = VistaWorld(FAKE_VISTA, ["t"], sim_cfg(road_width=100.0), 1, 1, 0, (H, W), np.zeros(1), np.zeros(1))
    ro = drive(w, ConstPolicy(c), [0.0], 1, 40, dt, seed=0)
    k = math.floor((math.pi / 10) / (c * v * dt)) + 1        # heading c v dt k first above pi/10
    assert ro.crash_step[0] == k - 1 and w.cars[0].stepped == k
    w = VistaWorld(FAKE_VISTA, ["t"], sim_cfg(), 2, 1, 0, (H, W), np.zeros(2), np.zeros(2))
    start = [car.frame for car in w.cars]
    ro = drive(w, ConstPolicy(0.0), [0.0], 2, 100, dt, seed=0)
    assert (ro.crash_step == -1).all() and all(car.done for car in w.cars)
    # each car stepped until its trace ended (frame 40) and never after (FakeCar asserts on that)
    assert [car.stepped for car in w.cars] == [40 - s for s in start]
    assert ro.alive.sum(0).tolist() == [40 - s for s in start]


@pytest.mark.skipif(vista_missing() is None, reason="VISTA is installed here")
def test_cli_skips_with_one_line_when_vista_is_missing(cli, root):
    r = cli("simulate", "sim=vista", f"root={root}", "--json")
    assert r.returncode == 0, r.stderr
    lines = [l for l in r.stdout.splitlines() if l.strip()]
    assert len(lines) == 2 and lines[0].startswith("skipped sim=vista: VISTA is not importable")
    assert last_json(r.stdout)["skipped"] is True
    assert not (root / "runs").exists()


def test_vista_backend_needs_traces():
    if vista_missing():
        pytest.skip("VISTA is not importable here (the skip path is tested above)")
    from synbench.errors import UserError
    from synbench.sim.vista_adapter import vista_worlds
    with pytest.raises(UserError, match="sim.traces"):
        next(vista_worlds(compose(["sim=vista"]), (H, W), [0.0]))


def test_numpy_shims_for_vista(monkeypatch):
    from synbench.sim.vista_adapter import numpy_shims
    monkeypatch.setattr(np, "fromstring", np.fromstring)      # undone after the test
    if not hasattr(np, "int"):
        monkeypatch.setattr(np, "int", None, raising=False)
        monkeypatch.delattr(np, "int", raising=False)
    numpy_shims()
    raw = np.arange(4, dtype=np.int32).tobytes()
    np.testing.assert_array_equal(np.fromstring(raw, dtype=np.int32), [0, 1, 2, 3])
    np.testing.assert_array_equal(np.fromstring("1 2 3", dtype=int, sep=" "), [1, 2, 3])
    assert np.int is int
