"""VISTA 2 trace folders: write one from frames, parse its params.xml.

Layout (what vista 2.0.6 reads, see docs/references.md):
  camera_front.avi   the frames: MJPG (default; lossy, a few grey levels) or FFV1 (lossless); cv2 writes
                     and reads both back here, and VISTA's ffmpeg decodes both
  camera_front.csv   header ``frame_num,timestamp``, then one row per frame, frame numbers 0..N-1
  speed.csv          ``t,speed`` rows (s, m/s), no header
  imu.csv            no header, 7 columns: t, then zeros except column 6 = yaw rate (rad/s)
  params.xml         <sensors><camera name="camera_front"> properties; vectors comma-separated
  synbench_lane.csv  (synbench's own, VISTA ignores it) header ``t,lateral_offset,heading_error``: where
                     the recorded car was in its lane (m, + left of the lane centre; rad), so sim=vista can
                     measure from the lane centre as roadsim does, not from the recorded path
  synbench_view.json (synbench's own) {"box": [x0, y0, x1, y1], ...}: where the recording's own frame lies
                     in a trace exported with a margin around it (px of the trace's camera, x1/y1
                     exclusive), so sim=vista gives the policy that part of VISTA's render
Timestamps are written gap-free (VISTA splits segments at gaps >= 0.2 s and mishandles several).
The camera pose is VISTA's: position "0, height, 0" (y down) and a quaternion (x, y, z, w) whose
ground-plane normal (VISTA's formula) is the pitched-down camera's (0, cos p, sin p).
"""
from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np

from synbench.errors import UserError

CAMERA = "camera_front"
LANE_FILE = "synbench_lane.csv"
VIEW_FILE = "synbench_view.json"
CODECS = ("MJPG", "FFV1")


def quaternion_for_pitch(pitch_rad: float) -> tuple[float, float, float, float]:
    """VISTA quaternion (x, y, z, w) of a camera pitched down by pitch_rad (see module docstring)."""
    return 0.0, 0.0, -math.sin(pitch_rad / 2), math.cos(pitch_rad / 2)


def ground_normal(q: np.ndarray) -> np.ndarray:
    """VISTA's ground-plane normal from its quaternion (CameraParams.__compute_ground_plane)."""
    return np.array([2 * (q[1] * q[2] + q[3] * q[1]), 1 - 2 * (q[0] ** 2 + q[2] ** 2), 2 * (q[0] * q[1] - q[2] * q[3])])


def params_xml(intr: dict, height: int, width: int) -> str:
    q = quaternion_for_pitch(float(intr["pitch_rad"]))
    props = {
        "width": str(int(width)), "height": str(int(height)),
        "fx": f"{intr['fx']:.6f}", "fy": f"{intr['fy']:.6f}",
        # VISTA re-centres the principal point itself; write ours (pixel-centre convention)
        "cx": f"{intr['cx']:.6f}", "cy": f"{intr['cy']:.6f}",
        "distortion": "0,0,0,0,0", "quaternion": ",".join(f"{v:.10f}" for v in q),
        "position": f"0,{float(intr['height_m']):.6f},0", "yaw": "0",
        "roi": f"0,0,{int(height)},{int(width)}", "roi_angle": "0",
    }
    root = ET.Element("rig")
    cam = ET.SubElement(ET.SubElement(root, "sensors"), "camera", name=CAMERA)
    for k, v in props.items():
        ET.SubElement(cam, "property", name=k, value=v)
    ET.indent(root)
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def read_params(path: Path) -> dict:
    """params.xml -> {width, height, fx, fy, cx, cy, height_m, pitch_rad} of camera_front.

    Tags and names are matched case-insensitively, as VISTA does; vectors may be comma- or
    space-separated. A file with a DTD (<!DOCTYPE>, <!ENTITY>) is refused before parsing: no entity
    from a file is ever expanded (a "billion laughs" file would take all memory).
    """
    from synbench.data.readers_common import read_small_text

    try:
        text = read_small_text(path).lower()     # a params.xml holds ~1 KB; a larger one is refused unread
        if "<!doctype" in text or "<!entity" in text:
            raise UserError(f"{path}: has a DTD (<!DOCTYPE> or <!ENTITY>); a params.xml is plain XML")
        root = ET.fromstring(text)
    except (OSError, UnicodeDecodeError, ET.ParseError) as e:
        raise UserError(f"{path}: not a readable params.xml ({e})") from None
    cams = {c.get("name"): c for c in root.iter("camera")}
    cam = cams.get(CAMERA) or (next(iter(cams.values())) if cams else None)
    if cam is None:
        raise UserError(f"{path}: no <camera> in <sensors>")
    props = {p.get("name"): p.get("value") for p in cam.iter("property")}
    out = {}
    for key in ("width", "height", "fx", "fy", "cx", "cy", "position", "quaternion"):
        if key not in props:
            raise UserError(f"{path}: camera {cam.get('name')!r} lacks property {key!r}")
        try:
            vals = [float(v) for v in props[key].replace(",", " ").split()]
        except ValueError:
            raise UserError(f"{path}: property {key!r} = {props[key]!r} is not numeric") from None
        out[key] = vals if key in ("position", "quaternion") else vals[0]
    n = ground_normal(np.asarray(out.pop("quaternion")))
    out["pitch_rad"] = float(math.atan2(n[2], n[1]))
    out["height_m"] = float(out.pop("position")[1])
    out["width"], out["height"] = int(out["width"]), int(out["height"])
    return out


