"""The NCP-2020 h5 recordings: datasets camera_front (N, H, W, 3) uint8, timestamp (N,) s, inverse_r (N,) 1/m.

``path=`` is the .h5 file (or a folder of them: one episode per file at least, in name order).
Use ``data=ncp2020`` for the lineage's crop (x 520..1440, y 590..950) and 78 x 200 frames.

Memory and time are bounded by what the file stores, not by what it declares (docs/trust.md): before
any data is read, each dataset's declared size is checked against the bytes HDF5 really stores for it
(an unwritten dataset reads back as fill values), the frame size against data.max_frame_mpix, and the
frames taken (data.max_frames) against data.max_read_gb. Labels are then read in blocks and checked as
they come; frames are read a chunk-aligned block at a time.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from synbench.data.readers_common import (FrameSink, check_frame_pixels, check_frames_budget, gigabytes,
                                          make_recording, recording_path)
from synbench.data.recording import Recording
from synbench.errors import UserError

#: a declared size more than this many times the bytes stored is not stored: deflate (gzip) tops out near
#: 1032:1 even on all-zero data, lzf and szip lower; beyond it the rows are unwritten chunks (fill values)
MAX_STORED_RATIO = 10_000
#: datasets smaller than this are not held to MAX_STORED_RATIO (a chunk's fixed overhead dominates them)
RATIO_FROM_BYTES = 1 << 20
#: largest HDF5 chunk read at once, bytes (h5py's own chunks are <= 1 MiB; HDF5 allows 4 GiB)
MAX_CHUNK_BYTES = 256 << 20
#: label rows per read (8 MiB of float64)
LABEL_BLOCK = 1 << 20
#: raw frame bytes per read of an unchunked image dataset
FRAME_BLOCK_BYTES = 64 << 20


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
    takes, raw_hw = [], None
    for f in files:                      # pass 0: declared shapes and stored sizes only (nothing is read)
        n_f, hw = _open(f, lambda hf, f=f: _check_declared(hf, f, h, cfg))
        take = n_f if budget is None else max(0, min(n_f, int(budget) - sum(takes)))
        takes.append(take)
        raw_hw = raw_hw or (hw if take else None)
    n = sum(takes)
    if n == 0:
        raise UserError(f"{path}: empty recording (no frames)")
    check_frames_budget(cfg, n, raw_hw, str(path), f"dataset {h.images_key!r} (data.max_frames="
                        f"{budget if budget is not None else 'null'})")
    labels, t_all = [], []
    offset = 0.0
    for f, take in zip(files, takes):    # pass 1: labels only, in blocks (the frames may be tens of GB)
        if take == 0:
            continue
        t, k, v = _open(f, lambda hf, f=f, take=take: _read_labels(hf, f, h, take))
        # files are separate drives: place each after the previous with a gap that starts a new episode
        shift = offset - t[0] if t_all else 0.0
        t_all.append(t + shift)
        offset = t_all[-1][-1] + 2 * float(cfg.data.max_gap_s) + 1.0
        labels.append((k, v))
    sink = FrameSink(cfg, n, str(path))
    sink.expect(raw_hw, f"{files[0]}: dataset {h.images_key!r}", "data.max_frames and the files' rows")
    i = 0
    for f, take in zip(files, takes):    # pass 2: stream the frames through crop + resize
        def copy(hf, f=f, take=take):
            nonlocal i
            ds = hf[str(h.images_key)]
            for a, block in _blocks(ds, take):
                for j, img in enumerate(block):
                    sink.add(i, img, f"{f}: {h.images_key}[{a + j}]")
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


def _get(hf, f: Path, key: str):
    if key not in hf:
        raise UserError(f"{f}: missing dataset {key!r} (has: {', '.join(hf.keys())})")
    ds = hf[key]
    if not hasattr(ds, "id") or not hasattr(ds, "shape"):
        raise UserError(f"{f}: {key!r} is a group, not a dataset")
    return ds


def _check_declared(hf, f: Path, h: Any, cfg: Any) -> tuple[int, tuple[int, int]]:
    """-> (rows, (H, W)) of one file from its declared shapes, checked before anything is read: the image
    dataset's dtype and shape, its frame size (data.max_frame_mpix), every dataset's rows, storage kind,
    stored bytes against its declared size, and chunk size."""
    images = _get(hf, f, str(h.images_key))
    if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != np.uint8:
        raise UserError(f"{f}: dataset {h.images_key!r} is {images.dtype} {images.shape}, expected uint8 (N, H, W, 3)")
    n = int(images.shape[0])
    check_frame_pixels(cfg, images.shape[1:3], f"{f}: dataset {h.images_key!r}")
    keys = [str(h.time_key), str(h.label_key)] + ([str(h.speed_key)] if h.get("speed_key") else [])
    for key in keys:
        ds = _get(hf, f, key)
        if ds.dtype.kind not in "iuf":
            raise UserError(f"{f}: dataset {key!r} is {ds.dtype}, expected numbers")
        rows = int(np.prod(ds.shape, dtype=np.int64))
        if rows != n:
            raise UserError(f"{f}: dataset {key!r} has {rows} rows but {h.images_key!r} has {n}")
        if ds.ndim == 0 or ds.shape[0] != n:
            raise UserError(f"{f}: dataset {key!r} has shape {ds.shape}, expected ({n},)")
    for key in [str(h.images_key), *keys]:
        ds = hf[key]
        declared = int(np.prod(ds.shape, dtype=np.int64)) * ds.dtype.itemsize
        what = f"{f}: dataset {key!r} declares {ds.shape[0]} rows ({gigabytes(declared)})"
        if ds.is_virtual or ds.external:
            raise UserError(f"{what} kept in other files ({'virtual' if ds.is_virtual else 'external'} storage); "
                            "a recording holds its own data")
        stored = int(ds.id.get_storage_size())
        if declared > 0 and stored == 0:
            raise UserError(f"{what} but stores none of it (HDF5 would return fill values)")
        if declared > RATIO_FROM_BYTES and declared > MAX_STORED_RATIO * stored:
            raise UserError(f"{what} but stores {stored} bytes: {declared / stored:.0f}:1, beyond what any "
                            f"compression of real data reaches ({MAX_STORED_RATIO}:1); the rest is not stored")
        if ds.chunks is not None:
            chunk = int(np.prod(ds.chunks, dtype=np.int64)) * ds.dtype.itemsize
            if chunk > MAX_CHUNK_BYTES:
                raise UserError(f"{what} in chunks of {gigabytes(chunk)}, larger than synbench reads at once "
                                f"({gigabytes(MAX_CHUNK_BYTES)}); rechunk it (h5repack -l)")
    return n, (int(images.shape[1]), int(images.shape[2]))


def _blocks(ds, take: int):
    """(first row, rows) blocks of the first ``take`` rows of ds, chunk-aligned: each chunk is decompressed once,
    and a block holds at most FRAME_BLOCK_BYTES (or one chunk's rows)."""
    row = int(np.prod(ds.shape[1:], dtype=np.int64)) * ds.dtype.itemsize
    step = max(1, FRAME_BLOCK_BYTES // max(row, 1))
    if ds.chunks is not None:
        c = int(ds.chunks[0])
        step = c * max(1, step // c)
    for a in range(0, take, step):
        yield a, ds[a:min(take, a + step)]


def _read_labels(hf, f: Path, h: Any, take: int):
    """-> (t, kappa, speed) of the first ``take`` rows of one file, read LABEL_BLOCK rows at a time and checked
    as they come: finite labels, increasing time."""
    t = _column(hf[str(h.time_key)], f, str(h.time_key), take, time=True)
    k = _column(hf[str(h.label_key)], f, str(h.label_key), take)
    v = (_column(hf[str(h.speed_key)], f, str(h.speed_key), take) if h.get("speed_key")
         else np.full(take, float(h.speed_mps)))
    return t, k, v


def _column(ds, f: Path, key: str, take: int, time: bool = False) -> np.ndarray:
    out = np.empty(take, np.float64)
    for a in range(0, take, LABEL_BLOCK):
        b = min(take, a + LABEL_BLOCK)
        out[a:b] = np.asarray(ds[a:b], np.float64).reshape(-1)
        bad = ~np.isfinite(out[a:b])
        if bad.any():
            i = a + int(np.flatnonzero(bad)[0])
            raise UserError(f"{f}: dataset {key!r} index {i}: {out[i]} (NaN or infinite)")
        if time:
            lo = max(0, a - 1)
            d = np.diff(out[lo:b])
            if (d <= 0).any():
                i = lo + int(np.flatnonzero(d <= 0)[0]) + 1
                what = "duplicate frame (same timestamp)" if out[i] == out[i - 1] else "timestamps out of order"
                raise UserError(f"{f}: dataset {key!r} index {i}: {what}: {out[i]} after {out[i - 1]}")
    return out
