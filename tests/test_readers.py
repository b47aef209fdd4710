"""Each reader on a crafted recording of its real layout: frames, curvature, speed, episodes, intrinsics."""
import math

import numpy as np
import pytest

from synbench.config import compose
from synbench.data.readers_common import curvature_from_steering, intrinsics_after, steering_from_curvature
from synbench.data.sources import get_reader
from synbench.data.validate import validate_recording
from synbench.errors import UserError
from tests import fixtures_recordings as fx

L, S = 2.78, 14.7


def cfg_for(source, path, *extra):
    return compose([f"source={source}", f"path={path}", "data.size=null", *extra])


def read(source, path, *extra):
    rec = get_reader(source)(cfg_for(source, path, *extra))
    validate_recording(rec)
    return rec


def red(rec):
    """The frame index each stored frame encodes (R channel = 10 + 20 i)."""
    return np.rint((rec.images[:, :, :, 0].mean(axis=(1, 2)) - 10) / 20).astype(int)


def test_steering_curvature_inverse_pair():
    kappa = np.array([-0.05, -0.01, 0.0, 0.003, 0.08])
    alpha = steering_from_curvature(kappa, L, S)
    np.testing.assert_allclose(alpha, S * np.arctan(L * kappa))
    np.testing.assert_allclose(curvature_from_steering(alpha, L, S), kappa, rtol=1e-12, atol=1e-15)
    # one by hand: a quarter-turn of the steering wheel
    assert curvature_from_steering(math.pi / 2, L, S) == pytest.approx(math.tan(math.pi / 2 / S) / L)


@pytest.mark.parametrize("header", [True, False])
def test_udacity_driving_log(tmp_path, header):
    fx.driving_log(tmp_path, n=6, header=header)
    rec = read("udacity", tmp_path)
    assert rec.images.shape == (6, fx.H, fx.W, 3)
    assert list(red(rec)) == list(range(6))
    steering = 0.1 * (np.arange(6) - 2)
    alpha = -steering * math.radians(25) * S          # + steering is a right turn; 25 deg road wheel
    np.testing.assert_allclose(rec.columns["curvature"], np.tan(alpha / S) / L, rtol=1e-3)
    np.testing.assert_allclose(rec.columns["speed"], 20 * 0.44704)
    np.testing.assert_allclose(rec.columns["t"], np.arange(6) * 0.1, atol=1e-6)   # from the image names
    assert list(rec.columns["frame"]) == list(range(6)) and len(rec.episodes) == 1


def test_udacity_left_camera_and_interpolated(tmp_path):
    fx.interpolated(tmp_path, n=6)
    rec = read("udacity", tmp_path, "data.udacity.camera=left")
    assert rec.images.shape[0] == 6
    angle = 0.5 * (np.arange(6) - 2)
    np.testing.assert_allclose(rec.columns["curvature"], np.tan(angle / S) / L, rtol=1e-12)
    np.testing.assert_allclose(rec.columns["t"], np.arange(6) * 0.05, atol=1e-6)
    np.testing.assert_allclose(rec.columns["speed"], 8.0)


def test_crop_resize_and_intrinsics(tmp_path):
    fx.driving_log(tmp_path, n=3)
    # crop the left half (blue 30), resize to 10 x 15
    rec = read("udacity", tmp_path, "data.crop=[0,0,30,40]", "data.size=[10,15]")
    assert rec.images.shape == (3, 10, 15, 3)
    assert abs(int(np.median(rec.images[..., 2])) - 30) <= 3
    intr = rec.meta["camera"]
    f = (fx.W / 2) / math.tan(math.radians(30))       # hfov 60 deg on the raw 60-px width
    assert intr["fx"] == pytest.approx(f * 15 / 30) and intr["fy"] == pytest.approx(f * 10 / 40)
    # the raw principal point (30, 20) is the crop's right edge and its centre row
    assert intr["cx"] == pytest.approx(15.0) and intr["cy"] == pytest.approx(5.0)


def test_intrinsics_after_pixel_centres():
    # cropping x 1..5 then halving: the raw point (3, 2.5) lands at ((3 - 1) / 2, 2.5 / 2)
    out = intrinsics_after({"fx": 4.0, "fy": 4.0, "cx": 3.0, "cy": 2.5, "height_m": 1, "pitch_rad": 0}, (1, 0, 5, 4), (2, 2))
    assert out["cx"] == pytest.approx(1.0) and out["cy"] == pytest.approx(1.25) and out["fx"] == 2.0


