"""Artifact I/O: atomic writes, Parquet with provenance metadata, and the frames schema.

Every stage writes through :func:`atomic_path` (temp file + rename), so a killed or failed stage
never leaves a half-written output behind, and refuses to overwrite a finished output unless
``overwrite`` is set.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from synbench.errors import UserError

SCHEMA_VERSION = 1
META_KEY = b"synbench"


# ------------------------------------------------------------------------------------------ writes
@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds.

    Works for files and for directories (the block creates what it likes at the yielded path).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    target = tmp / path.name
    try:
        yield target
        if not target.exists():
            raise RuntimeError(f"atomic write of {path} produced nothing")
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        os.replace(target, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def refuse_overwrite(path: str | os.PathLike, overwrite: bool) -> None:
    """Raise a UserError if ``path`` exists and ``overwrite`` is false."""
    if Path(path).exists() and not overwrite:
        raise UserError(f"{path} exists; pass overwrite=true to replace it")


def write_json(obj: Any, path: str | os.PathLike) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")
    return Path(path)


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


# ------------------------------------------------------------------------------------ provenance
#: CPU flags (/proc/cpuinfo names) that choose a numerical path: torch's ATen kernels, oneDNN's convolutions, bf16
ISA_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile")


def provenance(cfg: Any | None = None) -> dict:
    """Package versions, git revision (and whether the tree had uncommitted changes), the machine (CPU model, the
    ISA flags that choose numerical paths, cores, torch's threads) and (if given) the resolved config and its hash."""
    import torch

    from synbench.version import __version__

    try:
        import numba
        numba_version = numba.__version__
    except ImportError:
        numba_version = None
    out: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "synbench": __version__,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "numba": numba_version,
        "pandas": pd.__version__,
        "pyarrow": pa.__version__,
        "git_rev": git_revision(),
        "git_dirty": git_dirty(),
        "machine": machine(),
    }
    if cfg is not None:
        from omegaconf import OmegaConf
        resolved = OmegaConf.to_container(cfg, resolve=True) if not isinstance(cfg, dict) else cfg
        text = json.dumps(resolved, sort_keys=True, default=str)
        out["config"] = resolved
        out["config_hash"] = hashlib.sha256(text.encode()).hexdigest()[:16]
    return out


def machine() -> dict:
    """The CPU this process computes on: model name, the ISA_FLAGS it has, cores, and torch's intra-op threads."""
    import torch

    from synbench.perception.precision import cpu_flags

    model = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and ":" in line:
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    flags = cpu_flags()
    return {"cpu": model, "isa": [f for f in ISA_FLAGS if f in flags], "cores": os.cpu_count(),
            "threads": torch.get_num_threads()}


def git_dirty() -> bool | None:
    """True when the checkout synbench runs from has uncommitted changes to tracked files (None: not a checkout)."""
    try:
        here = Path(__file__).resolve().parent
        r = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here, capture_output=True,
                           text=True, timeout=5)
        return bool(r.stdout.strip()) if r.returncode == 0 else None
    except Exception:  # noqa: BLE001 - provenance is best effort
        return None


def git_revision() -> str | None:
    try:
        here = Path(__file__).resolve().parent
        r = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True,
                           text=True, timeout=5)
        return r.stdout.strip() or None
    except Exception:  # noqa: BLE001 - provenance is best effort
        return None


# ------------------------------------------------------------------------------------ parquet
def write_parquet(df: pd.DataFrame | pa.Table, path: str | os.PathLike, meta: Mapping | None = None,
                  compression: str | None = "zstd") -> Path:
    """Write ``df`` atomically with ``meta`` (JSON) in the file's key-value metadata."""
    table = df if isinstance(df, pa.Table) else pa.Table.from_pandas(df, preserve_index=False)
    md = dict(table.schema.metadata or {})
    md[META_KEY] = json.dumps(dict(meta or {}), sort_keys=True, default=_json_default).encode()
    table = table.replace_schema_metadata(md)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression=compression)
    return Path(path)


def read_meta(path: str | os.PathLike) -> dict:
    """The synbench metadata dict stored in a Parquet file ({} if none)."""
    try:
        md = pq.read_schema(path).metadata or {}
    except (OSError, pa.ArrowInvalid) as e:
        raise UserError(f"{path}: not a readable Parquet file ({e})") from None
    raw = md.get(META_KEY)
    return json.loads(raw) if raw else {}


def read_parquet(path: str | os.PathLike, columns: list[str] | None = None) -> pd.DataFrame:
    if not Path(path).exists():
        raise UserError(f"{path}: no such file")
    try:
        return pq.read_table(path, columns=columns).to_pandas()
    except (OSError, pa.ArrowInvalid) as e:
        raise UserError(f"{path}: not a readable Parquet file ({e})") from None


