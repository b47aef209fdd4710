"""Helpers every real-recording reader shares: images, CSVs, labels, crop/resize, episodes.

Conventions: images are uint8 RGB (H, W, 3); curvature kappa in 1/m (+ = left turn); intrinsics
``{fx, fy, cx, cy, height_m, pitch_rad}`` in pixels with roadsim's convention (pixel (i, j) has
its centre at (j + 0.5, i + 0.5), so a centred principal point is (W/2, H/2)); pitch is positive
when the camera looks down.
Every error is a one-line UserError naming the file and the row (1-based, as a spreadsheet
counts them, header included) or the column. What a file declares (rows, frame sizes) is checked
against data.max_read_gb and data.max_frame_mpix before it is read (the "bounds" section below;
docs/trust.md has the table per reader).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np
import pandas as pd

from synbench.data.recording import Recording
from synbench.errors import UserError

INTERPOLATIONS = {"area": cv2.INTER_AREA, "linear": cv2.INTER_LINEAR, "cubic": cv2.INTER_CUBIC,
                  "nearest": cv2.INTER_NEAREST}

# What a reader may allocate is decided from what a file declares, before it is read (docs/trust.md).
DEFAULT_MAX_READ_GB = 16.0       # data.max_read_gb when the config has no such key
DEFAULT_MAX_FRAME_MPIX = 40.0    # data.max_frame_mpix when the config has no such key
CSV_EXPANSION = 10               # pandas holds a CSV in up to ~10x its bytes (object columns, per-row indexes)
LABEL_BYTES_PER_FRAME = 256      # the per-frame columns a Recording carries beside its image (15 float64 + slack)
SMALL_FILE_BYTES = 1 << 20       # params.xml, synbench_view.json: a few hundred bytes each; 1 MiB is refused


# ------------------------------------------------------------------------------------ steering
def curvature_from_steering(alpha: np.ndarray, wheelbase_m: float, steering_ratio: float) -> np.ndarray:
    """Steering-wheel angle alpha (rad) -> curvature (1/m): the inverse of alpha = S_v*arctan(L_v*kappa)."""
    return np.tan(np.asarray(alpha, dtype=np.float64) / steering_ratio) / wheelbase_m


def steering_from_curvature(kappa: np.ndarray, wheelbase_m: float, steering_ratio: float) -> np.ndarray:
    """Curvature (1/m) -> steering-wheel angle (rad), alpha = S_v*arctan(L_v*kappa) (docs/science.md §4)."""
    return steering_ratio * np.arctan(wheelbase_m * np.asarray(kappa, dtype=np.float64))


# ------------------------------------------------------------------------------------ images
GRAY_MODES = ("1", "L", "LA", "I", "I;16", "F")     # PIL modes of single-channel images


def read_image(path: Path, where: str, max_pixels: int | None = None) -> np.ndarray:
    """Decode an image file fully -> uint8 RGB (H, W, 3), or uint8 (H, W) for a grayscale file (FrameSink
    decides whether that is allowed). ``where`` names the CSV row that listed it.

    PIL is used (not cv2.imread) because it raises on a truncated file instead of returning a
    half-grey picture. ``max_pixels`` (data.max_frame_mpix, see frame_pixel_limit) is the decoder's pixel
    limit, set here deliberately: ``Image.open`` parses the header only, its size is checked against the
    limit, and only then does ``load`` decode. PIL's own guard (Image.MAX_IMAGE_PIXELS: a warning past
    ~89 MP, an error past ~179 MP) is lifted for that open only, so that ours, with its message, decides.
    Without max_pixels PIL's guard stays.
    """
    from PIL import Image

    if not path.is_file():
        raise UserError(f"{where}: image {path} does not exist")
    saved = Image.MAX_IMAGE_PIXELS
    try:
        if max_pixels is not None:
            Image.MAX_IMAGE_PIXELS = None
        try:
            im = Image.open(path)
        finally:
            Image.MAX_IMAGE_PIXELS = saved
        with im:
            w, h = im.size
            if max_pixels is not None and w * h > max_pixels:
                raise UserError(f"{where}: image {path} declares {w}x{h} px ({w * h / 1e6:.1f} MP), more than "
                                f"data.max_frame_mpix={max_pixels / 1e6:g} MP")
            im.load()
            return np.asarray(im.convert("L" if im.mode in GRAY_MODES else "RGB"), dtype=np.uint8)
    except UserError:
        raise
    except Exception as e:  # noqa: BLE001 - PIL raises many types for broken files
        raise UserError(f"{where}: image {path} is unreadable or truncated ({type(e).__name__}: {e})") from None


def check_same_size(shape: tuple, first: tuple, where: str, what: str) -> None:
    """Mixed image sizes: a recording has one camera resolution."""
    if tuple(shape) != tuple(first):
        raise UserError(f"{where}: {what} is {shape[1]}x{shape[0]} but the first frame is {first[1]}x{first[0]} "
                        "(mixed image sizes)")


def crop_box(data_cfg: Any, raw_hw: tuple[int, int], origin: str) -> tuple[int, int, int, int]:
    """data.crop [x0, y0, x1, y1] (pixels, x1/y1 exclusive) checked against the raw size; null = whole frame."""
    h, w = raw_hw
    crop = data_cfg.get("crop")
    if crop is None:
        return 0, 0, w, h
    x0, y0, x1, y1 = (int(v) for v in crop)
    if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
        raise UserError(f"{origin}: data.crop={list(crop)} does not fit inside the {w}x{h} frames")
    return x0, y0, x1, y1


def out_size(data_cfg: Any, box: tuple[int, int, int, int]) -> tuple[int, int]:
    """data.size [H, W] after cropping (null = keep the crop's size)."""
    size = data_cfg.get("size")
    if size is None:
        return box[3] - box[1], box[2] - box[0]
    return int(size[0]), int(size[1])


def crop_resize(img: np.ndarray, box: tuple[int, int, int, int], size: tuple[int, int],
                interpolation: str = "area") -> np.ndarray:
    """uint8 (H, W, 3) -> crop to box, resize to size (H, W)."""
    x0, y0, x1, y1 = box
    c = img[y0:y1, x0:x1]
    if c.shape[:2] == tuple(size):
        return np.ascontiguousarray(c)
    if interpolation not in INTERPOLATIONS:
        raise UserError(f"data.interpolation={interpolation!r} is not valid; valid: {', '.join(INTERPOLATIONS)}")
    return cv2.resize(c, (size[1], size[0]), interpolation=INTERPOLATIONS[interpolation])


def intrinsics_after(intr: dict, box: tuple[int, int, int, int], size: tuple[int, int]) -> dict:
    """Intrinsics of the raw frames -> of the cropped, resized frames (with pixel centres at +0.5,
    cropping shifts and resizing scales the coordinates: u' = (u - x0) * s)."""
    x0, y0, x1, y1 = box
    sx, sy = size[1] / (x1 - x0), size[0] / (y1 - y0)
    return {**intr, "fx": intr["fx"] * sx, "fy": intr["fy"] * sy,
            "cx": (intr["cx"] - x0) * sx, "cy": (intr["cy"] - y0) * sy}


def camera_intrinsics(data_cfg: Any, raw_hw: tuple[int, int]) -> dict:
    """data.camera -> intrinsics of the raw frames; fx null means: from hfov_deg, principal point centred."""
    cam = data_cfg.camera
    h, w = raw_hw
    fx = cam.get("fx")
    if fx is None:
        fx = (w / 2) / math.tan(math.radians(float(cam.hfov_deg)) / 2)
    fy = cam.get("fy") if cam.get("fy") is not None else fx
    cx = cam.get("cx") if cam.get("cx") is not None else w / 2
    cy = cam.get("cy") if cam.get("cy") is not None else h / 2
    return {"fx": float(fx), "fy": float(fy), "cx": float(cx), "cy": float(cy),
            "height_m": float(cam.height_m), "pitch_rad": float(cam.pitch_rad)}


# ------------------------------------------------------------------------------------ tables
def read_csv(path: Path, header: Any = "infer", names: Sequence[str] | None = None,
             max_bytes: int | None = None) -> pd.DataFrame:
    """Read a CSV; a missing, empty or malformed file is a UserError naming it. A CSV stores every row
    it declares, so its memory is bounded by its size: ``max_bytes`` (csv_limit(cfg)) refuses one
    larger than that before pandas reads it."""
    if not path.is_file():
        raise UserError(f"{path}: no such file")
    size = path.stat().st_size
    if max_bytes is not None and size > max_bytes:
        raise UserError(f"{path}: CSV of {gigabytes(size)}; pandas holds up to {CSV_EXPANSION}x that in memory, "
                        f"more than data.max_read_gb allows ({gigabytes(max_bytes)} of CSV)")
    try:
        return pd.read_csv(path, header=header, names=names, skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise UserError(f"{path}: empty file (no rows)") from None
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as e:
        raise UserError(f"{path}: not a readable CSV ({' '.join(str(e).split())})") from None


def first_line(path: Path, limit: int = 4096) -> str:
    """The first line of a text file (at most ``limit`` bytes of it), without reading the rest."""
    with open(path, "rb") as fh:
        return fh.read(limit).decode(errors="replace").split("\n", 1)[0]


def read_small_text(path: Path, max_bytes: int = SMALL_FILE_BYTES) -> str:
    """A small side file (params.xml, synbench_view.json) as text; one larger than ``max_bytes`` is refused
    unread (such files hold a few hundred bytes)."""
    size = path.stat().st_size
    if size > max_bytes:
        raise UserError(f"{path}: {size} bytes; a file of this kind holds a few hundred (at most {max_bytes} read)")
    return path.read_text()


def require_columns(df: pd.DataFrame, columns: Sequence[str], path: Path) -> None:
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise UserError(f"{path}: missing column {missing[0]!r} (has: {', '.join(map(str, df.columns))})")


def show(v: Any) -> str:
    """A value for an error message: numbers plainly (15 significant digits), text quoted."""
    if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
        return f"{float(v):.15g}" if isinstance(v, (float, np.floating)) else str(int(v))
    return repr(str(v))


def file_rows(df: pd.DataFrame, header_rows: int = 1) -> np.ndarray:
    """1-based line numbers in the file of each DataFrame row (its index survives filtering)."""
    return np.asarray(df.index, dtype=np.int64) + 1 + header_rows


def numeric_column(df: pd.DataFrame, col: Any, path: Path, rows: np.ndarray, name: str | None = None) -> np.ndarray:
    """Column as float64; a non-number, NaN or inf is a UserError naming the file row and column."""
    name = name or str(col)
    v = pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=np.float64)
    bad = ~np.isfinite(v)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise UserError(f"{path}: row {rows[i]}: column {name!r} is {show(df[col].iloc[i])} (not a finite number)")
    return v


def check_increasing(t: np.ndarray, path: Path, rows: np.ndarray, name: str = "timestamp") -> None:
    """Timestamps must strictly increase; an equal one is a duplicate frame."""
    d = np.diff(t)
    if (d <= 0).any():
        i = int(np.flatnonzero(d <= 0)[0]) + 1
        if d[i - 1] == 0:
            raise UserError(f"{path}: row {rows[i]}: duplicate frame: {name} {show(t[i])} equals row {rows[i - 1]}'s")
        raise UserError(f"{path}: row {rows[i]}: timestamps out of order: {name} {show(t[i])} < {show(t[i - 1])} "
                        f"on row {rows[i - 1]}")


def check_unique(values: Sequence[Any], path: Path, name: str, rows: np.ndarray) -> None:
    """Each image file may appear once: a repeated one is a duplicate frame."""
    seen: dict[Any, int] = {}
    for i, v in enumerate(values):
        if v in seen:
            raise UserError(f"{path}: row {rows[i]}: duplicate frame: column {name!r} = {show(v)} "
                            f"already on row {rows[seen[v]]}")
        seen[v] = i


# ------------------------------------------------------------------------------------ bounds
def gigabytes(nbytes: float) -> str:
    return f"{nbytes / 1e9:.3g} GB"


def read_budget(cfg: Any) -> int:
    """data.max_read_gb in bytes: what one ingest may hold in memory (frames after crop/resize + labels)."""
    v = cfg.data.get("max_read_gb", DEFAULT_MAX_READ_GB) if cfg is not None else DEFAULT_MAX_READ_GB
    return int(float(DEFAULT_MAX_READ_GB if v is None else v) * 1e9)


def frame_pixel_limit(cfg: Any) -> int:
    """data.max_frame_mpix in pixels: the largest raw frame a reader decodes (checked from the header)."""
    v = cfg.data.get("max_frame_mpix", DEFAULT_MAX_FRAME_MPIX) if cfg is not None else DEFAULT_MAX_FRAME_MPIX
    return int(float(DEFAULT_MAX_FRAME_MPIX if v is None else v) * 1e6)


def csv_limit(cfg: Any) -> int:
    """The largest CSV a reader reads, bytes: read_budget / CSV_EXPANSION."""
    return read_budget(cfg) // CSV_EXPANSION


def check_frame_pixels(cfg: Any, hw: tuple[int, int], where: str) -> None:
    """A raw frame size (H, W) a file declares, against data.max_frame_mpix (before decoding it)."""
    h, w = int(hw[0]), int(hw[1])
    limit_px = frame_pixel_limit(cfg)
    if h * w > limit_px:
        raise UserError(f"{where}: declares {w}x{h} px frames ({h * w / 1e6:.1f} MP each), more than "
                        f"data.max_frame_mpix={limit_px / 1e6:g} MP")


def frames_bytes(cfg: Any, n: int, raw_hw: tuple[int, int] | None) -> int:
    """An upper bound of what n frames take once read, bytes: the frame after crop/resize (data.size, else the
    raw size, which a crop only shrinks) plus LABEL_BYTES_PER_FRAME of columns. raw_hw None: data.size is set."""
    size = cfg.data.get("size")
    h, w = (int(size[0]), int(size[1])) if size is not None else (int(raw_hw[0]), int(raw_hw[1]))
    return int(n) * (h * w * 3 + LABEL_BYTES_PER_FRAME)


def check_frames_budget(cfg: Any, n: int, raw_hw: tuple[int, int] | None, where: str, what: str) -> None:
    """n frames of raw size raw_hw against data.max_read_gb, before any is read; ``what`` says where n comes from."""
    need = frames_bytes(cfg, n, raw_hw)
    budget = read_budget(cfg)
    if need > budget:
        raise UserError(f"{where}: {what}: {int(n)} frames take {gigabytes(need)} once read, more than "
                        f"data.max_read_gb={budget / 1e9:g} (set data.max_frames, or raise data.max_read_gb "
                        "on a machine with that much memory)")


class FrameSink:
    """Collects raw frames, checks they share one size, crops and resizes them as data.* says.

    The first frame (or :meth:`expect`, from the size a file declares) fixes the raw size, the crop box,
    the output size and the intrinsics; before the output array is allocated, n frames are checked against
    data.max_read_gb and the raw size against data.max_frame_mpix. A grayscale (H, W) frame is an error
    unless data.allow_gray: then its channels are repeated and it is counted in ``gray`` (the ``where`` of each).
    """

    def __init__(self, cfg: Any, n: int, origin: str):
        self.cfg, self.n, self.origin = cfg, n, origin
        self.images: np.ndarray | None = None
        self.raw_hw: tuple[int, int] | None = None
        self.gray: list[str] = []
        if cfg.data.get("size") is not None:      # the output size is known: check the budget before any read
            check_frames_budget(cfg, n, None, origin, "the recording lists them")

    def expect(self, raw_hw: tuple[int, int], where: str, what: str) -> None:
        """Check a declared raw frame size (H, W) and n frames of it before decoding any."""
        check_frame_pixels(self.cfg, raw_hw, where)
        check_frames_budget(self.cfg, self.n, raw_hw, where, what)

    def add(self, i: int, raw: np.ndarray, where: str) -> None:
        if raw.ndim == 2:
            if not self.cfg.data.allow_gray:
                raise UserError(f"{where}: frame is grayscale in a colour recording (set data.allow_gray=true "
                                "to convert it to RGB; the ingest summary counts it)")
            self.gray.append(where)
            raw = np.repeat(raw[:, :, None], 3, axis=2)
        if raw.ndim != 3 or raw.shape[2] != 3:
            raise UserError(f"{where}: frame has shape {raw.shape}, expected (H, W, 3) colour")
        if self.raw_hw is None:
            self.expect(raw.shape[:2], where, "the recording lists them")
            self.raw_hw = raw.shape[:2]
            self.box = crop_box(self.cfg.data, self.raw_hw, self.origin)
            self.size = out_size(self.cfg.data, self.box)
            self.images = np.empty((self.n, *self.size, 3), np.uint8)
        check_same_size(raw.shape[:2], self.raw_hw, where, "frame")
        self.images[i] = crop_resize(raw, self.box, self.size, str(self.cfg.data.interpolation))

    def intrinsics(self, raw_intrinsics: dict | None = None) -> dict:
        """Intrinsics of the stored frames, from the raw ones (default: data.camera)."""
        raw = raw_intrinsics or camera_intrinsics(self.cfg.data, self.raw_hw)
        return intrinsics_after(raw, self.box, self.size)

    def report(self) -> dict:
        """What the sink altered, for the ingest summary: {gray_converted: {count, first}} or {}."""
        return {"gray_converted": {"count": len(self.gray), "first": self.gray[:3]}} if self.gray else {}


def limit(n: int, cfg: Any) -> int:
    """data.max_frames caps how many frames a reader takes."""
    m = cfg.data.get("max_frames")
    return n if m is None else min(n, int(m))


# ------------------------------------------------------------------------------------ assembly
def segments(t: np.ndarray, max_gap_s: float) -> np.ndarray:
    """Drive id per frame: a new drive starts after a timestamp gap > max_gap_s (s)."""
    return np.concatenate([[0], np.cumsum(np.diff(t) > max_gap_s)]).astype(np.int32)


def assign_splits(n_episodes: int, val_fraction: float, seed: int) -> list[str]:
    """Seeded train/val split of whole episodes (or blocks): val never empty when there are >= 2."""
    rng = np.random.default_rng([int(seed), 4])
    n_val = int(round(val_fraction * n_episodes))
    if n_episodes >= 2 and val_fraction > 0:
        n_val = min(max(n_val, 1), n_episodes - 1)
    val = set(rng.permutation(n_episodes)[:n_val].tolist())
    return ["val" if e in val else "train" for e in range(n_episodes)]


def drive_seconds(t: np.ndarray) -> float:
    """Length of one drive, s: first to last frame plus one (median) frame period. t (N,) s."""
    return float(t[-1] - t[0] + (np.median(np.diff(t)) if len(t) > 1 else 0.0))


def drive_blocks(t: np.ndarray, drive: np.ndarray, block_s: float | None) -> np.ndarray:
    """Block id per frame (numbered over the whole recording): each drive cut into blocks of
    block_s seconds from its first frame, the shorter tail joined to the last block (a drive shorter
    than block_s is one block). block_s None: one block per drive. t (N,) s; drive (N,) ids."""
    block = np.zeros(len(t), np.int64)
    first = 0
    for dv in range(int(drive.max()) + 1):
        idx = np.flatnonzero(drive == dv)
        rel = t[idx] - t[idx[0]]
        if block_s is None or len(idx) < 2:
            nb, b = 1, np.zeros(len(idx), np.int64)
        else:
            nb = max(1, int(np.floor(drive_seconds(rel) / block_s + 1e-6)))
            b = np.minimum(np.floor(rel / block_s + 1e-6).astype(np.int64), nb - 1)
        block[idx] = first + b
        first += nb
    return block


def frame_splits(t: np.ndarray, drive: np.ndarray, block: np.ndarray, block_split: list[str],
                 guard_s: float) -> np.ndarray:
    """Split per frame: its block's, except that a training frame within guard_s (s) of a val frame
    of the same drive is 'guard' (belongs to neither split)."""
    split = np.asarray(block_split, dtype=object)[block]
    for dv in np.unique(drive):
        idx = np.flatnonzero(drive == dv)
        tv = t[idx][split[idx] == "val"]
        if not tv.size or guard_s <= 0:
            continue
        tr = idx[split[idx] == "train"]
        j = np.searchsorted(tv, t[tr])
        near = np.minimum(np.abs(t[tr] - tv[np.clip(j - 1, 0, len(tv) - 1)]), np.abs(tv[np.clip(j, 0, len(tv) - 1)] - t[tr]))
        split[tr[near <= guard_s]] = "guard"
    return split


def block_config(d: Any) -> tuple[float | None, float]:
    """(data.block_s, data.guard_s) checked: block_s null or > 0, 0 <= guard_s < block_s / 2 (s)."""
    block_s = None if d.get("block_s") is None else float(d.block_s)
    guard_s = float(d.get("guard_s") or 0.0)
    if block_s is not None and not block_s > 0:
        raise UserError(f"config key data.block_s={block_s} must be > 0 s (or null: whole drives)")
    if guard_s < 0 or (block_s is not None and guard_s >= block_s / 2):
        raise UserError(f"config key data.guard_s={guard_s} must be >= 0 and < data.block_s / 2 = {block_s / 2 if block_s else 0} s")
    return block_s, guard_s


def speed_report(speed: np.ndarray, rows: np.ndarray) -> dict:
    """{nonpositive_speed: {count, first_rows}} when some frames have speed <= 0 (kept as recorded), else {}."""
    bad = np.flatnonzero(np.asarray(speed) <= 0)
    return {"nonpositive_speed": {"count": int(bad.size), "first_rows": [int(r) for r in rows[bad[:5]]]}} \
        if bad.size else {}


def curvature_range(kappa: np.ndarray) -> tuple[float, float]:
    """(p0.5, p99.5) of curvature labels (1/m), in 1/km."""
    lo, hi = np.percentile(np.asarray(kappa, np.float64), [0.5, 99.5]) * 1000.0
    return float(lo), float(hi)


def make_recording(images: np.ndarray, t: np.ndarray, curvature: np.ndarray, speed: np.ndarray,
                   cfg: Any, origin: str, intrinsics: dict, extra_meta: dict | None = None,
                   rows: np.ndarray | None = None) -> Recording:
    """Assemble a Recording: drives split at gaps, drives cut into blocks (data.block_s), whole
    blocks to val, guard frames around them; one episode per run of frames of one drive and split,
    per-episode t from 0, pose dead-reckoned. meta['split'] says how; meta['report'] lists what
    ingest must tell the user (frames kept as recorded but suspicious, or converted).

    images uint8 (N, H, W, 3); t (N,) s absolute; curvature (N,) 1/m; speed (N,) m/s; rows (N,)
    the source's row of each frame for messages (default: the frame index).
    """
    n = len(t)
    if n == 0:
        raise UserError(f"{origin}: empty recording (no frames)")
    d = cfg.data
    t = np.asarray(t, np.float64)
    rows = np.arange(n) if rows is None else np.asarray(rows)
    block_s, guard_s = block_config(d)
    drive = segments(t, float(d.max_gap_s))
    block = drive_blocks(t, drive, block_s)
    n_blocks = int(block.max()) + 1
    split = frame_splits(t, drive, block, assign_splits(n_blocks, float(d.val_fraction), int(cfg.seed)), guard_s)
    change = np.r_[True, (drive[1:] != drive[:-1]) | (split[1:] != split[:-1])]
    ep = (np.cumsum(change) - 1).astype(np.int32)
    kappa = np.asarray(curvature, np.float64)
    speed = np.asarray(speed, np.float64)
    frame = np.zeros(n, np.int32)
    t_rel = np.zeros(n, np.float64)
    ep_rows = []
    for e in range(int(ep.max()) + 1):
        idx = np.flatnonzero(ep == e)
        frame[idx] = np.arange(len(idx))
        t_rel[idx] = t[idx] - t[idx[0]]
        ds = np.diff(t[idx]) * 0.5 * (speed[idx][1:] + speed[idx][:-1])   # trapezoid, m
        d0 = np.flatnonzero(drive == drive[idx[0]])[0]
        ep_rows.append({"episode": e, "split": split[idx[0]], "n_frames": len(idx), "season": str(d.season),
                        "source": str(cfg.source), "road_id": -1, "length_m": float(ds.sum()),
                        "drive": int(drive[idx[0]]), "drive_t_s": float(t[idx[0]] - t[d0])})
    x, y, yaw = dead_reckon(ep, t_rel, speed, kappa)
    zero = np.zeros(n)      # the recorded path is the reference path: the recording is on it
    columns = {"episode": ep, "frame": frame, "t": t_rel, "curvature": kappa, "speed": speed, "x": x, "y": y,
               "yaw": yaw, "lateral_offset": zero, "heading_error": zero, "season": str(d.season)}
    episodes = pd.DataFrame(ep_rows, columns=["episode", "split", "n_frames", "season", "source", "road_id",
                                              "length_m", "drive", "drive_t_s"])
    extra = dict(extra_meta or {})
    report = {**extra.pop("report", {}), **speed_report(speed, rows)}
    seconds = sum(drive_seconds(t[drive == dv]) for dv in range(int(drive.max()) + 1))
    meta = {"camera": intrinsics, "pose": "dead-reckoned from speed and curvature, each episode from (0, 0, 0)",
            "split": {"block_s": block_s, "guard_s": guard_s, "val_fraction": float(d.val_fraction),
                      "drives": int(drive.max()) + 1, "blocks": n_blocks, "seconds": seconds},
            "report": report, **extra}
    return Recording(images=images, columns=columns, episodes=episodes, meta=meta, origin=origin)


def dead_reckon(episode: np.ndarray, t: np.ndarray, speed: np.ndarray, kappa: np.ndarray):
    """Pose (x, y, yaw) per frame, each episode from (0, 0, 0): between frames the car drives an
    exact arc of the earlier frame's curvature over the trapezoid distance. Arrays (N,); m, m, rad."""
    x, y, yaw = np.zeros(len(t)), np.zeros(len(t)), np.zeros(len(t))
    for i in range(1, len(t)):
        if episode[i] != episode[i - 1]:
            continue
        d = (t[i] - t[i - 1]) * 0.5 * (speed[i] + speed[i - 1])
        k, th = kappa[i - 1], yaw[i - 1]
        if abs(k * d) < 1e-9:     # straight-line limit of the arc
            x[i], y[i] = x[i - 1] + d * np.cos(th), y[i - 1] + d * np.sin(th)
        else:
            x[i] = x[i - 1] + (np.sin(th + k * d) - np.sin(th)) / k
            y[i] = y[i - 1] - (np.cos(th + k * d) - np.cos(th)) / k
        yaw[i] = th + k * d
    return x, y, yaw


def recording_path(cfg: Any) -> Path:
    """Top-level path= as a Path; real sources need it."""
    if cfg.get("path") in (None, ""):
        raise UserError(f"source={cfg.source} needs path=<recording> (a file or folder)")
    p = Path(str(cfg.path)).expanduser()
    if not p.exists():
        raise UserError(f"{p}: no such file or folder (path=)")
    return p
