"""sim=vista: skips cleanly without VISTA; the adapter drives a stand-in with VISTA 2.0.6's API (VISTA itself:
tests/test_vista_real.py)."""
from __future__ import annotations

import importlib.util

import math
import types

import numpy as np
import pytest
from omegaconf import OmegaConf

from synbench.config import compose
from synbench.errors import UserError
from synbench.sim import vista_adapter
from synbench.sim.closedloop import conditions_table, drive, episode_rows
from synbench.sim.vista_adapter import VistaWorld, frame_geometry, view_window, vista_missing
from tests.conftest import last_json, path_without

H, W = 6, 8


class _State:
    def __init__(self):
        self.x = self.y = self.yaw = 0.0


class FakeCar:
    """Documented VISTA Car surface: spawn_camera, reset(trace, segment, frame, initial_dynamics_fn),
    step_dynamics([curvature, speed], dt), step_sensors, observations, relative_state, ego_dynamics,
    human_curvature, human_speed, speed, done, trace_index, timestamp. Here the human path is the straight
    line x = 0 (VISTA's x: + right) and frames are 0.1 s apart."""

    def __init__(self, n_frames):
        self.n_frames, self.stepped = n_frames, 0
        self.ego_dynamics = self.relative_state = _State()

    def spawn_camera(self, cfg):
        self.cam = cfg

    @property
    def trace(self):
        return self.parent.traces[self.trace_index]

    def reset(self, trace_index, segment_index, frame_index, initial_dynamics_fn=None):
        self.segment_index = segment_index
        x, y, yaw, _, self.speed = initial_dynamics_fn(0.0, 0.0, 0.0, 0.0, 10.0)
        self.ego_dynamics.x, self.ego_dynamics.y, self.ego_dynamics.yaw = x, y, yaw
        self.frame, self.done, self.human_speed, self.human_curvature = frame_index, False, 10.0, 0.0
        self.trace_index, self.timestamp = trace_index, 0.1 * frame_index
        self.step_sensors()

    def step_dynamics(self, action, dt):
        assert not self.done
        k, v = action
        s = self.ego_dynamics
        s.yaw += k * v * dt
        s.x += v * dt * math.sin(s.yaw)
        s.y += v * dt * math.cos(s.yaw)
        self.frame += 1
        self.timestamp += dt
        self.stepped += 1
        self.done = self.frame >= self.n_frames

    def step_sensors(self):
        if not hasattr(self, "cam"):           # VISTA's Car: no sensor, nothing rendered
            self.observations = {}
            return
        bgr = np.zeros((*self.cam["size"], 3), np.uint8)
        bgr[..., 0], bgr[..., 2] = 200, min(self.frame, 255)       # blue high, red = frame number
        self.observations = {self.cam["name"]: bgr}


class FakeTrace:
    """One segment of 40 frames, 0.1 s apart, at 10 m/s (Trace.good_timestamps, multi_sensor, f_speed)."""
    multi_sensor = types.SimpleNamespace(master_sensor="camera_front")
    good_timestamps = {"camera_front": [list(0.1 * np.arange(40))]}

    @staticmethod
    def f_speed(ts):
        return np.full(np.shape(ts), 10.0)

    @staticmethod
    def f_curvature(ts):          # the recorded curvature: 1e-3 1/m per s of trace
        return 1e-3 * np.asarray(ts)


class FakeWorld:
    def __init__(self, trace_paths, trace_config):
        self.trace_config, self.agents, self.traces = trace_config, [], [FakeTrace() for _ in trace_paths]

    def spawn_agent(self, config):
        self.agents.append(FakeCar(n_frames=40))
        self.agents[-1].parent = self
        return self.agents[-1]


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
                   yaw=np.zeros(3), steps=20)
    st = w.state()
    np.testing.assert_allclose(st["lateral_offset"], np.tile(lat, 2))          # + left, as roadsim
    np.testing.assert_allclose([c.relative_state.x for c in w.cars], -np.tile(lat, 2))   # VISTA's x: + right
    assert w.render == (2 * H, 2 * W)                      # sim.render_scale 2, shrunk back for the policy
    frames = [c.frame for c in w.cars]
    assert frames[:3] == frames[3:]                        # same sampled location per episode
    assert max(frames) <= 9                                # 20 steps + 1 s margin fit in the 3.9 s trace
    rgb = w.observe()
    assert rgb.shape == (6, H, W, 3) and (rgb[..., 2] == 200).all()   # BGR -> RGB
    assert [int(v) for v in rgb[:, 0, 0, 0]] == frames