@pytest.mark.parametrize("label, expected", [
    ("curvature", lambda i: 0.001 * i),
    ("steering_angle", lambda i: np.tan(0.2 * i / S) / L),
    ("yaw_rate", lambda i: 0.01 * i / 10.0),
])
def test_video_reader(tmp_path, label, expected):
    path = fx.video(tmp_path, n=8, label=label)
    rec = read("video", path)
    i = np.arange(8)
    np.testing.assert_allclose(rec.columns["curvature"], expected(i), rtol=1e-9, atol=1e-15)
    assert list(red(rec)) == list(range(8))
    np.testing.assert_allclose(rec.columns["t"], i / fx.FPS)


def test_vista_reader_round_trip(tmp_path):
    fx.vista_trace(tmp_path, n=8, kappa=0.01, speed=10.0)
    rec = read("vista", tmp_path)
    assert rec.images.shape == (8, fx.H, fx.W, 3) and list(red(rec)) == list(range(8))
    np.testing.assert_allclose(rec.columns["curvature"], 0.01 * (1 + 0.1 * np.arange(8)), rtol=1e-6)
    np.testing.assert_allclose(rec.columns["speed"], 10.0)
    intr = rec.meta["camera"]
    assert intr["fx"] == pytest.approx(52.0) and intr["height_m"] == pytest.approx(1.4)
    assert intr["pitch_rad"] == pytest.approx(0.05, abs=1e-9)


def test_vista_drops_slow_frames_like_vista(tmp_path):
    fx.vista_trace(tmp_path, n=8, speed=2.0)       # below VISTA's 2.5 m/s
    with pytest.raises(UserError) as e:
        read("vista", tmp_path)
    assert "empty recording" in str(e.value)


def test_vista_dropped_frames_are_counted_for_the_summary(tmp_path):
    fx.vista_trace(tmp_path, n=8, kappa=0.3)       # curvature 0.3 (1 + 0.1 i) >= 1/3 from frame 2 on
    rec = read("vista", tmp_path)
    assert rec.images.shape[0] == 2
    d = rec.meta["report"]["dropped"]
    assert d["count"] == 6 and d["first_rows"] == [4, 5, 6, 7, 8] and "max_curvature" in d["why"]


def test_ncp_h5_reader_and_lineage_crop(tmp_path):
    path = fx.ncp_h5(tmp_path / "a.h5", n=6)
    rec = read("ncp_h5", path)
    np.testing.assert_allclose(rec.columns["curvature"], 0.002 * np.arange(6))
    assert list(red(rec)) == list(range(6))
    # the NCP-2020 preset on a full-size (1208 x 1920) frame: crop 920 x 360 -> 200 x 78
    big = fx.ncp_h5(tmp_path / "big" / "b.h5", n=2, h=1208, w=1920)
    rec = get_reader("ncp_h5")(compose(["source=ncp_h5", f"path={big}", "data=ncp2020"]))
    assert rec.images.shape == (2, 78, 200, 3)


def test_ncp_h5_folder_is_one_episode_per_file(tmp_path):
    fx.ncp_h5(tmp_path / "a.h5", n=4)
    fx.ncp_h5(tmp_path / "b.h5", n=3)
    rec = read("ncp_h5", tmp_path, "data.val_fraction=0.5")
    assert rec.images.shape[0] == 7 and list(rec.episodes["n_frames"]) == [4, 3]
    assert sorted(rec.episodes["split"]) == ["train", "val"]


def test_episodes_split_at_gaps(tmp_path):
    path = fx.video(tmp_path, n=8)
    csv = path.with_suffix(".csv")
    lines = csv.read_text().splitlines()
    lines[5:] = [f"{float(l.split(',')[0]) + 10:.3f}," + ",".join(l.split(",")[1:]) for l in lines[5:]]
    csv.write_text("\n".join(lines) + "\n")
    rec = read("video", path)
    assert list(rec.columns["episode"]) == [0] * 4 + [1] * 4
    assert list(rec.columns["frame"]) == [0, 1, 2, 3, 0, 1, 2, 3]
    assert rec.columns["t"][4] == 0.0


