"""The NCP-2020 h5 recordings: datasets camera_front (N, H, W, 3) uint8, timestamp (N,) s, inverse_r (N,) 1/m.

``path=`` is the .h5 file (or a folder of them: one episode per file at least, in name order).
Use ``data=ncp2020`` for the lineage's crop (x 520..1440, y 590..950) and 78 x 200 frames.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from synbench.data.readers_common import FrameSink, make_recording, recording_path
from synbench.data.recording import Recording
from synbench.errors import UserError


def read(cfg: Any) -> Recording:
    try:
        import h5py  # noqa: F401
    except ImportError:
        raise UserError("source=ncp_h5 needs h5py: pip install 'synbench[h5]'") from None
    path = recording_path(cfg)
    files = sorted(path.glob("*.h5")) if path.is_dir() else [path]
    if not files:
        raise UserError(f"{path}: no .h5 files in this folder")
    h = cfg.data.ncp_h5
    budget = cfg.data.get("max_frames")
    labels, takes, t_all = [], [], []
    offset = 0.0
    for f in files:                      # pass 1: labels only (the frames may be tens of GB)
        t, k, v = _open(f, lambda hf: _read_labels(hf, f, h))
        take = len(t) if budget is None else max(0, min(len(t), int(budget) - sum(takes)))
        takes.append(take)
        if take == 0:
            continue
        # files are separate drives: place each after the previous with a gap that starts a new episode
        shift = offset - t[0] if t_all else 0.0
        t_all.append(t[:take] + shift)
        offset = t_all[-1][-1] + 2 * float(cfg.data.max_gap_s) + 1.0
        labels.append((k[:take], v[:take]))
    n = sum(takes)
    if n == 0:
        raise UserError(f"{path}: empty recording (no frames)")
    sink = FrameSink(cfg, n, str(path))
    i = 0
    for f, take in zip(files, takes):    # pass 2: stream the frames through crop + resize
        def copy(hf, f=f, take=take):
            nonlocal i
            for j in range(take):
                sink.add(i, np.asarray(hf[str(h.images_key)][j]), f"{f}: {h.images_key}[{j}]")
                i += 1
        if take:
            _open(f, copy)
    kappa = np.concatenate([k for k, _ in labels])
    speed = np.concatenate([v for _, v in labels])
    return make_recording(sink.images, np.concatenate(t_all), kappa, speed, cfg, str(path), sink.intrinsics(),
                          {"layout": "ncp2020 h5"})


def _open(f: Path, fn):
    import h5py

    try:
        hf = h5py.File(f, "r")
    except OSError as e:
        raise UserError(f"{f}: not a readable h5 file ({' '.join(str(e).split())})") from None
    try:
        return fn(hf)
    except OSError as e:           # a truncated file fails when its chunks are read
        raise UserError(f"{f}: unreadable or truncated h5 data ({' '.join(str(e).split())})") from None
    finally:
        hf.close()


def _read_labels(hf, f: Path, h: Any):
    """-> (t, kappa, speed) of one file, checked: image dataset shape, finite labels, increasing time."""
    def get(key):
        if key not in hf:
            raise UserError(f"{f}: missing dataset {key!r} (has: {', '.join(hf.keys())})")
        return hf[key]

    images = get(str(h.images_key))
    if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != np.uint8:
        raise UserError(f"{f}: dataset {h.images_key!r} is {images.dtype} {images.shape}, expected uint8 (N, H, W, 3)")
    t = np.asarray(get(str(h.time_key)), np.float64).reshape(-1)
    k = np.asarray(get(str(h.label_key)), np.float64).reshape(-1)
    v = (np.asarray(get(str(h.speed_key)), np.float64).reshape(-1) if h.get("speed_key")
         else np.full(len(t), float(h.speed_mps)))
    for key, arr in ((h.time_key, t), (h.label_key, k), (h.speed_key or "speed", v)):
        if len(arr) != images.shape[0]:
            raise UserError(f"{f}: dataset {key!r} has {len(arr)} rows but {h.images_key!r} has {images.shape[0]}")
        bad = ~np.isfinite(arr)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise UserError(f"{f}: dataset {key!r} index {i}: {arr[i]} (NaN or infinite)")
    d = np.diff(t)
    if (d <= 0).any():
        i = int(np.flatnonzero(d <= 0)[0]) + 1
        what = "duplicate frame (same timestamp)" if d[i - 1] == 0 else "timestamps out of order"
        raise UserError(f"{f}: dataset {h.time_key!r} index {i}: {what}: {t[i]} after {t[i - 1]}")
    return t, k, v
