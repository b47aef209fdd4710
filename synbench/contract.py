"""The world contract: what a policy saw in training, so a world that shows it something else is refused.

A contract is a dict with any of these keys (a key that is absent is unknown and not compared):
  dt          control period, s (the frame period of the training data)
  image_size  [H, W] px of the frames the policy takes
  camera      intrinsics of those frames: fx, fy, cx, cy (px), height_m (m), pitch_rad (rad, + = down)
  crop        [x0, y0, x1, y1] px box cut from the raw frames (x1, y1 exclusive); None = whole frame
  resize      {"size": [H, W], "interpolation": name} of data.size / data.interpolation; None = the crop's own size
A world's contract may also list ``adapts``: keys it adapts itself to the checkpoint (e.g. a resize).
"""
from __future__ import annotations

import math

import numpy as np

from synbench.errors import UserError

KEYS = ("image_size", "camera", "dt", "crop", "resize")
DT_RTOL = 0.05     # relative: one recording's frame periods jitter by less; another control rate differs by far more
CAMERA_RTOL = 1e-6  # relative: intrinsics are computed from the config, so one camera gives the same numbers


def ingest_geometry(cfg) -> dict:
    """crop / resize that ingest applied (frames metadata): roadsim renders at its camera size, the
    readers of real recordings crop and resize as data.crop / data.size / data.interpolation say."""
    if str(cfg.source) == "sim":
        return {"crop": None, "resize": None}
    d = cfg.data
    resize = None if d.get("size") is None else {"size": [int(v) for v in d.size],
                                                 "interpolation": str(d.interpolation)}
    return {"crop": None if d.get("crop") is None else [int(v) for v in d.crop], "resize": resize}


def frame_period(df) -> float:
    """Median frame period (s) over the episodes of a frames table (columns episode, t)."""
    dts = [np.diff(d["t"].to_numpy(np.float64)) for _, d in df.groupby("episode", sort=False)]
    dts = np.concatenate(dts) if dts else np.array([])
    return float(np.median(dts)) if dts.size else math.nan


def contract_of_data(path) -> dict:
    """The contract of the frames in one frames.parquet, from its metadata (and its t column for dt). A
    checkpoint's is that of its first dataset (training requires every dataset to share one image size)."""
    from synbench.io import read_frames

    _, df, meta = read_frames(path, with_images=False)
    out = {"image_size": [int(meta["height"]), int(meta["width"])]}
    dt = meta.get("dt") or frame_period(df)
    if dt > 0:                      # NaN or 0: frames without a usable clock, dt unknown
        out["dt"] = float(dt)
    camera = {k: float(v) for k, v in (meta.get("camera") or {}).items() if isinstance(v, (int, float))}
    if camera:
        out["camera"] = camera
    for k in ("crop", "resize"):
        if k in meta:
            out[k] = meta[k]
    return out


def contract_of_roadsim(cfg) -> dict:
    """The contract of the roadsim world of cfg.roadsim: renders at the camera's size, steps of roadsim.dt."""
    from synbench.roadsim import Camera

    cam = Camera.from_cfg(cfg.roadsim.camera)
    return {"image_size": [int(cam.height), int(cam.width)], "camera": cam.intrinsics(),
            "dt": float(cfg.roadsim.dt), "crop": None, "resize": None}


def _differs(key: str, a, b) -> str | None:
    """None when equal, else a short 'KEY trained vs world' text."""
    if key == "camera":
        bad = [k for k in a if k in b and not math.isclose(float(a[k]), float(b[k]), rel_tol=CAMERA_RTOL, abs_tol=1e-9)]
        return None if not bad else ", ".join(f"camera.{k} {float(a[k]):.6g} vs {float(b[k]):.6g}" for k in bad)
    if key == "dt":
        return None if math.isclose(float(a), float(b), rel_tol=DT_RTOL) else f"dt {float(a):g} s vs {float(b):g} s"
    if key == "image_size":
        return None if list(a) == list(b) else f"image_size {a[0]}x{a[1]} vs {b[0]}x{b[1]}"
    return None if a == b else f"{key} {a} vs {b}"


def check_world(contract: dict | None, world: dict, what: str, world_name: str) -> str | None:
    """Raise UserError (one line, naming ``what`` and the first differing key) if ``world`` differs from
    the checkpoint's ``contract``. Returns a one-line note when the world adapts a differing key itself
    or when the checkpoint has no contract (made before checkpoints carried one), else None."""
    if contract is None:
        return f"{what} has no world contract (trained before checkpoints carried one): {world_name} is not checked"
    adapts = set(world.get("adapts", ()))
    notes = []
    for key in KEYS:
        if key not in contract or key not in world:
            continue
        diff = _differs(key, contract[key], world[key])
        if diff and key in adapts:
            notes.append(diff)
        elif diff:
            raise UserError(f"{what}: trained vs {world_name}: {diff}; drive it in the world it was trained for "
                            "(or retrain on this one)")
    return f"{world_name} adapts to {what}: {'; '.join(notes)}" if notes else None
