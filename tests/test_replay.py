"""sim=replay on crafted recordings: exact arc kinematics, nearest-frame matching, the crash rule."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from synbench.config import compose
from synbench.errors import UserError
from synbench.io import write_frames
from synbench.roadsim.vehicle import arc_step, wrap_angle
from synbench.sim.closedloop import drive, episode_rows
from synbench.sim.replay import ReplayWorld, load_recording, segments_of

H, W, V, DT = 12, 20, 8.0, 0.1
INTR = {"fx": 15.0, "fy": 15.0, "cx": 9.5, "cy": 5.5, "height_m": 1.2, "pitch_rad": 0.05}


def straight_recording(n=120, episodes=1):
    t = np.tile(np.arange(n) * DT, episodes)
    rng = np.random.default_rng(0)
    images = rng.integers(0, 255, (n * episodes, H, W, 3), dtype=np.uint8)
    cols = {"episode": np.repeat(np.arange(episodes), n), "frame": np.tile(np.arange(n), episodes), "t": t,
            "curvature": np.zeros(n * episodes), "speed": np.full(n * episodes, V), "x": V * t,
            "y": np.zeros(n * episodes), "yaw": np.zeros(n * episodes), "lateral_offset": np.zeros(n * episodes),
            "heading_error": np.zeros(n * episodes), "season": "summer"}
    return images, cols


def rec_arrays(cols):
    return {k: np.asarray(cols[k], float) for k in ("x", "y", "yaw", "speed", "curvature", "t")}


class ConstPolicy:
    input_size = (H, W)
    neurons = [("x_0", "all")]

    class net:
        layers = {"all": [0]}

    def __init__(self, c):
        self.c = c

    def reset(self, b):
        self.b = b

    def step(self, frames, noise_std=0.0, generators=None):
        assert frames.shape == (self.b, H, W, 3) and frames.dtype == np.uint8
        return np.full(self.b, self.c), frames.reshape(self.b, -1)[:, :1].astype(np.float32)


def test_arc_step_is_exact_and_wrap():
    x, y, th = arc_step(np.zeros(2), np.zeros(2), np.zeros(2), np.array([0.1, 0.0]), 5.0)
    assert (x[0], y[0], th[0]) == pytest.approx((10 * math.sin(0.5), 10 * (1 - math.cos(0.5)), 0.5))
    assert (x[1], y[1], th[1]) == pytest.approx((5.0, 0.0, 0.0))
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


def test_constant_curvature_crashes_by_the_heading_rule_at_the_analytic_step():
    images, cols = straight_recording()
    seen = []

    def synth(frames, intr, lat, yaw):
        seen.append((lat.copy(), yaw.copy()))
        return frames

    c = 0.05
    world = ReplayWorld(images, rec_arrays(cols), [(0, 120)], INTR, DT, road_width=100.0, max_heading=math.pi / 10,
                        synth=synth)
    ro = drive(world, ConstPolicy(c), [0.0], 1, 100, DT, seed=0)
    k_crash = math.floor((math.pi / 10) / (c * V * DT)) + 1       # first step with heading c s > pi/10
    assert ro.crash_step[0] == k_crash - 1
    s = np.arange(k_crash) * V * DT
    # before each action the view was warped by the exact arc's offset from the straight path
    lat = np.array([l[0] for l, _ in seen[:k_crash]])
    head = np.array([h[0] for _, h in seen[:k_crash]])
    np.testing.assert_allclose(head, c * s, atol=1e-12)
    np.testing.assert_allclose(lat, (1 - np.cos(c * s)) / c, atol=1e-9)
    _, eps = episode_rows(ro, "summer", [0.0], 1, 0)
    assert eps["crashed"].iloc[0] and eps["steps"].iloc[0] == k_crash


def test_driving_straight_ends_at_the_segment_without_crash():
    images, cols = straight_recording(n=30)
    world = ReplayWorld(images, rec_arrays(cols), [(0, 30), (5, 15)], INTR, DT, 4.0, math.pi / 10,
                        synth=lambda f, i, l, y: f)
    ro = drive(world, ConstPolicy(0.0), [0.0], 2, 100, DT, seed=0)
    assert (ro.crash_step == -1).all()
    assert ro.alive[:, 0].sum() == 29 and ro.alive[:, 1].sum() == 9       # to the last recorded frame
    np.testing.assert_allclose(ro.fields["lateral_offset"][ro.alive], 0.0, atol=1e-12)


def test_segments_and_validation(tmp_path):
    images, cols = straight_recording(n=25, episodes=2)
    df = pd.DataFrame({k: v for k, v in cols.items()})
    assert segments_of(df, 10, "summer") == [(0, 10), (10, 20), (20, 25), (25, 35), (35, 45), (45, 50)]
    assert segments_of(df, 10, "winter") == []
    cols["x"] = cols["x"].copy()
    cols["x"][7] = np.nan
    p = tmp_path / "frames.parquet"
    write_frames(p, images, cols, {"camera": INTR})
    with pytest.raises(UserError, match="row 7: column 'x'"):
        load_recording(p, (H, W), "recorded")
    images, cols = straight_recording(n=25)
    write_frames(p, images, cols, {"camera": {"fx": 1.0}})
    with pytest.raises(UserError, match="lacks fy"):
        load_recording(p, (H, W))
    write_frames(p, images, cols, {"camera": INTR})
    with pytest.raises(UserError, match="12x20 but the checkpoint's input size is 10x10"):
        load_recording(p, (10, 10))


def test_stage_replays_a_recording_with_real_view_synthesis(root, monkeypatch):
    import synbench.policy
    from synbench.io import read_parquet
    from synbench.stages import simulate

    images, cols = straight_recording(n=60, episodes=2)
    p = root / "rec" / "frames.parquet"
    write_frames(p, images, cols, {"camera": INTR})
    monkeypatch.setattr(synbench.policy, "load_policy", lambda path, device="cpu": ConstPolicy(0.0))
    out = simulate.run(compose([f"root={root}", "sim=replay", f"sim.path={p}", "sim.split=null", "sim.segment_seconds=2.0",
                                "simulate.episodes=3", "simulate.noise_levels=[0.0]", "device=cpu",
                                "simulate.spawn_lateral_m=0.5", "simulate.spawn_yaw_rad=0.0"]))
    eps = read_parquet(root / "runs" / "ltc-ncp19-s0" / "simulate" / "episodes.parquet")
    assert len(eps) == 3 and (eps["season"] == "summer").all()
    # spawned off the path with zero steering on a straight road: the offset stays, no crash, whole
    # segments: 2 s at 0.1 s = 21 frames (20 steps); episode 0's 60 frames give 21 + 21 + 18
    assert not eps["crashed"].any() and eps["steps"].tolist() == [20, 20, 17]
    steps = read_parquet(root / "runs" / "ltc-ncp19-s0" / "simulate" / "steps.parquet")
    spawn = steps.groupby("episode")["lateral_offset"].agg(["min", "max"])
    np.testing.assert_allclose(spawn["min"], spawn["max"], atol=1e-9)
    assert (spawn["max"].abs() <= 0.5).all() and spawn["max"].abs().max() > 0
    assert out["conditions"][0]["crashes"] == 0


def test_split_filter_uses_episodes_parquet(root, monkeypatch):
    import synbench.policy
    from synbench.io import read_parquet, write_parquet
    from synbench.stages import simulate

    images, cols = straight_recording(n=30, episodes=3)
    p = root / "rec" / "frames.parquet"
    write_frames(p, images, cols, {"camera": INTR})
    write_parquet(pd.DataFrame({"episode": [0, 1, 2], "split": ["train", "val", "val"]}), p.with_name("episodes.parquet"))
    monkeypatch.setattr(synbench.policy, "load_policy", lambda path, device="cpu": ConstPolicy(0.0))
    ov = [f"root={root}", "sim=replay", f"sim.path={p}", "sim.segment_seconds=10.0", "simulate.noise_levels=[0.0]",
          "device=cpu", "simulate.figures=false"]
    simulate.run(compose(ov + ["sim.split=val"]))
    steps = read_parquet(root / "runs" / "ltc-ncp19-s0" / "simulate" / "steps.parquet")
    assert steps["episode"].nunique() == 2 and len(steps) == 2 * 29
    with pytest.raises(UserError, match="no episode has split 'test'"):
        simulate.run(compose(ov + ["sim.split=test", "overwrite=true"]))


@pytest.mark.parametrize("splits, driven", [
    (["train", "val", "train"], [1]),            # no test split: the val episodes
    (["train", "val", "test"], [2]),             # a test split: only it
])
def test_default_drives_held_out_episodes_never_training_ones(root, splits, driven):
    from synbench.io import write_parquet
    from synbench.sim.replay import replay_worlds

    images, cols = straight_recording(n=30, episodes=3)
    p = root / "rec" / "frames.parquet"
    write_frames(p, images, cols, {"camera": INTR})
    write_parquet(pd.DataFrame({"episode": [0, 1, 2], "split": splits}), p.with_name("episodes.parquet"))
    spec = next(replay_worlds(compose(["sim=replay", f"sim.path={p}", "sim.segment_seconds=10.0"]), (H, W), [0.0]))
    assert (spec.world.start // 30).tolist() == driven       # recorded episode of each segment (30 rows each)


def test_interleaved_episodes_are_refused(root):
    from synbench.sim.replay import replay_worlds

    images, cols = straight_recording(n=10, episodes=2)
    order = np.r_[0:5, 10:15, 5:10, 15:20]            # episode 0, 1, 0, 1
    cols = {k: (np.asarray(v)[order] if np.ndim(v) else v) for k, v in cols.items()}
    p = root / "frames.parquet"
    write_frames(p, images[order], cols, {"camera": INTR})
    with pytest.raises(UserError, match="episode 0: rows are not contiguous"):
        next(replay_worlds(compose(["sim=replay", f"sim.path={p}"]), (H, W), [0.0]))


def test_missing_poses_are_dead_reckoned_from_speed_and_curvature(tmp_path):
    from synbench.sim.replay import integrate_pose

    # a circle of radius 20 m driven at 8 m/s: the integrated pose lies on it, yaw = v kappa t
    t = np.arange(50) * DT
    x, y, yaw = integrate_pose(t, np.full(50, V), np.full(50, 0.05))
    np.testing.assert_allclose(yaw, V * 0.05 * t, atol=1e-12)
    np.testing.assert_allclose(np.hypot(x, y - 20.0), 20.0, atol=1e-9)
    images, cols = straight_recording(n=25, episodes=2)
    for c in ("x", "y", "yaw"):
        cols[c] = np.where(cols["episode"] == 1, np.nan, cols[c])      # episode 1 has no pose
    p = tmp_path / "frames.parquet"
    write_frames(p, images, cols, {"camera": INTR})
    _, df, _, dt = load_recording(p, (H, W))
    assert dt == pytest.approx(DT)
    np.testing.assert_allclose(df["x"], np.tile(V * np.arange(25) * DT, 2), atol=1e-9)  # straight: x = v t
    np.testing.assert_allclose(df[["y", "yaw"]], 0.0, atol=1e-12)
    with pytest.raises(UserError, match="pose_from"):
        load_recording(p, (H, W), "gps")