def test_crash_rule_and_finished_cars_are_not_stepped():
    dt, v, c = 0.1, 10.0, 0.05
    w = VistaWorld(FAKE_VISTA, ["t"], sim_cfg(road_width=100.0), 1, 1, 0, (H, W), np.zeros(1), np.zeros(1), 20)
    ro = drive(w, ConstPolicy(c), [0.0], 1, 40, dt, seed=0)
    k = math.floor((math.pi / 10) / (c * v * dt)) + 1        # heading c v dt k first above pi/10
    assert ro.crash_step[0] == k - 1 and w.cars[0].stepped == k
    assert ro.flags["crashed_vista"][0] and not ro.flags["cut_short"][0]   # no lane file: both rules agree
    w = VistaWorld(FAKE_VISTA, ["t"], sim_cfg(), 2, 1, 0, (H, W), np.zeros(2), np.zeros(2), 20)
    start = [car.frame for car in w.cars]
    ro = drive(w, ConstPolicy(0.0), [0.0], 2, 100, dt, seed=0)
    assert (ro.crash_step == -1).all() and all(car.done for car in w.cars)
    # each car stepped until its trace ended (frame 40) and never after (FakeCar asserts on that)
    assert [car.stepped for car in w.cars] == [40 - s for s in start]
    assert ro.alive.sum(0).tolist() == [40 - s for s in start]
    assert not ro.flags["cut_short"].any()                  # the 20 steps asked for all fit


def test_episode_that_outlasts_its_trace_is_cut_short_never_safe(monkeypatch):
    dt = 0.1
    with pytest.raises(UserError, match="no start frame leaves 5.0 s"):     # 40 steps + 1 s > 3.9 s of trace
        VistaWorld(FAKE_VISTA, ["t"], sim_cfg(), 1, 1, 0, (H, W), np.zeros(1), np.zeros(1), 40)
    # a car that still reaches the end (here: started near it) is flagged and left out of the crash counts
    monkeypatch.setattr(vista_adapter, "start_locations", lambda world, e, *a: [(0, 0, 0), (0, 0, 30)][:e])
    w = VistaWorld(FAKE_VISTA, ["t"], sim_cfg(), 2, 1, 0, (H, W), np.zeros(2), np.zeros(2), 20)
    ro = drive(w, ConstPolicy(0.0), [0.0], 2, 20, dt, seed=0)
    assert ro.flags["cut_short"].tolist() == [False, True] and (ro.crash_step == -1).all()
    _, eps = episode_rows(ro, "summer", [0.0], 2, 0)
    cond = conditions_table(eps).iloc[0]
    assert eps["cut_short"].tolist() == [False, True]
    assert (cond["episodes"], cond["crashes"], cond["cut_short"]) == (1, 0, 1)
    assert cond["km"] == pytest.approx(20 * dt * 10.0 / 1000) and cond["crashes_per_km"] == 0.0


def test_frame_geometry_follows_the_training_crop_and_resize():
    # roadsim-trained (no crop, no resize): render at 2x the trace, shrink with INTER_AREA
    assert frame_geometry((32, 80), (32, 80), {"crop": None, "resize": None}, 2) == ((64, 160), (0, 0, 160, 64), "area")
    # a real recording's box and resize, in the trace's px, scale with the render
    c = {"crop": [10, 20, 90, 52], "resize": {"size": [16, 40], "interpolation": "linear"}}
    assert frame_geometry((60, 100), (16, 40), c, 2) == ((120, 200), (20, 40, 180, 104), "linear")
    # a trace exported with a margin: the recorded 32x80 frame at (mx, my) = (40, 6) of a 44x160 camera;
    # the policy's crop is in the recorded frame's px
    assert frame_geometry((44, 160), (32, 80), None, 2, view=(40, 6, 120, 38)) == ((88, 320), (80, 12, 240, 76), "area")
    c = {"crop": [10, 4, 70, 28], "resize": {"size": [12, 30], "interpolation": "area"}}
    assert frame_geometry((44, 160), (12, 30), c, 1, view=(40, 6, 120, 38)) == ((44, 160), (50, 10, 110, 34), "area")
    with pytest.raises(UserError, match="does not fit the 80x32 recorded"):
        frame_geometry((44, 160), (32, 80), {"crop": [0, 0, 81, 32]}, 1, view=(40, 6, 120, 38))
    with pytest.raises(UserError, match="after the training crop"):
        frame_geometry((48, 128), (32, 80), None, 1)      # another size and nothing in the contract resizes it


