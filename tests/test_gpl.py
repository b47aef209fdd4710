"""Guided Policy Learning: the recovery controller against the analytic damped return, labels
consistent with the controller, exact roadsim views, and `synbench augment` end to end."""
import numpy as np
import pytest
from omegaconf import OmegaConf

from synbench.config import compose
from synbench.data.gpl import drive_snippet, plan_snippets
from synbench.io import read_frames, read_parquet
from synbench.roadsim.expert import expert_command
from tests import fixtures_recordings as fx

GCFG = OmegaConf.create({"snippet_len": 32, "ratio": 1.0, "lateral_max_m": 1.0, "yaw_max_rad": 0.12,
                         "omega": 0.8, "zeta": 0.9})


def straight_reference(n, dt, v):
    t = np.arange(n) * dt
    return {"x": v * t, "y": np.zeros(n), "yaw": np.zeros(n), "curvature": np.zeros(n),
            "speed": np.full(n, v), "t": t}


def test_recovery_follows_the_damped_oscillator():
    """Small offsets on a straight path: d'' + 2 zeta omega d' + omega^2 d = 0, d(0) = d0, d'(0) = 0."""
    dt, v, d0, w, z = 0.005, 10.0, 0.01, 0.8, 0.9
    ref = straight_reference(1200, dt, v)
    sn = drive_snippet(ref, np.arange(1200), 0, d0, 0.0, 1000, w, z)
    t = sn.t
    wd = w * np.sqrt(1 - z ** 2)
    exact = d0 * np.exp(-z * w * t) * (np.cos(wd * t) + z * w / wd * np.sin(wd * t))
    assert len(t) == 1000 and t[-1] == pytest.approx(999 * dt)
    np.testing.assert_allclose(sn.d, exact, atol=0.02 * d0)
    assert abs(sn.d[-1]) < 0.2 * d0                  # it has come back most of the way in 5 s


def test_labels_are_the_controller_command():
    ref = straight_reference(200, 0.1, 8.0)
    ref["curvature"][:] = 0.004
    sn = drive_snippet(ref, np.arange(200), 10, 0.6, -0.05, 32, 0.8, 0.9)
    v = 8.0
    expect = 0.004 - (0.8 / v) ** 2 * sn.d - (2 * 0.9 * 0.8 / v) * sn.e
    np.testing.assert_allclose(sn.kappa, expect, rtol=1e-12)
    assert sn.d[0] == pytest.approx(0.6) and sn.e[0] == pytest.approx(-0.05)
    assert expert_command(0.0, 1.0, 0.0, 10.0, 1.0, 0.5) == pytest.approx(-0.01)


def test_plan_is_seeded_and_sized():
    rows = {0: np.arange(100), 1: np.arange(100, 400)}
    a, b = plan_snippets(rows, GCFG, 400, 0), plan_snippets(rows, GCFG, 400, 0)
    assert a == b and len(a) == round(400 / 32) and a != plan_snippets(rows, GCFG, 400, 1)
    for e, start, lat, yaw in a:
        assert 0 <= start <= len(rows[e]) - 32 and abs(lat) <= 1.0 and abs(yaw) <= 0.12


def ingest(root, source, path, *extra):
    from synbench.stages import ingest as ingest_stage
    # val_fraction=0: these recordings are seconds long, too short for a validation block
    cfg = compose([f"root={root}", f"source={source}", f"path={path}", "data.name=rec", "data.val_fraction=0", *extra])
    ingest_stage.run(cfg)
    return cfg


