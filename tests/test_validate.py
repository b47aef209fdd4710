"""Every listed bad input is refused with one line naming the file and row/column; the CLI exits 2
and writes nothing."""
import numpy as np
import pandas as pd
import pytest

from synbench.config import compose
from synbench.data.recording import Recording
from synbench.data.sources import get_reader
from synbench.data.validate import validate_recording
from synbench.errors import UserError
from tests import fixtures_recordings as fx
from tests.conftest import run_cli


def refuse(source, path, *needles, extra=()):
    cfg = compose([f"source={source}", f"path={path}", "data.size=null", *extra])
    with pytest.raises(UserError) as e:
        validate_recording(get_reader(source)(cfg))
    msg = str(e.value)
    assert "\n" not in msg
    for n in needles:
        assert n in msg, msg
    return msg


def centre_image(folder, i):
    return sorted((folder / "IMG").glob("center_*.jpg"))[i]


# ----------------------------------------------------------------------------------------- images
def test_unreadable_image(tmp_path):
    fx.driving_log(tmp_path, n=4)
    img = centre_image(tmp_path, 2)
    img.write_bytes(b"this is not a jpeg")
    refuse("udacity", tmp_path, "driving_log.csv", "row 4", img.name, "unreadable or truncated")


def test_truncated_image(tmp_path):
    fx.driving_log(tmp_path, n=4)
    img = centre_image(tmp_path, 1)
    img.write_bytes(img.read_bytes()[: len(img.read_bytes()) // 2])
    refuse("udacity", tmp_path, "row 3", img.name, "truncated")


def test_missing_image_file(tmp_path):
    fx.interpolated(tmp_path, n=4)
    sorted((tmp_path / "center").glob("*.jpg"))[0].unlink()
    refuse("udacity", tmp_path, "interpolated.csv", "row 2", "does not exist")


def test_mixed_image_sizes(tmp_path):
    fx.driving_log(tmp_path, n=4)
    fx.save_jpeg(centre_image(tmp_path, 3), fx.frame(3, h=fx.H + 2))
    refuse("udacity", tmp_path, "row 5", "mixed image sizes", "60x42", "60x40")


def test_truncated_video(tmp_path):
    path = fx.video(tmp_path, n=6)
    csv = path.with_suffix(".csv")
    csv.write_text(csv.read_text() + "0.6,10.0,0.006\n0.7,10.0,0.007\n")
    refuse("video", path, "drive.avi", "frame 6", "truncated")


def test_truncated_h5(tmp_path):
    path = fx.ncp_h5(tmp_path / "a.h5", n=6)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])
    refuse("ncp_h5", path, "a.h5")


# ----------------------------------------------------------------------------------------- tables
@pytest.mark.parametrize("layout, drop, file", [("driving_log", "speed", "driving_log.csv"),
                                                ("interpolated", "angle", "interpolated.csv")])
def test_missing_column(tmp_path, layout, drop, file):
    getattr(fx, layout)(tmp_path, n=3)
    df = pd.read_csv(tmp_path / file, skipinitialspace=True)
    df.drop(columns=[drop]).to_csv(tmp_path / file, index=False)
    refuse("udacity", tmp_path, file, f"missing column {drop!r}")


def test_missing_label_column_video(tmp_path):
    path = fx.video(tmp_path, n=4)
    csv = path.with_suffix(".csv")
    csv.write_text("\n".join(l.rsplit(",", 1)[0] for l in csv.read_text().splitlines()) + "\n")
    refuse("video", path, "drive.csv", "missing column", "curvature")


def test_missing_h5_dataset(tmp_path):
    import h5py
    path = fx.ncp_h5(tmp_path / "a.h5", n=3)
    with h5py.File(path, "a") as f:
        del f["inverse_r"]
    refuse("ncp_h5", path, "a.h5", "missing dataset 'inverse_r'")


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "abc"])
def test_nan_or_inf_label(tmp_path, value):
    path = fx.video(tmp_path, n=5)
    csv = path.with_suffix(".csv")
    lines = csv.read_text().splitlines()
    lines[3] = lines[3].rsplit(",", 1)[0] + f",{value}"
    csv.write_text("\n".join(lines) + "\n")
    refuse("video", path, "drive.csv", "row 4", "'curvature'")


