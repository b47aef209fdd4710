"""Artifact I/O: atomic writes, Parquet with provenance metadata, and the frames schema.

Every stage writes through :func:`atomic_path` (temp file + rename), so a killed or failed stage
never leaves a half-written output behind, and refuses to overwrite a finished output unless
``overwrite`` is set.
"""
from __future__ import annotations

import contextlib
import errno
import functools
import hashlib
import json
import os
import re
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
    A full disk or quota, a read-only filesystem, or (before the block) a folder that vanished or may not be
    written is a UserError naming ``path``; nothing is left behind.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    except OSError as e:
        _raise_storage_error(e, path, _STORAGE | {errno.ENOENT, errno.EACCES, errno.EPERM, errno.ENOTDIR})
        raise
    target = tmp / path.name
    try:
        yield target
        if not target.exists():
            raise RuntimeError(f"atomic write of {path} produced nothing")
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        os.replace(target, path)
    except OSError as e:
        _raise_storage_error(e, path, _STORAGE)
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


_STORAGE = {errno.ENOSPC, errno.EDQUOT, errno.EROFS}     # the filesystem's limits, wherever in a write they strike


def _raise_storage_error(e: OSError, path: Path, codes: set[int]) -> None:
    """Raise the UserError for ``e`` if its errno (pyarrow's: in its text) is one of ``codes``."""
    code = e.errno
    if code is None:
        m = re.search(r"errno[ =]?(\d+)", str(e), re.IGNORECASE)
        code = int(m.group(1)) if m else None
    if code in codes:
        raise UserError(f"{path}: cannot write it ({os.strerror(code)}); nothing was written") from None


def refuse_overwrite(path: str | os.PathLike, overwrite: bool) -> None:
    """Raise a UserError if ``path`` exists and ``overwrite`` is false."""
    if Path(path).exists() and not overwrite:
        raise UserError(f"{path} exists; pass overwrite=true to replace it")


def write_json(obj: Any, path: str | os.PathLike) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")
    return Path(path)


