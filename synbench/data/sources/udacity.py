"""Udacity recordings: the simulator's ``driving_log.csv`` or the CH2 bag dump's ``interpolated.csv``.

``path=`` is the folder (or the CSV itself). driving_log.csv: center,left,right,steering,throttle,
brake,speed, with or without a header; steering in [-1, 1] (+ = right), speed in mph; the image
names carry the capture time (center_2016_12_01_13_30_48_287.jpg), else frames are log_fps
apart. interpolated.csv: index,timestamp (ns),width,height,frame_id,filename,angle (steering
wheel, rad),torque,speed (m/s),...; one camera's rows are taken (data.udacity.camera).
The left/right cameras are read with the centre's steering label as recorded: no side-camera
label correction is applied (use GPL recovery snippets for off-centre views instead).
"""
from __future__ import annotations

import re
from datetime import datetime, timezone
from pathlib import Path, PureWindowsPath
from typing import Any

import numpy as np

from synbench.data.readers_common import (FrameSink, check_increasing, check_unique, csv_limit,
                                          curvature_from_steering, file_rows, first_line, frame_pixel_limit, limit,
                                          make_recording, numeric_column, read_csv, read_image, recording_path,
                                          require_columns)
from synbench.data.recording import Recording
from synbench.errors import UserError

LOG_COLUMNS = ["center", "left", "right", "steering", "throttle", "brake", "speed"]
CAMERAS = ("center", "left", "right")
_STAMP = re.compile(r"(\d{4})_(\d{2})_(\d{2})_(\d{2})_(\d{2})_(\d{2})_(\d{3})")


def read(cfg: Any) -> Recording:
    path = recording_path(cfg)
    camera = str(cfg.data.udacity.camera)
    if camera not in CAMERAS:
        raise UserError(f"data.udacity.camera={camera!r} is not valid; valid: {', '.join(CAMERAS)}")
    if path.is_dir():
        for name, fn in (("interpolated.csv", _interpolated), ("driving_log.csv", _driving_log)):
            if (path / name).is_file():
                return fn(cfg, path / name, camera)
        raise UserError(f"{path}: no driving_log.csv or interpolated.csv in this folder")
    if path.name == "interpolated.csv" or "frame_id" in first_line(path):
        return _interpolated(cfg, path, camera)
    return _driving_log(cfg, path, camera)


def _driving_log(cfg: Any, csv: Path, camera: str) -> Recording:
    first = first_line(csv).split(",")
    has_header = len(first) > 3 and not _is_number(first[3])   # the simulator writes no header
    df = read_csv(csv, header=0 if has_header else None, names=None if has_header else LOG_COLUMNS,
                  max_bytes=csv_limit(cfg))
    df.columns = [str(c).strip().lower() for c in df.columns]
    require_columns(df, [camera, "steering", "speed"], csv)
    hdr = 1 if has_header else 0
    df = df.iloc[:limit(len(df), cfg)]
    if len(df) == 0:
        raise UserError(f"{csv}: empty recording (no frames)")
    rows = file_rows(df, hdr)
    u = cfg.data.udacity
    steering = numeric_column(df, "steering", csv, rows)
    speed = numeric_column(df, "speed", csv, rows) * float(u.speed_to_mps)
    names = [str(v).strip() for v in df[camera]]
    check_unique(names, csv, camera, rows)
    t = _times_from_names(names, float(u.log_fps))
    check_increasing(t, csv, rows, name=f"capture time in {camera} image name")
    alpha = steering * float(u.log_steering_to_wheel_rad) * float(u.log_steering_sign)
    return _assemble(cfg, csv, names, rows, t, alpha, speed, "udacity driving_log.csv", camera)


def _interpolated(cfg: Any, csv: Path, camera: str) -> Recording:
    df = read_csv(csv, max_bytes=csv_limit(cfg))
    df.columns = [str(c).strip().lower() for c in df.columns]
    require_columns(df, ["timestamp", "frame_id", "filename", "angle", "speed"], csv)
    df = df[df["frame_id"].astype(str).str.strip() == f"{camera}_camera"]
    df = df.iloc[:limit(len(df), cfg)]
    if len(df) == 0:
        raise UserError(f"{csv}: empty recording (no rows with frame_id {camera}_camera)")
    rows = file_rows(df, 1)
    t = numeric_column(df, "timestamp", csv, rows) * 1e-9            # ns -> s
    check_increasing(t, csv, rows)
    angle = numeric_column(df, "angle", csv, rows) * float(cfg.data.udacity.angle_sign)
    speed = numeric_column(df, "speed", csv, rows)
    names = [str(v).strip() for v in df["filename"]]
    check_unique(names, csv, "filename", rows)
    return _assemble(cfg, csv, names, rows, t, angle, speed, "udacity interpolated.csv", camera)


def _assemble(cfg: Any, csv: Path, names: list[str], rows, t, wheel_angle, speed, layout: str, camera: str) -> Recording:
    """Steering-wheel angles (rad) -> curvature, images read row by row (errors name the CSV row). Each image's
    header is checked against data.max_frame_mpix before it is decoded, the rows against data.max_read_gb
    before the first one (data.size set) or right after it (data.size null: the first image gives the size)."""
    kappa = curvature_from_steering(wheel_angle, float(cfg.data.vehicle.wheelbase_m), float(cfg.data.vehicle.steering_ratio))
    sink = FrameSink(cfg, len(names), str(csv))
    max_px = frame_pixel_limit(cfg)
    for i, name in enumerate(names):
        where = f"{csv}: row {rows[i]}"
        sink.add(i, read_image(_resolve(csv.parent, name), where, max_px), where)
    return make_recording(sink.images, t, kappa, speed, cfg, str(csv), sink.intrinsics(),
                          {"layout": layout, "udacity_camera": camera, "report": sink.report()}, rows)


def _resolve(folder: Path, name: str) -> Path:
    """Image path as written by the recorder -> a file here: as given, relative to the folder, or
    the file name in IMG/ (the simulator writes absolute paths of the machine that recorded)."""
    p = Path(name)
    if p.is_absolute() and p.is_file():
        return p
    if (folder / p).is_file():
        return folder / p
    base = PureWindowsPath(name).name if "\\" in name else p.name
    for cand in (folder / "IMG" / base, folder / base):
        if cand.is_file():
            return cand
    return folder / p


def _times_from_names(names: list[str], fps: float) -> np.ndarray:
    """Capture times (s) from the simulator's image names, or i / fps when they carry none."""
    stamps = [_STAMP.search(n) for n in names]
    if all(stamps):
        ts = [datetime(*(int(g) for g in m.groups()[:6]), tzinfo=timezone.utc).timestamp() + int(m.group(7)) / 1000 for m in stamps]
        return np.asarray(ts, np.float64)
    return np.arange(len(names), dtype=np.float64) / fps


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False