def test_nan_steering_in_driving_log(tmp_path):
    fx.driving_log(tmp_path, n=4, header=False)
    csv = tmp_path / "driving_log.csv"
    lines = csv.read_text().splitlines()
    parts = lines[2].split(",")
    parts[3] = " nan"
    lines[2] = ",".join(parts)
    csv.write_text("\n".join(lines) + "\n")
    refuse("udacity", tmp_path, "row 3", "'steering'")      # no header: row 3 is the third frame


def test_nan_in_h5(tmp_path):
    import h5py
    path = fx.ncp_h5(tmp_path / "a.h5", n=5)
    with h5py.File(path, "a") as f:
        f["inverse_r"][2] = np.inf
    refuse("ncp_h5", path, "inverse_r", "index 2")


def test_timestamps_out_of_order(tmp_path):
    path = fx.video(tmp_path, n=5)
    csv = path.with_suffix(".csv")
    lines = csv.read_text().splitlines()
    lines[3], lines[4] = lines[4], lines[3]
    csv.write_text("\n".join(lines) + "\n")
    refuse("video", path, "drive.csv", "row 4", "out of order")


def test_duplicate_timestamp(tmp_path):
    path = fx.video(tmp_path, n=5)
    csv = path.with_suffix(".csv")
    lines = csv.read_text().splitlines()
    lines[3] = lines[2].split(",")[0] + "," + lines[3].split(",", 1)[1]
    csv.write_text("\n".join(lines) + "\n")
    refuse("video", path, "row 4", "duplicate frame")


def test_duplicate_image_row(tmp_path):
    fx.driving_log(tmp_path, n=4)
    csv = tmp_path / "driving_log.csv"
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join(lines + [lines[2]]) + "\n")
    refuse("udacity", tmp_path, "row 6", "duplicate frame", "row 3")


def test_duplicate_vista_frame_num(tmp_path):
    fx.vista_trace(tmp_path, n=5)
    csv = tmp_path / "camera_front.csv"
    lines = csv.read_text().splitlines()
    lines[3] = "1," + lines[3].split(",")[1]
    csv.write_text("\n".join(lines) + "\n")
    refuse("vista", tmp_path, "camera_front.csv", "row 4", "duplicate frame")


@pytest.mark.parametrize("content", ["", "timestamp,speed,curvature\n"])
def test_empty_recording(tmp_path, content):
    path = fx.video(tmp_path, n=3)
    path.with_suffix(".csv").write_text(content)
    refuse("video", path, "drive.csv", "empty")


def test_empty_interpolated_camera(tmp_path):
    fx.interpolated(tmp_path, n=3)
    refuse("udacity", tmp_path, "empty recording", "right_camera", extra=["data.udacity.camera=right"])


def test_unknown_source():
    with pytest.raises(UserError) as e:
        get_reader("rosbag")
    assert "unknown source 'rosbag'" in str(e.value) and "udacity" in str(e.value)


# ------------------------------------------------------------------ the assembled recording itself
def good_recording(n=6):
    cols = {"episode": np.zeros(n, np.int32), "frame": np.arange(n, dtype=np.int32), "t": np.arange(n) * 0.1,
            "curvature": np.zeros(n), "speed": np.full(n, 5.0), "x": np.full(n, np.nan), "y": np.full(n, np.nan),
            "yaw": np.full(n, np.nan), "lateral_offset": np.full(n, np.nan), "heading_error": np.full(n, np.nan),
            "season": "other"}
    eps = pd.DataFrame([{"episode": 0, "split": "train", "n_frames": n, "season": "other", "source": "video",
                         "road_id": -1, "length_m": 2.5}])
    return Recording(np.zeros((n, 4, 5, 3), np.uint8), cols, eps, {}, "rec.avi")