# ------------------------------------------------------------------------------------ checkpoints
def load_checkpoint(path: str | os.PathLike) -> dict:
    """A train checkpoint (checkpoint.pt, last.pt) as data: tensors, numbers, strings, lists, dicts.

    ``torch.load(weights_only=True)`` rebuilds only those types, so a crafted file cannot run code;
    a file holding anything else (a pickled object, or not a checkpoint at all) is a UserError
    naming it. The one loader of checkpoints: every stage that reads one calls this.
    """
    import torch

    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such checkpoint (train first, or pass checkpoint=...)")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any failure means the file is not a checkpoint of plain data
        raise UserError(f"{path}: not a readable checkpoint of tensors and plain data ({type(e).__name__})") from None
    if not isinstance(obj, dict):
        raise UserError(f"{path}: not a synbench checkpoint (holds a {type(obj).__name__}, not a dict)")
    return obj


# ------------------------------------------------------------------------------------ frames
#: Columns of frames.parquet besides ``image`` (dtype, unit / meaning).
FRAME_COLUMNS: dict[str, tuple[str, str]] = {
    "episode": ("int32", "recording episode / segment id"),
    "frame": ("int32", "frame index within the episode, 0..n-1"),
    "t": ("float64", "time since episode start, s"),
    "curvature": ("float64", "road curvature label kappa, 1/m (+ = left turn)"),
    "speed": ("float64", "vehicle speed, m/s"),
    "x": ("float64", "pose x (east), m; NaN if unknown"),
    "y": ("float64", "pose y (north), m; NaN if unknown"),
    "yaw": ("float64", "pose heading, rad CCW from +x; NaN if unknown"),
    "lateral_offset": ("float64", "offset from the reference path, m (+ = left); NaN if unknown"),
    "heading_error": ("float64", "heading minus path heading, rad; NaN if unknown"),
    "season": ("string", "summer | winter | other"),
}


def frames_table(images: np.ndarray, columns: Mapping[str, Any]) -> pa.Table:
    """Build the frames table: ``images`` uint8 (N, H, W, 3) RGB plus the FRAME_COLUMNS.

    ``image`` is stored as fixed-size binary (H*W*3 bytes) so that reading is zero-copy.
    """
    if images.dtype != np.uint8 or images.ndim != 4 or images.shape[-1] != 3:
        raise ValueError(f"images must be uint8 (N, H, W, 3), got {images.dtype} {images.shape}")
    n, h, w, _ = images.shape
    missing = [c for c in FRAME_COLUMNS if c not in columns]
    if missing:
        raise ValueError(f"frames table lacks columns {missing}")
    flat = np.ascontiguousarray(images).reshape(n, h * w * 3)
    img = pa.FixedSizeBinaryArray.from_buffers(pa.binary(h * w * 3), n, [None, pa.py_buffer(flat)])
    arrays = {"image": img}
    for name, (dtype, _) in FRAME_COLUMNS.items():
        v = columns[name]
        arrays[name] = pa.array(np.asarray(v, dtype=object if dtype == "string" else dtype)
                                if dtype != "string" else [str(s) for s in np.broadcast_to(v, (n,))],
                                type=pa.string() if dtype == "string" else None)
    return pa.table(arrays)


def write_frames(path: str | os.PathLike, images: np.ndarray, columns: Mapping[str, Any],
                 meta: Mapping) -> Path:
    """Write frames.parquet atomically. ``meta`` must hold ``height``, ``width`` and ``camera``."""
    n, h, w, _ = images.shape
    meta = {**meta, "height": int(h), "width": int(w), "n_frames": int(n), "kind": "frames"}
    return write_parquet(frames_table(images, columns), path, meta, compression="zstd")


def read_frames(path: str | os.PathLike, with_images: bool = True) -> tuple[np.ndarray | None, pd.DataFrame, dict]:
    """Read frames.parquet -> (images uint8 (N, H, W, 3) or None, columns DataFrame, meta).

    The image array is a zero-copy view of the Arrow buffer (read-only).
    """
    meta = read_meta(path)
    if meta.get("kind") != "frames":
        raise UserError(f"{path}: not a synbench frames file (no frames metadata)")
    cols = list(FRAME_COLUMNS) + (["image"] if with_images else [])
    table = pq.read_table(path, columns=cols)
    df = table.drop(["image"]).to_pandas() if with_images else table.to_pandas()
    images = None
    if with_images:
        h, w = int(meta["height"]), int(meta["width"])
        col = table.column("image").combine_chunks()
        buf = col.buffers()[1]
        images = np.frombuffer(buf, dtype=np.uint8, count=len(col) * h * w * 3,
                               offset=col.offset * h * w * 3).reshape(len(col), h, w, 3)
    return images, df, meta