def test_view_window_renders_only_a_centred_recorded_view():
    # the 32x80 recorded frame centred in a 44x160 camera, rendered at 2x: VISTA renders the 64x160 window,
    # and the policy's box (render px) moves by the margin
    render, box, _ = frame_geometry((44, 160), (32, 80), None, 2, view=(40, 6, 120, 38))
    assert view_window((44, 160), render, (40, 6, 120, 38), box) == ((64, 160), (0, 0, 160, 64))
    # off-centre (a hand-written view file) or a render that does not scale to whole pixels: render it all
    assert view_window((44, 160), render, (30, 6, 110, 38), (60, 12, 220, 76)) == (None, (60, 12, 220, 76))
    assert view_window((44, 160), (45, 160), (40, 6, 120, 38), box) == (None, box)
    with pytest.raises(UserError, match="does not fit"):
        frame_geometry((32, 80), (32, 80), {"crop": [0, 0, 81, 32]}, 1)


def test_cli_skips_with_one_line_when_vista_cannot_run(cli, root, tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", path_without(("ffmpeg",), tmp_path / "bin"))    # a machine without ffmpeg
    r = cli("simulate", "sim=vista", f"root={root}", "--json")
    assert r.returncode == 0, r.stderr
    lines = [l for l in r.stdout.splitlines() if l.strip()]
    why = ("ffmpeg is not on the PATH" if importlib.util.find_spec("vista") else
           "VISTA is not installed (no module named 'vista')")
    assert len(lines) == 2 and lines[0].startswith(f"skipped sim=vista: {why}")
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


def test_reference_commands_read_the_recorded_curvature_ahead_and_the_lane_offsets(monkeypatch):
    """feedforward = f_curvature(t + preview x car speed / recorded speed), clipped at the segment's end; expert =
    that minus roadsim's feedback (k1 = (omega / v)^2, k2 = 2 zeta omega / v) on the lane-centre offsets; a world
    for a driver without frames spawns no camera and refuses to observe."""
    monkeypatch.setattr(vista_adapter, "start_locations", lambda world, e, *a: [(0, 0, 10), (0, 0, 10), (0, 0, 38)][:e])
    gains = {"omega": 0.8, "zeta": 0.9, "preview_s": 0.2}
    w = VistaWorld(FAKE_VISTA, ["t"], sim_cfg(), 3, 1, 0, (H, W), np.array([0.5, 0.0, 0.0]), np.array([0.02, 0, 0]), 1,
                   frames=False, expert=gains)
    assert not any(hasattr(c, "cam") for c in w.cars)
    with pytest.raises(RuntimeError, match="frames=False"):
        w.observe()
    w.cars[1].speed = 20.0                              # twice the recorded speed: twice as far ahead in trace time
    np.testing.assert_allclose(w.feedforward(), 1e-3 * np.array([1.0 + 0.2, 1.0 + 0.4, 3.9]))   # 3.9 s: the last frame
    k1, k2 = (0.8 / 10) ** 2, 2 * 0.9 * 0.8 / 10
    assert w.expert()[0] == pytest.approx(1.2e-3 - k1 * 0.5 - k2 * 0.02)
    assert w.expert()[1] == pytest.approx(1.4e-3 - (0.8 / 20) ** 2 * 0.0)
    with pytest.raises(UserError, match="noise-free only"):
        w.expert(noisy=True)
    bare = VistaWorld(FAKE_VISTA, ["t"], sim_cfg(), 1, 1, 0, (H, W), np.zeros(1), np.zeros(1), 1)
    with pytest.raises(UserError, match="needs the expert's gains"):
        bare.feedforward()