@pytest.mark.parametrize("mutate, needle", [
    (lambda r: r.columns.__setitem__("curvature", np.array([0, 0, np.nan, 0, 0, 0.0])), "frame 2"),
    (lambda r: r.columns.__setitem__("speed", np.array([0, 0, 0, np.inf, 0, 0.0])), "'speed'"),
    (lambda r: r.columns["t"].__setitem__(4, 0.1), "out of order"),
    (lambda r: r.columns["t"].__setitem__(4, r.columns["t"][3]), "duplicate frame"),
    (lambda r: r.columns["frame"].__setitem__(5, 4), "duplicate frame"),
    (lambda r: r.columns.pop("yaw"), "missing column 'yaw'"),
    (lambda r: setattr(r, "images", np.zeros((0, 4, 5, 3), np.uint8)), "empty recording"),
    (lambda r: setattr(r, "images", np.zeros((6, 4, 5), np.uint8)), "uint8 (N, H, W, 3)"),
    (lambda r: r.episodes.__setitem__("n_frames", 5), "episodes table says 5"),
])
def test_validate_recording_refuses(mutate, needle):
    rec = good_recording()
    validate_recording(rec)                     # the unmutated one passes
    mutate(rec)
    with pytest.raises(UserError) as e:
        validate_recording(rec)
    assert needle in str(e.value) and "rec.avi" in str(e.value)


# ----------------------------------------------------------------------------------------- CLI
def test_cli_bad_recording_exit_2_nothing_written(tmp_path):
    rec = tmp_path / "rec"
    fx.driving_log(rec, n=4)
    centre_image(rec, 2).write_bytes(b"junk")
    out = tmp_path / "out"
    r = run_cli("ingest", "source=udacity", f"path={rec}", f"root={out}", "data.size=[20,30]")
    assert r.returncode == 2, r.stderr
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and "row 4" in lines[0]
    assert not (out / "data").exists() or not any((out / "data").rglob("*.parquet"))


def test_cli_unknown_source_exit_2(tmp_path):
    r = run_cli("ingest", "source=rosbag", f"root={tmp_path}")
    assert r.returncode == 2 and "source" in r.stderr
    assert not any(tmp_path.rglob("*.parquet"))


def test_cli_ingest_writes_frames(tmp_path):
    rec = tmp_path / "rec"
    fx.driving_log(rec, n=5)
    r = run_cli("ingest", "source=udacity", f"path={rec}", f"root={tmp_path}", "data.name=ud", "data.size=[20,30]",
                "data.val_fraction=0", "--json")
    assert r.returncode == 0, r.stderr
    from synbench.io import read_frames
    images, df, meta = read_frames(tmp_path / "data" / "ud" / "frames.parquet")
    assert images.shape == (5, 20, 30, 3) and meta["camera"]["height_m"] == 1.4
    assert (tmp_path / "data" / "ud" / "episodes.parquet").is_file()


# ------------------------------------------------------- the same failures in the other layouts
def _edit_line(path, i, fn):
    lines = path.read_text().splitlines()
    lines[i] = fn(lines[i])
    path.write_text("\n".join(lines) + "\n")


def _swap(path, i, j):
    lines = path.read_text().splitlines()
    lines[i], lines[j] = lines[j], lines[i]
    path.write_text("\n".join(lines) + "\n")


def test_out_of_order_interpolated(tmp_path):
    fx.interpolated(tmp_path, n=4)
    _swap(tmp_path / "interpolated.csv", 3, 5)          # centre rows of frames 1 and 2
    refuse("udacity", tmp_path, "interpolated.csv", "row 6:", "out of order", "on row 4")


def test_out_of_order_driving_log(tmp_path):
    fx.driving_log(tmp_path, n=4, header=False)
    _swap(tmp_path / "driving_log.csv", 1, 2)
    refuse("udacity", tmp_path, "row 3:", "out of order")


def test_out_of_order_vista(tmp_path):
    fx.vista_trace(tmp_path, n=5)
    _edit_line(tmp_path / "camera_front.csv", 3, lambda l: l.split(",")[0] + ",99.0")
    refuse("vista", tmp_path, "camera_front.csv", "row 4:", "out of order", "99 < 100.1")


def test_out_of_order_h5(tmp_path):
    import h5py
    path = fx.ncp_h5(tmp_path / "a.h5", n=5)
    with h5py.File(path, "a") as f:
        f["timestamp"][3] = 1.0
    refuse("ncp_h5", path, "timestamp", "index 3", "out of order")


