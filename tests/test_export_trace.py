"""export-trace: a frames dataset -> VISTA trace folders, read back by the vista reader (and VISTA)."""
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from synbench.config import compose
from synbench.data.sources import get_reader
from synbench.data.vista_trace import ground_normal, quaternion_for_pitch, read_params
from synbench.errors import UserError
from synbench.io import write_frames, write_parquet
from tests import fixtures_recordings as fx

INTR = {"fx": 60.0, "fy": 60.0, "cx": 30.0, "cy": 20.0, "height_m": 1.4, "pitch_rad": 0.1047}


def crafted_dataset(root, n=(12, 9), dt=0.1):
    """data/rec/ with two episodes of flat frames, known speed and curvature."""
    imgs, cols = [], {k: [] for k in ("episode", "frame", "t", "curvature", "speed")}
    for e, m in enumerate(n):
        for i in range(m):
            imgs.append(fx.frame(i + 3 * e))
            cols["episode"].append(e), cols["frame"].append(i), cols["t"].append(i * dt)
            cols["curvature"].append(0.002 * (i - 4) + 0.01 * e), cols["speed"].append(11.0 + 0.1 * i)
    N = len(imgs)
    cols = {k: np.asarray(v) for k, v in cols.items()}
    cols.update({k: np.zeros(N) for k in ("x", "y", "yaw", "lateral_offset", "heading_error")})
    cols["season"] = "summer"
    d = root / "data" / "rec"
    write_frames(d / "frames.parquet", np.stack(imgs), cols, {"camera": INTR})
    import pandas as pd
    write_parquet(pd.DataFrame({"episode": [0, 1], "split": ["train", "val"], "n_frames": list(n),
                                "season": "summer", "source": "sim"}), d / "episodes.parquet")
    return cols