def read_json_dict(path: str | os.PathLike) -> dict:
    """The JSON object in ``path``; {} when the file is missing, unreadable or not an object (a record file the
    next write replaces, e.g. runs/logs/times.json)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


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


@functools.lru_cache(maxsize=None)
def git_dirty() -> bool | None:
    """True when the checkout synbench runs from has uncommitted changes to tracked files (None: not a checkout);
    asked once per process, as the code it runs was loaded once."""
    try:
        here = Path(__file__).resolve().parent
        r = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here, capture_output=True,
                           text=True, timeout=5)
        return bool(r.stdout.strip()) if r.returncode == 0 else None
    except Exception:  # noqa: BLE001 - provenance is best effort
        return None


@functools.lru_cache(maxsize=None)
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
    """The synbench metadata dict stored in a Parquet file ({} if none). Only the footer is read (pyarrow checks
    its declared length against the file's)."""
    try:
        md = pq.read_schema(path).metadata or {}
    except (OSError, pa.ArrowInvalid) as e:
        raise UserError(f"{path}: not a readable Parquet file ({e})") from None
    raw = md.get(META_KEY)
    try:
        return json.loads(raw) if raw else {}
    except (ValueError, UnicodeDecodeError) as e:
        raise UserError(f"{path}: its synbench metadata is not JSON ({e})") from None


def read_parquet(path: str | os.PathLike, columns: list[str] | None = None) -> pd.DataFrame:
    """A Parquet table as a DataFrame. Before any column is read, the size it takes once decoded is computed
    from the footer (rows x the columns' widths) and refused when it exceeds this machine's memory
    (read_budget_bytes): a few KB of Parquet can declare billions of null or dictionary-encoded rows."""
    if not Path(path).exists():
        raise UserError(f"{path}: no such file")
    check_parquet_size(path, columns, pandas=True)
    try:
        return pq.read_table(path, columns=columns).to_pandas()
    except (OSError, pa.ArrowInvalid) as e:
        raise UserError(f"{path}: not a readable Parquet file ({e})") from None


def read_budget_bytes() -> int:
    """What one file read back may take in memory, bytes: this machine's physical memory, or the cgroup's limit
    where that is lower. A file whose declared decoded size exceeds it can never be read; refusing it before
    the read beats the kernel's OOM killer (ingest has its own, configurable data.max_read_gb)."""
    try:
        phys = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        phys = 64 << 30
    for f in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            v = Path(f).read_text().strip()
        except OSError:
            continue
        if v.isdigit():
            phys = min(phys, int(v))
    return int(phys)


#: per-row bytes of a variable-width value beyond its data: Arrow's offset, and as a Python object in pandas
_VAR_ROW_BYTES, _PANDAS_OBJECT_BYTES = 8, 64


def check_parquet_size(path: str | os.PathLike, columns: list[str] | None = None, pandas: bool = False,
                       combined: tuple[str, ...] = ()) -> pq.FileMetaData:
    """Refuse a Parquet file whose columns (all, or ``columns``) take more than read_budget_bytes() once decoded,
    from its footer alone: rows (the file's count must equal its row groups') x fixed widths, and for
    variable-width columns their uncompressed bytes plus per-row overhead. pandas: the read converts to pandas
    (binary and string values become Python objects). combined: columns the caller joins into one array
    (combine_chunks), held twice when the file has several row groups. -> the footer's metadata."""
    try:
        pf = pq.ParquetFile(path)
        md, schema = pf.metadata, pf.schema_arrow
    except (OSError, pa.ArrowInvalid) as e:
        raise UserError(f"{path}: not a readable Parquet file ({e})") from None
    rows = int(md.num_rows)
    groups = [md.row_group(i) for i in range(md.num_row_groups)]
    in_groups = sum(int(g.num_rows) for g in groups)
    if rows < 0 or rows != in_groups:
        raise UserError(f"{path}: declares {rows} rows but its row groups hold {in_groups}")
    names = list(columns) if columns is not None else list(schema.names)
    stored: dict[str, int] = {}           # top-level column -> uncompressed bytes over all row groups
    for g in groups:
        for j in range(g.num_columns):
            c = g.column(j)
            top = c.path_in_schema.split(".")[0]
            stored[top] = stored.get(top, 0) + int(c.total_uncompressed_size)
    total, sizes = 0, {}
    for name in names:
        if name not in schema.names:
            continue                      # pyarrow's read names the missing column
        typ = schema.field(name).type
        if pa.types.is_fixed_size_binary(typ):
            nbytes = rows * typ.byte_width * (2 if pandas else 1) + (rows * _PANDAS_OBJECT_BYTES if pandas else 0)
        elif pa.types.is_null(typ):
            nbytes = rows * 8
        elif pa.types.is_boolean(typ):
            nbytes = rows
        elif pa.types.is_primitive(typ) and typ.bit_width >= 8:
            nbytes = rows * (typ.bit_width // 8)
        else:                             # strings, binary, nested: their stored bytes plus per-row overhead
            nbytes = stored.get(name, 0) + rows * (_VAR_ROW_BYTES + (_PANDAS_OBJECT_BYTES if pandas else 0))
        if name in combined and len(groups) > 1:
            nbytes *= 2
        sizes[name] = nbytes
        total += nbytes
    budget = read_budget_bytes()
    if total > budget:
        big = max(sizes, key=sizes.get)
        raise UserError(f"{path}: declares {rows} rows, {total / 1e9:.3g} GB once read (column {big!r}: "
                        f"{sizes[big] / 1e9:.3g} GB) in a file of {Path(path).stat().st_size} bytes; more than "
                        f"this machine's memory ({budget / 1e9:.3g} GB)")
    return md


# ------------------------------------------------------------------------------------ checkpoints
def load_checkpoint(path: str | os.PathLike) -> dict:
    """A train checkpoint (checkpoint.pt, last.pt) as data: tensors, numbers, strings, lists, dicts.

    ``torch.load(weights_only=True)`` rebuilds only those types, so a crafted file cannot run code;
    a file holding anything else (a pickled object, or not a checkpoint at all) is a UserError
    naming it. The one loader of checkpoints: every stage that reads one calls this.

    Memory is bounded by the file's size (check_checkpoint_size, before torch reads it): only torch.save's
    zip format is read, every entry stored uncompressed (as torch.save writes them) and the entries'
    declared sizes summing to no more than the file; torch then checks each tensor's declared bytes
    against its entry (``record size ... does not match``). Not mmap=True: in torch 2.13 an mmap'ed load
    skips that check and hands out storages larger than their entries.
    """
    import torch

    path = Path(path)
    if not path.exists():
        raise UserError(f"{path}: no such checkpoint (train first, or pass checkpoint=...)")
    check_checkpoint_size(path)
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any failure means the file is not a checkpoint of plain data
        raise UserError(f"{path}: not a readable checkpoint of tensors and plain data ({type(e).__name__})") from None
    if not isinstance(obj, dict):
        raise UserError(f"{path}: not a synbench checkpoint (holds a {type(obj).__name__}, not a dict)")
    return obj


def check_checkpoint_size(path: Path) -> None:
    """Refuse a checkpoint whose zip entries could make torch.load allocate more than the file holds: not a zip
    (the legacy format allocates each storage at the size it declares), a compressed entry (it inflates to
    its declared size: a 1 MB deflated entry of zeros is 1 GB), entries declaring more bytes than the file has
    (overlapping entries), or a file larger than this machine's memory."""
    import zipfile

    what = f"{path}: not a readable checkpoint of tensors and plain data"
    size = path.stat().st_size
    if not zipfile.is_zipfile(path):
        raise UserError(f"{what} (not a zip archive: only torch.save's zip format is read, the one whose sizes "
                        "can be checked before loading)")
    try:
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as e:
        raise UserError(f"{what} (BadZipFile: {' '.join(str(e).split())})") from None
    packed = [i for i in infos if i.compress_type != zipfile.ZIP_STORED]
    if packed:
        raise UserError(f"{what} (entry {packed[0].filename!r} is compressed, declaring {packed[0].file_size} "
                        f"bytes in {packed[0].compress_size}; torch.save stores entries uncompressed)")
    declared = sum(int(i.file_size) for i in infos)
    if declared > size:
        raise UserError(f"{what} (its entries declare {declared} bytes, the file holds {size}: overlapping entries)")
    budget = read_budget_bytes()
    if size > budget:
        raise UserError(f"{path}: checkpoint of {size / 1e9:.3g} GB, more than this machine's memory "
                        f"({budget / 1e9:.3g} GB)")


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

    The image array is a zero-copy view of the Arrow buffer (read-only). Before any column is read, the footer
    must agree with the synbench metadata (image width = height x width x 3 bytes, n_frames = rows) and the
    decoded size must fit this machine's memory (check_parquet_size).
    """
    meta = read_meta(path)
    if meta.get("kind") != "frames":
        raise UserError(f"{path}: not a synbench frames file (no frames metadata)")
    cols = list(FRAME_COLUMNS) + (["image"] if with_images else [])
    try:
        h, w = int(meta["height"]), int(meta["width"])
    except (KeyError, TypeError, ValueError):
        raise UserError(f"{path}: frames metadata lacks an integer height and width") from None
    try:
        schema = pq.read_schema(path)
    except (OSError, pa.ArrowInvalid) as e:
        raise UserError(f"{path}: not a readable Parquet file ({e})") from None
    if "image" in schema.names:
        typ = schema.field("image").type
        if not pa.types.is_fixed_size_binary(typ) or typ.byte_width != h * w * 3 or h <= 0 or w <= 0:
            raise UserError(f"{path}: column 'image' is {typ}, but the metadata says {h}x{w} RGB frames "
                            f"(fixed_size_binary[{h * w * 3}])")
    md = check_parquet_size(path, cols, combined=("image",))
    if "n_frames" in meta and int(meta["n_frames"]) != md.num_rows:
        raise UserError(f"{path}: the metadata says {meta['n_frames']} frames, the table holds {md.num_rows} rows")
    try:
        table = pq.read_table(path, columns=cols)
    except (OSError, pa.ArrowInvalid) as e:
        raise UserError(f"{path}: not a readable Parquet file ({e})") from None
    df = table.drop(["image"]).to_pandas() if with_images else table.to_pandas()
    images = None
    if with_images:
        col = table.column("image").combine_chunks()
        buf = col.buffers()[1]
        images = np.frombuffer(buf, dtype=np.uint8, count=len(col) * h * w * 3,
                               offset=col.offset * h * w * 3).reshape(len(col), h, w, 3)
    return images, df, meta
