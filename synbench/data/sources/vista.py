"""VISTA trace folders (``path=`` the trace folder, see synbench.data.vista_trace for the layout).

Curvature = yaw rate (imu.csv column 6) / speed, both interpolated linearly to the frame times,
as VISTA does; frames slower than data.vista.min_speed_mps or with |curvature| >= max_curvature
are dropped (VISTA drops them too), which may split the trace into episodes. Intrinsics come
from params.xml (data.camera is used when the file lacks them). A trace exported with a margin around
the recorded frame (synbench_view.json) is read as that frame (its box is data.crop unless one is given).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from synbench.data.readers_common import (FrameSink, check_frame_pixels, check_increasing, check_unique, csv_limit,
                                          file_rows, limit, make_recording, numeric_column, read_csv, recording_path,
                                          require_columns)
from synbench.data.recording import Recording
from synbench.data.vista_trace import CAMERA, VIEW_FILE, read_params, read_view
from synbench.errors import UserError


def read(cfg: Any) -> Recording:
    folder = recording_path(cfg)
    if not folder.is_dir():
        raise UserError(f"{folder}: a VISTA trace is a folder (camera_front.avi, camera_front.csv, speed.csv, "
                        "imu.csv, params.xml)")
    frames_csv = folder / f"{CAMERA}.csv"
    df = read_csv(frames_csv, max_bytes=csv_limit(cfg))
    df.columns = [str(c).strip().lower() for c in df.columns]
    require_columns(df, ["frame_num", "timestamp"], frames_csv)
    if len(df) == 0:
        raise UserError(f"{frames_csv}: empty recording (no frames)")
    rows = file_rows(df, 1)
    frame_num = numeric_column(df, "frame_num", frames_csv, rows).astype(np.int64)
    t = numeric_column(df, "timestamp", frames_csv, rows)
    check_unique(frame_num.tolist(), frames_csv, "frame_num", rows)
    check_increasing(frame_num.astype(np.float64), frames_csv, rows, name="frame_num")
    check_increasing(t, frames_csv, rows)
    speed_t, speed_v = _series(folder / "speed.csv", 2, 1, csv_limit(cfg))
    imu_t, yaw_rate = _series(folder / "imu.csv", 7, 6, csv_limit(cfg))
    speed = np.interp(t, speed_t, speed_v)
    kappa = np.interp(t, imu_t, yaw_rate / np.maximum(np.interp(imu_t, speed_t, speed_v), 1e-10))
    v = cfg.data.vista
    keep = (speed > float(v.min_speed_mps)) & (np.abs(kappa) < float(v.max_curvature))
    keep &= np.arange(len(t)) < limit(len(t), cfg)
    if not keep.any():
        raise UserError(f"{folder}: empty recording (no frame faster than data.vista.min_speed_mps="
                        f"{v.min_speed_mps} m/s with |curvature| < {v.max_curvature})")
    params = folder / "params.xml"
    intr_raw = read_params(params) if params.is_file() else None
    if intr_raw is not None:   # the camera params.xml declares, checked before the video is opened
        check_frame_pixels(cfg, (intr_raw["height"], intr_raw["width"]), f"{params}: camera")
    view = read_view(folder, (intr_raw["height"], intr_raw["width"])) if intr_raw else None
    if view is not None and cfg.data.get("crop") is None:   # exported with a margin: the recorded frame is the box
        from omegaconf import OmegaConf
        cfg = OmegaConf.merge(cfg, {"data": {"crop": list(view)}})
    sel = np.flatnonzero(keep)
    sink = FrameSink(cfg, len(sel), str(folder))
    _decode(folder / f"{CAMERA}.avi", frame_num[sel], sink)
    if intr_raw is not None and (intr_raw["height"], intr_raw["width"]) != tuple(sink.raw_hw):
        raise UserError(f"{params}: camera is {intr_raw['width']}x{intr_raw['height']} but the video frames are "
                        f"{sink.raw_hw[1]}x{sink.raw_hw[0]}")
    intr = sink.intrinsics({k: intr_raw[k] for k in ("fx", "fy", "cx", "cy", "height_m", "pitch_rad")}
                           if intr_raw else None)
    dropped = np.flatnonzero(~keep[:limit(len(t), cfg)])
    report = {"dropped": {"count": int(dropped.size), "first_rows": [int(r) for r in rows[dropped[:5]]],
                          "why": f"speed <= data.vista.min_speed_mps={v.min_speed_mps} m/s or |curvature| >= "
                                 f"data.vista.max_curvature={v.max_curvature} 1/m (as VISTA)"}} if dropped.size else {}
    if view is not None:
        report["view"] = f"data.crop={list(cfg.data.crop)}: the recorded frame inside the trace's margin ({VIEW_FILE})"
    return make_recording(sink.images, t[sel], kappa[sel], speed[sel], cfg, str(folder), intr,
                          {"layout": "vista trace", "report": report}, rows[sel])


def _series(path: Path, min_cols: int, col: int, max_bytes: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Headerless numeric CSV -> (times, column ``col``), checked finite and increasing in time."""
    df = read_csv(path, header=None, max_bytes=max_bytes)
    if df.shape[1] < min_cols:
        raise UserError(f"{path}: has {df.shape[1]} columns, needs {min_cols} (column {col} is the value)")
    if len(df) < 1:
        raise UserError(f"{path}: empty file (no rows)")
    rows = file_rows(df, 0)
    t = numeric_column(df, 0, path, rows, name="column 0 (time)")
    y = numeric_column(df, col, path, rows, name=f"column {col}")
    check_increasing(t, path, rows, name="time")
    return t, y


def _decode(video: Path, wanted: np.ndarray, sink: FrameSink) -> None:
    """Read the video in order and keep the frames numbered ``wanted`` (sorted, 0-based). The frame size the
    container declares is checked (data.max_frame_mpix, and the kept frames against data.max_read_gb) before
    the first frame is decoded; decoding stops at the last wanted frame."""
    import cv2

    if not video.is_file():
        raise UserError(f"{video}: no such file")
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise UserError(f"{video}: not a readable video")
    try:
        declared = (int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)), int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)))
        if min(declared) > 0:
            sink.expect(declared, str(video), f"{CAMERA}.csv keeps them")
        k, i = 0, 0
        while k < len(wanted):
            ok, bgr = cap.read()
            if not ok or bgr is None:
                raise UserError(f"{video}: frame {wanted[k]}: unreadable or truncated video (it ended after "
                                f"{i} frames)")
            if i == wanted[k]:
                sink.add(k, np.ascontiguousarray(bgr[:, :, ::-1]), f"{video}: frame {i}")
                k += 1
            i += 1
    finally:
        cap.release()