def test_export_and_read_back(tmp_path):
    from synbench.stages import export_trace
    cols = crafted_dataset(tmp_path)
    out = export_trace.run(compose([f"root={tmp_path}", "data.name=rec"]))
    assert out["episodes"] == 2 and out["frames"] == 21
    trace = tmp_path / "data" / "rec-vista" / "episode_0001"
    # the layout VISTA reads: contiguous frame numbers, gap-free times, 7-column imu with yaw rate in column 6
    lines = (trace / "camera_front.csv").read_text().splitlines()
    assert lines[0] == "frame_num,timestamp"
    nums = [int(l.split(",")[0]) for l in lines[1:]]
    times = np.array([float(l.split(",")[1]) for l in lines[1:]])
    assert nums == list(range(9)) and np.allclose(np.diff(times), 0.1)
    imu = np.loadtxt(trace / "imu.csv", delimiter=",")
    sel = cols["episode"] == 1
    assert imu.shape == (9, 7)
    np.testing.assert_allclose(imu[:, 6], cols["curvature"][sel] * cols["speed"][sel], rtol=1e-6)
    # params.xml: comma-separated vectors, values VISTA's parser turns back into our camera
    cam = ET.parse(trace / "params.xml").getroot().find("sensors/camera")
    props = {p.get("name"): p.get("value") for p in cam.findall("property")}
    assert "," in props["quaternion"] and "," in props["position"] and " " not in props["quaternion"]
    p = read_params(trace / "params.xml")
    for k in INTR:
        assert p[k] == pytest.approx(INTR[k], abs=1e-6)
    # read back with the vista reader: same frames (MJPG is lossy: a few levels), labels, speed
    rec = get_reader("vista")(compose(["source=vista", f"path={trace}", "data.size=null"]))
    assert rec.images.shape == (9, fx.H, fx.W, 3)
    ref = np.stack([fx.frame(i + 3) for i in range(9)]).astype(int)
    assert np.abs(rec.images.astype(int) - ref).mean() < 3
    np.testing.assert_allclose(rec.columns["curvature"], cols["curvature"][sel], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(rec.columns["speed"], cols["speed"][sel], rtol=1e-6)
    with pytest.raises(UserError):     # a second export refuses to overwrite
        export_trace.run(compose([f"root={tmp_path}", "data.name=rec"]))


def test_export_selects_split_and_refuses_gaps(tmp_path):
    from synbench.stages import export_trace
    crafted_dataset(tmp_path)
    out = export_trace.run(compose([f"root={tmp_path}", "data.name=rec", "data.trace.split=val"]))
    assert out["episodes"] == 1
    crafted_dataset(tmp_path / "b", dt=0.25)
    with pytest.raises(UserError) as e:
        export_trace.run(compose([f"root={tmp_path / 'b'}", "data.name=rec"]))
    assert "0.2 s" in str(e.value)


def test_lossless_codec_round_trip_is_exact(tmp_path):
    from synbench.stages import export_trace
    crafted_dataset(tmp_path)
    export_trace.run(compose([f"root={tmp_path}", "data.name=rec", "data.trace.codec=FFV1"]))
    rec = get_reader("vista")(compose(["source=vista", f"path={tmp_path / 'data' / 'rec-vista' / 'episode_0000'}",
                                       "data.size=null"]))
    assert np.array_equal(rec.images, np.stack([fx.frame(i) for i in range(12)]))


def test_vista_quaternion_gives_the_pitched_ground_normal():
    for pitch in (0.0, 0.05, 0.1047):
        n = ground_normal(np.array(quaternion_for_pitch(pitch)))
        np.testing.assert_allclose(n, [0.0, np.cos(pitch), np.sin(pitch)], atol=1e-12)


def test_vista_itself_loads_the_trace(tmp_path):
    from tests.test_vista_real import _vista

    vista = _vista()    # skip (fail under CI) with the reason where VISTA or ffmpeg is missing
    from synbench.stages import export_trace
    crafted_dataset(tmp_path, n=(40, 30))
    export_trace.run(compose([f"root={tmp_path}", "data.name=rec"]))
    world = vista.World([str(tmp_path / "data" / "rec-vista" / "episode_0000")], {"road_width": 4})
    car = world.spawn_agent({"length": 5.0, "width": 2.0, "wheel_base": 2.78, "steering_ratio": 14.7})
    cam = car.spawn_camera({"name": "camera_front", "size": (fx.H, fx.W)})
    from synbench.sim.vista_adapter import _RENDERERS
    _RENDERERS.append(cam.view_synthesis._renderer)   # freed, pyrender's EGL clean-up would end later tests' renders
    world.reset()
    assert car.observations["camera_front"].shape[:2] == (fx.H, fx.W)


def test_roadsim_recording_is_exported_with_a_rendered_margin(tmp_path):
    """A roadsim recording's trace is a wider camera at the same focal length: its centre is the recorded
    frame bit for bit (FFV1), its margin view_margin's for data.trace.margin, synbench_view.json says where the
    recorded frame is; frames that are not roadsim's renders at their poses get no margin but an error."""
    import cv2

    from synbench.data.synthesis import view_margin
    from synbench.data.vista_trace import read_view
    from synbench.io import read_frames
    from synbench.stages import export_trace, ingest
    base = ["experiment=smoke", "roadsim.dataset.train_episodes=1", "roadsim.dataset.val_episodes=1",
            "roadsim.dataset.frames=30", f"root={tmp_path}"]
    ingest.run(compose(base))
    out = export_trace.run(compose(base + ["data.name=sim-summer", "data.trace.codec=FFV1"]))
    images, df, meta = read_frames(tmp_path / "data" / "sim-summer" / "frames.parquet")
    h, w = images.shape[1:3]
    speed_step = max(np.max(g["speed"].to_numpy()[:-1] * np.diff(g["t"].to_numpy())) for _, g in df.groupby("episode"))
    mv, mh = view_margin(meta["camera"], h, w, 1.5, 0.15, speed_step / 2)
    assert out["margin_px"] == [mv, mh] and mh > 0 and mv > 0
    trace = tmp_path / "data" / "sim-summer-vista" / "episode_0001"
    p = read_params(trace / "params.xml")
    assert (p["height"], p["width"]) == (h + 2 * mv, w + 2 * mh) and p["fx"] == pytest.approx(meta["camera"]["fx"])
    assert read_view(trace, (p["height"], p["width"])) == (mh, mv, mh + w, mv + h)
    cap = cv2.VideoCapture(str(trace / "camera_front.avi"))
    got = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        got.append(f[mv:mv + h, mh:mh + w, ::-1])
    assert np.array_equal(np.stack(got), images[df["episode"].to_numpy() == 1])
    # read back as a recording: the recorded frames, not the margin (synbench_view.json's box is the crop)
    rec = get_reader("vista")(compose(["source=vista", f"path={trace}", "data.size=null"]))
    assert np.array_equal(rec.images, images[df["episode"].to_numpy() == 1])
    assert rec.meta["camera"]["cx"] == pytest.approx(meta["camera"]["cx"]) and "synbench_view.json" in rec.meta["report"]["view"]
    # an edited frame: no margin can be rendered around it
    edited = images.copy()
    edited[5, 0, 0] ^= 1
    write_frames(tmp_path / "data" / "sim-summer" / "frames.parquet", edited,
                 {k: df[k].to_numpy() for k in df.columns}, meta)
    with pytest.raises(UserError, match="episode 0, frame 5: the recorded frame is not roadsim's render"):
        export_trace.run(compose(base + ["data.name=sim-summer", f"data.trace.out={tmp_path / 'b'}"]))
    assert not (tmp_path / "b").exists()
    out = export_trace.run(compose(base + ["data.name=sim-summer", f"data.trace.out={tmp_path / 'b'}",
                                           "data.trace.margin=null"]))
    assert out["margin_px"] is None and not (tmp_path / "b" / "episode_0000" / "synbench_view.json").exists()