# ------------------------------------------------------------------ blocks, guard, reports (issue 19)
def long_video(tmp_path, n, speed=None):
    """fx.video at 10 fps with n frames; speed: {row index: value} edits of the speed column."""
    path = fx.video(tmp_path, n=n)
    if speed:
        csv = path.with_suffix(".csv")
        lines = csv.read_text().splitlines()
        for i, v in speed.items():
            t, _, k = lines[1 + i].split(",")
            lines[1 + i] = f"{t},{v},{k}"
        csv.write_text("\n".join(lines) + "\n")
    return path


def test_one_drive_is_cut_into_blocks_whole_blocks_to_val_with_guard(tmp_path):
    rec = read("video", long_video(tmp_path, 300), "data.block_s=10", "data.guard_s=1")   # 30 s: 3 blocks
    eps = rec.episodes
    split = eps.set_index("episode")["split"].loc[rec.columns["episode"]].to_numpy()
    t = eps.set_index("episode")["drive_t_s"].loc[rec.columns["episode"]].to_numpy() + rec.columns["t"]
    np.testing.assert_allclose(t, np.arange(300) / 10, atol=1e-9)          # episodes in time order, none dropped
    val = np.flatnonzero(split == "val")
    assert len(val) == 100 and val[0] % 100 == 0 and np.all(np.diff(val) == 1)    # one whole block
    guard = np.flatnonzero(split == "guard")
    assert len(guard) in (10, 20) and np.abs(t[split == "train"][:, None] - t[val][None, :]).min() > 1.0
    assert set(eps["split"]) == {"train", "val", "guard"} and rec.meta["split"]["blocks"] == 3


def test_drives_shorter_than_a_block_split_as_whole_episodes(tmp_path):
    """A drive shorter than data.block_s is one block: the split of whole drives, as before blocks."""
    fx.ncp_h5(tmp_path / "a.h5", n=4)
    fx.ncp_h5(tmp_path / "b.h5", n=3)
    a = read("ncp_h5", tmp_path, "data.val_fraction=0.5")
    b = read("ncp_h5", tmp_path, "data.val_fraction=0.5", "data.block_s=null")
    assert a.episodes[["episode", "split", "n_frames"]].equals(b.episodes[["episode", "split", "n_frames"]])


@pytest.mark.parametrize("bad, needle", [("data.block_s=0", "data.block_s=0.0 must be > 0"),
                                         ("data.guard_s=20", "data.guard_s=20.0 must be >= 0 and < data.block_s / 2")])
def test_bad_block_keys_are_named(tmp_path, bad, needle):
    with pytest.raises(UserError, match=needle.replace(".", r"\.").replace("(", r"\(")):
        read("video", fx.video(tmp_path, n=8), bad)


def test_nonpositive_speeds_are_kept_and_reported_with_rows(tmp_path):
    rec = read("video", long_video(tmp_path, 8, {2: 0.0, 5: -1.5}))
    np.testing.assert_allclose(rec.columns["speed"][[2, 5]], [0.0, -1.5])          # kept as recorded
    assert rec.meta["report"]["nonpositive_speed"] == {"count": 2, "first_rows": [4, 7]}   # file rows (header = 1)


def gray_at(folder, i):
    from PIL import Image
    p = sorted((folder / "IMG").glob("center_*.jpg"))[i]
    Image.fromarray(fx.frame(i)[:, :, 0]).save(p)      # mode L


def test_grayscale_frame_in_colour_recording_is_refused_naming_the_row(tmp_path):
    fx.driving_log(tmp_path, n=6)
    gray_at(tmp_path, 3)
    with pytest.raises(UserError, match=r"driving_log\.csv: row 5: frame is grayscale.*data\.allow_gray=true"):
        read("udacity", tmp_path)


def test_grayscale_frame_converted_and_counted_with_allow_gray(tmp_path):
    fx.driving_log(tmp_path, n=6)
    gray_at(tmp_path, 3)
    rec = read("udacity", tmp_path, "data.allow_gray=true")
    g = rec.images[3].astype(int)
    assert (g[..., 0] == g[..., 1]).all() and (g[..., 1] == g[..., 2]).all()
    assert rec.meta["report"]["gray_converted"]["count"] == 1 and "row 5" in rec.meta["report"]["gray_converted"]["first"][0]