def write_trace(folder: Path, images: np.ndarray, t: np.ndarray, speed: np.ndarray, curvature: np.ndarray,
                intr: dict, fps: float, codec: str = "MJPG", lane: tuple[np.ndarray, np.ndarray] | None = None,
                view: dict | None = None) -> None:
    """Write one trace: images uint8 (N, H, W, 3) RGB; t (N,) s (gap-free, increasing); speed (N,) m/s;
    curvature (N,) 1/m (written as yaw rate = curvature * speed); intr at this resolution; lane: the
    recorded (lateral_offset (N,) m + left, heading_error (N,) rad) from the lane centre, or None; view:
    synbench_view.json's content ({"box": [x0, y0, x1, y1], ...}) when the images hold a margin around the
    recording's frame, or None."""
    if codec not in CODECS:
        raise UserError(f"data.trace.codec={codec!r} is not valid; valid: {', '.join(CODECS)}")
    n, h, w, _ = images.shape
    folder.mkdir(parents=True, exist_ok=True)
    vw = cv2.VideoWriter(str(folder / f"{CAMERA}.avi"), cv2.VideoWriter_fourcc(*codec), float(fps), (w, h))
    if not vw.isOpened():
        raise RuntimeError(f"cv2.VideoWriter cannot open a {codec} .avi here")
    for img in images:
        vw.write(np.ascontiguousarray(img[:, :, ::-1]))
    vw.release()
    t = np.asarray(t, np.float64)
    yaw_rate = np.asarray(curvature, np.float64) * np.asarray(speed, np.float64)
    lines = ["frame_num,timestamp"] + [f"{i},{t[i]:.6f}" for i in range(n)]
    (folder / f"{CAMERA}.csv").write_text("\n".join(lines) + "\n")
    (folder / "speed.csv").write_text("".join(f"{t[i]:.6f},{speed[i]:.6f}\n" for i in range(n)))
    (folder / "imu.csv").write_text("".join(f"{t[i]:.6f},0,0,0,0,0,{yaw_rate[i]:.9f}\n" for i in range(n)))
    (folder / "params.xml").write_text(params_xml(intr, h, w))
    if lane is not None:
        lat, head = (np.asarray(v, np.float64) for v in lane)
        (folder / LANE_FILE).write_text("t,lateral_offset,heading_error\n" + "".join(
            f"{t[i]:.6f},{lat[i]:.6f},{head[i]:.9f}\n" for i in range(n)))
    if view is not None:
        (folder / VIEW_FILE).write_text(json.dumps(view, indent=1) + "\n")


def read_lane(folder: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(t, lateral_offset, heading_error) of a trace's synbench_lane.csv, or None if it has none."""
    p = Path(folder) / LANE_FILE
    if not p.is_file():
        return None
    from synbench.data.readers_common import DEFAULT_MAX_READ_GB, CSV_EXPANSION, gigabytes

    limit = int(DEFAULT_MAX_READ_GB * 1e9) // CSV_EXPANSION    # np.loadtxt holds a table in ~10x its text
    if p.stat().st_size > limit:
        raise UserError(f"{p}: {gigabytes(p.stat().st_size)} of CSV, more than a lane file of any recording that "
                        f"fits in memory ({gigabytes(limit)})")
    try:
        a = np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as e:
        raise UserError(f"{p}: not a t,lateral_offset,heading_error table ({e})") from None
    if a.shape[1] != 3 or len(a) < 2 or not np.isfinite(a).all() or (np.diff(a[:, 0]) <= 0).any():
        raise UserError(f"{p}: needs >= 2 rows of finite t,lateral_offset,heading_error with increasing t")
    return a[:, 0], a[:, 1], a[:, 2]


def read_view(folder: Path, size: tuple[int, int]) -> tuple[int, int, int, int] | None:
    """The box (x0, y0, x1, y1) px of a trace's synbench_view.json inside its size (H, W) camera, or None
    if it has none (the whole frame is the recording's)."""
    p = Path(folder) / VIEW_FILE
    if not p.is_file():
        return None
    from synbench.data.readers_common import read_small_text

    try:
        box = json.loads(read_small_text(p))["box"]
        x0, y0, x1, y1 = (int(v) for v in box)
    except (ValueError, KeyError, TypeError) as e:
        raise UserError(f"{p}: not a synbench view file with a box [x0, y0, x1, y1] ({e})") from None
    h, w = size
    if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
        raise UserError(f"{p}: box {[x0, y0, x1, y1]} does not fit the trace's {w}x{h} camera")
    return x0, y0, x1, y1