def test_augment_real_recording_doubles_with_synthesised_recovery(tmp_path):
    from synbench.stages import augment
    video = fx.video(tmp_path / "raw", n=64, label="curvature")
    ingest(tmp_path, "video", video, "data.size=[20,30]")
    cfg = compose([f"root={tmp_path}", "source=video", "data.name=rec", "augment.gpl.snippet_len=16",
                   "augment.gpl.lateral_max_m=1.0", "augment.gpl.yaw_max_rad=0.12",
                   "augment.photometric.enabled=false"])
    out = augment.run(cfg)
    assert out["views"] == "synthesize" and out["frames_in"] == 64
    images, df, meta = read_frames(tmp_path / "data" / "rec-aug" / "frames.parquet")
    eps = read_parquet(tmp_path / "data" / "rec-aug" / "episodes.parquet")
    assert out["frames_out"] == len(df) == images.shape[0] and 120 <= len(df) <= 136   # ~doubled
    assert set(eps["kind"]) == {"recorded", "gpl"} and meta["camera"]["fx"] > 0
    g = eps[eps["kind"] == "gpl"].iloc[0]
    rows = df[df["episode"] == g["episode"]]
    assert rows["lateral_offset"].iloc[0] == pytest.approx(g["lateral0_m"])
    # labels: the controller's law on the stored offsets; what is left is the feed-forward, the
    # recorded curvature 0.001 * frame of the reference frame, which advances one frame a step
    v = rows["speed"].to_numpy()
    ff = rows["curvature"].to_numpy() + (0.8 / v) ** 2 * rows["lateral_offset"].to_numpy() \
        + (2 * 0.9 * 0.8 / v) * rows["heading_error"].to_numpy()
    np.testing.assert_allclose(ff / 0.001, np.round(ff / 0.001), atol=1e-6)
    assert set(np.diff(np.round(ff / 0.001))) == {1.0}
    png = tmp_path / "results" / "figures" / "gpl_rec.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_augment_photometric_copies_keep_labels(tmp_path):
    from synbench.stages import augment
    video = fx.video(tmp_path / "raw", n=40)
    ingest(tmp_path, "video", video, "data.size=[20,30]")
    cfg = compose([f"root={tmp_path}", "source=video", "data.name=rec", "augment.gpl.enabled=false",
                   "augment.photometric.copies=1", "augment.seq_len=8"])
    augment.run(cfg)
    images, df, _ = read_frames(tmp_path / "data" / "rec-aug" / "frames.parquet")
    rec, cop = df[df["episode"] == 0], df[df["episode"] == 1]
    np.testing.assert_array_equal(rec["curvature"].to_numpy(), cop["curvature"].to_numpy())
    assert not np.array_equal(images[rec.index], images[cop.index])
    # refuses to overwrite, then overwrites identically (seeded)
    from synbench.errors import UserError
    with pytest.raises(UserError):
        augment.run(cfg)
    cfg2 = compose([f"root={tmp_path}", "source=video", "data.name=rec", "augment.gpl.enabled=false",
                    "augment.photometric.copies=1", "augment.seq_len=8", "overwrite=true"])
    augment.run(cfg2)
    again, _, _ = read_frames(tmp_path / "data" / "rec-aug" / "frames.parquet")
    assert np.array_equal(images, again)


def test_augment_sim_recording_renders_exact_views(tmp_path):
    from synbench.roadsim import Camera, make_roads, render_views
    from synbench.stages import augment
    small = ["experiment=smoke", "roadsim.dataset.train_episodes=1", "roadsim.dataset.val_episodes=1",
             "roadsim.dataset.frames=40", "roadsim.camera.height=16", "roadsim.camera.width=40"]
    ingest(tmp_path, "sim", "null", *small)
    cfg = compose([f"root={tmp_path}", "source=sim", "data.name=rec", "augment.gpl.snippet_len=10",
                   "augment.photometric.enabled=false", "augment.figure=false", *small])
    out = augment.run(cfg)
    assert out["views"] == "render" and out["gpl_snippets"] == 8
    images, df, meta = read_frames(tmp_path / "data" / "rec-aug" / "frames.parquet")
    eps = read_parquet(tmp_path / "data" / "rec-aug" / "episodes.parquet")
    g = eps[eps["kind"] == "gpl"].iloc[0]
    rows = df[df["episode"] == g["episode"]]
    rc = OmegaConf.create(meta["roadsim"])
    road = make_roads(rc, str(g["split"]), 1, int(g["road_seed"]), start=int(g["road_id"]))[0]
    k = rows.index[3]
    again = render_views([road], Camera.from_cfg(rc.camera), rows["x"].loc[[k]].to_numpy(),
                         rows["y"].loc[[k]].to_numpy(), rows["yaw"].loc[[k]].to_numpy(), str(g["season"]), rc)
    assert np.array_equal(images[k], again[0])