@pytest.mark.parametrize("file, col", [("speed.csv", 1), ("imu.csv", 6)])
def test_nan_in_vista_series(tmp_path, file, col):
    fx.vista_trace(tmp_path, n=5)

    def put_nan(line):
        parts = line.split(",")
        parts[col] = "nan"
        return ",".join(parts)
    _edit_line(tmp_path / file, 2, put_nan)
    refuse("vista", tmp_path, file, "row 3", f"column {col}")


def test_missing_column_vista(tmp_path):
    fx.vista_trace(tmp_path, n=5)
    csv = tmp_path / "camera_front.csv"
    csv.write_text(csv.read_text().replace("frame_num,timestamp", "frame,timestamp"))
    refuse("vista", tmp_path, "camera_front.csv", "missing column 'frame_num'")


def test_truncated_vista_video(tmp_path):
    fx.vista_trace(tmp_path, n=6)
    avi = tmp_path / "camera_front.avi"
    avi.write_bytes(avi.read_bytes()[: avi.stat().st_size // 2])
    refuse("vista", tmp_path, "camera_front.avi", "truncated")


def test_unreadable_video(tmp_path):
    path = fx.video(tmp_path, n=4)
    path.write_bytes(b"not a video at all")
    refuse("video", path, "drive.avi")


@pytest.mark.parametrize("layout", ["driving_log", "vista", "h5"])
def test_empty_in_each_layout(tmp_path, layout):
    if layout == "driving_log":
        (tmp_path / "driving_log.csv").write_text("center,left,right,steering,throttle,brake,speed\n")
        refuse("udacity", tmp_path, "driving_log.csv", "empty")
    elif layout == "vista":
        fx.vista_trace(tmp_path, n=3)
        (tmp_path / "camera_front.csv").write_text("frame_num,timestamp\n")
        refuse("vista", tmp_path, "camera_front.csv", "empty")
    else:
        import h5py
        with h5py.File(tmp_path / "a.h5", "w") as f:
            f["camera_front"] = np.zeros((0, 4, 4, 3), np.uint8)
            f["timestamp"] = np.zeros(0)
            f["inverse_r"] = np.zeros(0)
        refuse("ncp_h5", tmp_path / "a.h5", "empty")


def test_mixed_sizes_interpolated(tmp_path):
    fx.interpolated(tmp_path, n=3)
    img = sorted((tmp_path / "center").glob("*.jpg"))[2]
    fx.save_jpeg(img, fx.frame(2, w=fx.W - 4))
    refuse("udacity", tmp_path, "interpolated.csv", "row 6", "mixed image sizes")


def test_missing_path_and_bad_crop(tmp_path):
    refuse("video", tmp_path / "nope.avi", "no such file")
    path = fx.video(tmp_path, n=3)
    refuse("video", path, "data.crop", "does not fit", extra=["data.crop=[0,0,100,10]"])


# ------------------------------------------------------------ a recording too short to hold out
def test_ingest_refuses_a_drive_too_short_for_train_and_val_blocks(tmp_path):
    rec = tmp_path / "rec"
    fx.driving_log(rec, n=40)          # 4 s, one drive: one block of data.block_s=30 s
    r = run_cli("ingest", "source=udacity", f"path={rec}", f"root={tmp_path}", "data.size=[20,30]")
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "driving_log.csv" in lines[0] and "must be at least 60 s long" in lines[0]
    assert not any(tmp_path.rglob("*.parquet"))


def test_ingest_summary_reports_guard_curvature_and_speeds(tmp_path):
    from synbench.stages import ingest
    path = fx.video(tmp_path / "raw", n=300)
    csv = path.with_suffix(".csv")
    lines = csv.read_text().splitlines()
    lines[8] = lines[8].replace(",10.0,", ",0.0,")
    csv.write_text("\n".join(lines) + "\n")
    s = ingest.run(compose([f"root={tmp_path}", "source=video", f"path={path}", "data.name=v", "data.size=[20,30]",
                            "data.block_s=10", "data.guard_s=1"]))
    assert s["frames"] == 300 and s["frames_by_split"]["val"] == 100 and s["frames_by_split"]["guard"] >= 10
    assert s["nonpositive_speed"] == {"count": 1, "first_rows": [9]}
    assert s["curvature_p0.5_per_km"] == pytest.approx(np.percentile(0.001 * np.arange(300), 0.5) * 1000)
