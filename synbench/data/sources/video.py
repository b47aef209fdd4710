"""A video file plus a CSV of per-frame labels.

``path=`` is the video (any format OpenCV's FFmpeg backend opens; frames arrive BGR and are
turned to RGB); the CSV (data.video.csv, default <video stem>.csv beside it) has a header and one
row per video frame, in order: ``timestamp`` (s; also accepted: ``t``, ``time``), ``speed`` (m/s)
and one label: ``curvature`` (1/m), ``steering_angle`` (steering wheel, data.video.steering_unit),
or ``yaw_rate`` (rad/s, curvature = yaw_rate / speed).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from synbench.data.readers_common import (FrameSink, check_increasing, csv_limit, curvature_from_steering, file_rows,
                                          limit, make_recording, numeric_column, read_csv, recording_path,
                                          require_columns)
from synbench.data.recording import Recording
from synbench.errors import UserError

LABELS = ("curvature", "steering_angle", "yaw_rate")
TIME_NAMES = ("timestamp", "t", "time")


def read(cfg: Any) -> Recording:
    video = recording_path(cfg)
    v = cfg.data.video
    csv = Path(str(v.csv)) if v.get("csv") else video.with_suffix(".csv")
    df = read_csv(csv, max_bytes=csv_limit(cfg))
    df.columns = [str(c).strip().lower() for c in df.columns]
    tcol = next((c for c in TIME_NAMES if c in df.columns), None)
    if tcol is None:
        raise UserError(f"{csv}: missing column 'timestamp' (has: {', '.join(df.columns)})")
    label = _label(df, csv, str(v.label))
    require_columns(df, ["speed"], csv)
    df = df.iloc[:limit(len(df), cfg)]
    if len(df) == 0:
        raise UserError(f"{csv}: empty recording (no rows)")
    rows = file_rows(df, 1)
    t = numeric_column(df, tcol, csv, rows)
    check_increasing(t, csv, rows, name=tcol)
    speed = numeric_column(df, "speed", csv, rows)
    y = numeric_column(df, label, csv, rows)
    if label == "curvature":
        kappa = y
    elif label == "steering_angle":
        alpha = np.deg2rad(y) if str(v.steering_unit) == "deg" else y
        kappa = curvature_from_steering(alpha, float(cfg.data.vehicle.wheelbase_m), float(cfg.data.vehicle.steering_ratio))
    else:
        slow = np.abs(speed) < 0.1
        if slow.any():
            i = int(np.flatnonzero(slow)[0])
            raise UserError(f"{csv}: row {rows[i]}: speed {speed[i]} m/s is too slow to turn yaw_rate into "
                            "curvature (yaw_rate / speed)")
        kappa = y / speed
    images = _frames(cfg, video, len(df))
    return make_recording(images.images, t, kappa, speed, cfg, str(video), images.intrinsics(),
                          {"layout": "video+csv", "label": label}, rows)


def _label(df, csv: Path, want: str) -> str:
    if want != "auto":
        if want not in ("curvature", "steering", "yaw_rate"):
            raise UserError(f"data.video.label={want!r} is not valid; valid: auto, curvature, steering, yaw_rate")
        name = "steering_angle" if want == "steering" else want
        require_columns(df, [name], csv)
        return name
    for name in LABELS:
        if name in df.columns:
            return name
    raise UserError(f"{csv}: missing column: one of {', '.join(LABELS)} is needed (has: {', '.join(df.columns)})")


def _frames(cfg: Any, video: Path, n: int) -> FrameSink:
    """Decode the first n frames; a video shorter than its CSV (or unreadable) is an error. Before the first
    frame is decoded, the frame size the container declares is checked against data.max_frame_mpix and the n
    frames the CSV lists against data.max_read_gb; each decoded frame must then have the first one's size."""
    import cv2

    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise UserError(f"{video}: not a readable video")
    sink = FrameSink(cfg, n, str(video))
    try:
        declared = (int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)), int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)))
        if min(declared) > 0:
            sink.expect(declared, str(video), "the CSV lists them")
        for i in range(n):
            ok, bgr = cap.read()
            if not ok or bgr is None:
                raise UserError(f"{video}: frame {i}: unreadable or truncated video (the CSV has {n} rows, "
                                f"the video ended after {i} frames)")
            sink.add(i, np.ascontiguousarray(bgr[:, :, ::-1]), f"{video}: frame {i}")
    finally:
        cap.release()
    if n == 0 or sink.images is None:
        raise UserError(f"{video}: empty recording (no frames)")
    return sink
