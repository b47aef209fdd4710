"""A small file never takes the machine (issue #40): for each reader, a crafted file of a few KB that declares a
huge size is refused, in its own fresh process, with exit code 2, one ``error:`` line naming the file, no
traceback, nothing written under root, a peak RSS of at most 1 GB and the refusal within 10 s.

Each case runs in a child of its own, forked by a small launcher and reaped with os.wait4 so that its ru_maxrss
is that child's alone (not the max over all children, as RUSAGE_CHILDREN is, nor the pytest worker's pages that a
child forked from it carries: LAUNCH). The child imports what the command imports before its clock starts
(the CLI's ~5 s of imports on a loaded machine are not the refusal's time) and writes the seconds from there to
its exit into a side file. The peak RSS includes those imports (~0.5 GB with torch): it is the whole child's.
"""
from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import time
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest

from tests import fixtures_recordings as fx

REPO = Path(__file__).resolve().parents[1]
MAX_RSS_KB = 1 << 20          # 1 GB
MAX_SECONDS = 10.0

#: the child: preload, start the clock, run the CLI (argv) or a loader call (-c CODE), write the clock at exit
CHILD = r"""
import atexit, os, sys, time
import synbench.cli.main as cli, synbench.stages.ingest, synbench.config, synbench.io, h5py, PIL.Image, torch
t0 = time.perf_counter()
atexit.register(lambda: open(os.environ["CRAFTED_CLOCK"], "w").write(repr(time.perf_counter() - t0)))
if sys.argv[1] == "-c":
    from synbench.errors import UserError
    try:
        exec(sys.argv[2])
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
else:
    sys.argv = ["synbench", *sys.argv[1:]]
    cli.main()
"""

#: a small interpreter between the test and the child: a child forked from the pytest worker itself would carry
#: the worker's resident pages into its ru_maxrss (Linux keeps the pre-exec peak across exec), so the launcher,
#: a few MB, forks the child, reaps it with os.wait4 (that child's rusage alone) and writes its peak RSS (KB) and
#: exit status into the files named by its first two arguments
LAUNCH = r"""
import os, subprocess, sys
rss_file, rc_file, *cmd = sys.argv[1:]
proc = subprocess.Popen(cmd)
_, status, usage = os.wait4(proc.pid, 0)
open(rss_file, "w").write(str(usage.ru_maxrss))
open(rc_file, "w").write(str(os.waitstatus_to_exitcode(status)))
"""

#: what each crafted case measured, written to $CRAFTED_REPORT (JSON lines) when set
REPORT = os.environ.get("CRAFTED_REPORT")


def run_child(tmp_path: Path, *args: str) -> dict:
    """Run CHILD with args in a fresh interpreter (through LAUNCH); -> {rc, stderr, maxrss_kb, seconds, wall}."""
    clock, out, err = tmp_path / "clock", tmp_path / "stdout", tmp_path / "stderr"
    rss, rc = tmp_path / "maxrss_kb", tmp_path / "rc"
    env = {**os.environ, "CRAFTED_CLOCK": str(clock), "PYTHONPATH": str(REPO)}
    with open(out, "w") as fo, open(err, "w") as fe:
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-c", LAUNCH, str(rss), str(rc), sys.executable, "-c", CHILD, *args],
                                stdout=fo, stderr=fe, cwd=REPO, env=env, start_new_session=True)
        try:
            proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0 and rc.exists(), err.read_text()[-2000:]     # the launcher itself ran
    return {"rc": int(rc.read_text()), "stderr": err.read_text(), "stdout": out.read_text(),
            "maxrss_kb": int(rss.read_text()), "seconds": float(clock.read_text()) if clock.exists() else None,
            "wall": time.perf_counter() - t0}


def assert_refused(tmp_path: Path, name: str, r: dict, needles: tuple[str, ...], root: Path | None = None) -> None:
    if REPORT:
        with open(REPORT, "a") as f:
            f.write(json.dumps({"case": name, "rc": r["rc"], "maxrss_mb": round(r["maxrss_kb"] / 1024, 1),
                                "seconds": r["seconds"], "wall": round(r["wall"], 2),
                                "stderr": r["stderr"].strip()}) + "\n")
    lines = r["stderr"].strip().splitlines()
    assert r["rc"] == 2, r["stderr"]
    assert len(lines) == 1 and lines[0].startswith("error: "), r["stderr"]
    assert "Traceback" not in r["stderr"] + r["stdout"]
    for n in needles:
        assert n in lines[0], lines[0]
    assert r["maxrss_kb"] <= MAX_RSS_KB, f"peak RSS {r['maxrss_kb'] / 1024:.0f} MB"
    assert r["seconds"] is not None and r["seconds"] <= MAX_SECONDS, f"refused after {r['seconds']} s"
    if root is not None:
        assert not root.exists() or not any(root.rglob("*")), sorted(root.rglob("*"))


def ingest(tmp_path: Path, source: str, path: Path, *extra: str) -> tuple[dict, Path]:
    root = tmp_path / "root"
    return run_child(tmp_path, "ingest", f"source={source}", f"path={path}", f"root={root}", *extra), root


# ------------------------------------------------------------------------------------------- ncp_h5
def h5_declared_only(path: Path, n: int = 300_000_000, hw: tuple[int, int] = (fx.H, fx.W)) -> Path:
    """The issue's file: the three NCP datasets declared with n rows, no data stored (~2 KB)."""
    import h5py
    with h5py.File(path, "w") as f:
        f.create_dataset("camera_front", shape=(n, *hw, 3), dtype="u1")
        f.create_dataset("timestamp", shape=(n,), dtype="f8")
        f.create_dataset("inverse_r", shape=(n,), dtype="f8")
    return path


def h5_resized(path: Path, n: int = 300_000_000) -> Path:
    """A real fixture recording (6 frames, chunked and compressed as h5py does) resized to n rows: the first
    chunk is stored, the rest would read back as fill values."""
    import h5py
    fx.ncp_h5(path.with_suffix(".src.h5"), n=6)
    with h5py.File(path.with_suffix(".src.h5")) as src, h5py.File(path, "w") as f:
        for key in ("camera_front", "timestamp", "inverse_r"):
            a = src[key][()]
            d = f.create_dataset(key, data=a, maxshape=(None, *a.shape[1:]), chunks=(6, *a.shape[1:]),
                                 compression="gzip")
            d.resize(n, axis=0)
    path.with_suffix(".src.h5").unlink()
    return path


def test_h5_declaring_rows_it_does_not_store(tmp_path):
    p = h5_declared_only(tmp_path / "rec.h5")
    assert p.stat().st_size < 10_000
    r, root = ingest(tmp_path, "ncp_h5", p)
    assert_refused(tmp_path, "ncp_h5: 300M rows, no data (the issue's file)", r,
                   (str(p), "'camera_front'", "300000000 rows", "stores none"), root)


def test_h5_resized_past_its_data(tmp_path):
    p = h5_resized(tmp_path / "rec.h5")
    assert p.stat().st_size < 50_000
    r, root = ingest(tmp_path, "ncp_h5", p)
    assert_refused(tmp_path, "ncp_h5: 6 stored rows resized to 300M", r,
                   (str(p), "'camera_front'", "300000000 rows", "not stored"), root)


def test_h5_declaring_huge_frames(tmp_path):
    p = h5_declared_only(tmp_path / "rec.h5", n=6, hw=(20000, 30000))
    r, root = ingest(tmp_path, "ncp_h5", p)
    assert_refused(tmp_path, "ncp_h5: 30000x20000 px frames", r, (str(p), "'camera_front'", "30000x20000"), root)


def test_h5_frames_over_the_memory_budget(tmp_path):
    # 2000 stored, compressed frames (flat colours: ~100 KB) ingested at data.size 2000x2000: 24 GB > 16 GB
    import h5py
    p = tmp_path / "rec.h5"
    n = 2000
    with h5py.File(p, "w") as f:
        f.create_dataset("camera_front", data=np.broadcast_to(fx.frame(0), (n, fx.H, fx.W, 3)),
                         chunks=(100, fx.H, fx.W, 3), compression="gzip")
        f["timestamp"] = np.arange(n) / fx.FPS
        f["inverse_r"] = np.zeros(n)
    r, root = ingest(tmp_path, "ncp_h5", p, "data.size=[2000,2000]")
    assert_refused(tmp_path, "ncp_h5: 2000 frames at data.size 2000x2000 (24 GB)", r,
                   (str(p), "2000 frames", "data.max_read_gb"), root)


# ------------------------------------------------------------------------------------------- udacity
def jpeg_declaring(path: Path, h: int, w: int) -> Path:
    """A fixture JPEG (40x60, ~1 KB) whose frame header (SOF0) says h x w."""
    fx.save_jpeg(path, fx.frame(0))
    b = bytearray(path.read_bytes())
    i = b.find(b"\xff\xc0")
    struct.pack_into(">HH", b, i + 5, h, w)
    path.write_bytes(bytes(b))
    return path


def png_declaring(path: Path, h: int, w: int) -> Path:
    """A valid all-black RGB PNG of h x w, streamed through zlib (h*w*3 bytes of zeros in ~h*w/300 bytes)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    z = zlib.compressobj(9)
    row = bytes(1 + 3 * w)
    idat = b"".join(z.compress(row) for _ in range(h)) + z.flush()
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                     + chunk(b"IDAT", idat) + chunk(b"IEND", b""))
    return path


@pytest.mark.parametrize("kind", ["jpeg-60000x60000", "png-8000x8000"])
def test_udacity_image_declaring_a_huge_frame(tmp_path, kind):
    fx.driving_log(tmp_path / "rec", n=4)
    first = sorted((tmp_path / "rec" / "IMG").glob("center_*.jpg"))[0]
    if kind.startswith("jpeg"):
        jpeg_declaring(first, 60000, 60000)         # past PIL's own bomb limit (179 MP)
    else:
        png_declaring(first, 8000, 8000)            # 64 MP: under PIL's limits, over data.max_frame_mpix
    assert first.stat().st_size < 300_000
    r, root = ingest(tmp_path, "udacity", tmp_path / "rec", "data.size=null")
    size = "60000x60000" if kind.startswith("jpeg") else "8000x8000"
    assert_refused(tmp_path, f"udacity: {kind} image", r, ("driving_log.csv", "row 2", first.name, size,
                                                            "data.max_frame_mpix"), root)


def test_udacity_rows_over_the_memory_budget(tmp_path):
    # a 2000-row driving_log.csv (~200 KB, its images absent): at data.size 2000x2000 that is 24 GB of frames
    folder = tmp_path / "rec"
    folder.mkdir()
    rows = [f"IMG/center_2016_12_01_13_{30 + i // 600:02d}_{(i // 10) % 60:02d}_{100 * (i % 10):03d}.jpg, x, x, "
            "0.0, 0.5, 0, 20.0" for i in range(2000)]
    (folder / "driving_log.csv").write_text("\n".join(rows) + "\n")
    r, root = ingest(tmp_path, "udacity", folder, "data.size=[2000,2000]")
    assert_refused(tmp_path, "udacity: 2000 rows at data.size 2000x2000 (24 GB)", r,
                   ("driving_log.csv", "2000 frames", "data.max_read_gb"), root)


# ------------------------------------------------------------------------------------------- video
def video_declaring(folder: Path, h: int, w: int) -> Path:
    """The fixture video (8 MJPG frames, ~10 KB) whose AVI headers and JPEG frame headers say h x w."""
    p = fx.video(folder, n=8)
    b = bytearray(p.read_bytes())
    struct.pack_into("<II", b, b.find(b"avih") + 8 + 32, w, h)      # avih dwWidth, dwHeight
    struct.pack_into("<ii", b, b.find(b"strf") + 8 + 4, w, h)       # BITMAPINFOHEADER biWidth, biHeight
    k = 0
    while (k := b.find(b"\xff\xc0", k)) >= 0:                        # every frame's SOF0
        struct.pack_into(">HH", b, k + 5, h, w)
        k += 2
    p.write_bytes(bytes(b))
    return p


def test_video_declaring_huge_frames(tmp_path):
    p = video_declaring(tmp_path / "rec", 12000, 16000)
    r, root = ingest(tmp_path, "video", p)
    assert_refused(tmp_path, "video: 16000x12000 px frames", r, (str(p), "16000x12000", "data.max_frame_mpix"), root)


def test_video_csv_rows_over_the_memory_budget(tmp_path):
    p = fx.video(tmp_path / "rec", n=8)
    p.with_suffix(".csv").write_text("timestamp,speed,curvature\n" + "".join(f"{i / 10:.1f},10.0,0.0\n"
                                                                          for i in range(2000)))
    r, root = ingest(tmp_path, "video", p, "data.size=[2000,2000]")
    assert_refused(tmp_path, "video: 2000 CSV rows at data.size 2000x2000 (24 GB)", r,
                   (str(p), "2000 frames", "data.max_read_gb"), root)


# ------------------------------------------------------------------------------------------- vista
def test_vista_params_declaring_a_huge_camera(tmp_path):
    folder = fx.vista_trace(tmp_path / "trace", n=8)
    params = folder / "params.xml"
    text = params.read_text()
    for key, v in (("width", 100000), ("height", 100000)):
        text = text.replace(f'name="{key}" value="{fx.W if key == "width" else fx.H}"', f'name="{key}" value="{v}"')
    params.write_text(text)
    r, root = ingest(tmp_path, "vista", folder)
    assert_refused(tmp_path, "vista: params.xml camera 100000x100000", r,
                   (str(params), "100000x100000", "data.max_frame_mpix"), root)


def test_vista_video_declaring_huge_frames(tmp_path):
    folder = fx.vista_trace(tmp_path / "trace", n=8)
    (folder / "params.xml").unlink()                 # the video's own declaration is then the only one
    avi = folder / "camera_front.avi"
    src = video_declaring(tmp_path / "v", 12000, 16000)
    avi.write_bytes(src.read_bytes())
    r, root = ingest(tmp_path, "vista", folder)
    assert_refused(tmp_path, "vista: camera_front.avi 16000x12000 px", r,
                   (str(avi), "16000x12000", "data.max_frame_mpix"), root)


def test_vista_oversized_params_xml_is_not_read(tmp_path):
    folder = fx.vista_trace(tmp_path / "trace", n=8)
    params = folder / "params.xml"
    with open(params, "ab") as f:                    # 64 MB of trailing spaces (sparse-free but quick)
        f.truncate(64 << 20)
    r, root = ingest(tmp_path, "vista", folder)
    assert_refused(tmp_path, "vista: 64 MB params.xml", r, (str(params), "at most"), root)


# ------------------------------------------------------------------------------------------- checkpoints
def load_checkpoint_child(tmp_path: Path, p: Path) -> dict:
    return run_child(tmp_path, "-c", f"from synbench.io import load_checkpoint; load_checkpoint({str(p)!r})")


def test_checkpoint_with_a_deflated_entry(tmp_path):
    # torch.save's own zip, its tensor entry rewritten deflated: 256 MiB of zeros in ~250 KB, that miniz
    # would inflate whole before torch looks at it
    import torch
    p = tmp_path / "checkpoint.pt"
    n = 256 << 20
    torch.save({"config": {}, "model": {"w": torch.zeros(n, dtype=torch.uint8)}}, tmp_path / "src.pt")
    with zipfile.ZipFile(tmp_path / "src.pt") as src, zipfile.ZipFile(p, "w") as z:
        for info in src.infolist():
            zi = zipfile.ZipInfo(info.filename, date_time=info.date_time)
            zi.compress_type = zipfile.ZIP_DEFLATED if info.filename.endswith("/data/0") else zipfile.ZIP_STORED
            with src.open(info) as fi, z.open(zi, "w", force_zip64=True) as fo:
                while block := fi.read(16 << 20):
                    fo.write(block)
    (tmp_path / "src.pt").unlink()
    assert p.stat().st_size < 1_000_000
    r = load_checkpoint_child(tmp_path, p)
    assert_refused(tmp_path, "checkpoint: 256 MiB entry deflated to ~250 KB", r, (str(p), "compressed"))


def test_legacy_checkpoint_declaring_a_huge_storage(tmp_path):
    # the pre-1.6 format: torch allocates each storage at the element count its pickle declares, then reads it
    import torch
    p = tmp_path / "checkpoint.pt"
    torch.save({"w": torch.zeros(2)}, p, _use_new_zipfile_serialization=False)
    b = bytearray(p.read_bytes())
    i = b.find(b"cpu") + 3                                       # ('storage', FloatStorage, key, 'cpu', numel)
    while b[i:i + 1] != b"K":
        i += 1
    assert b[i + 1] == 2
    b[i:i + 2] = b"\x8a\x05" + (4_000_000_000).to_bytes(5, "little")   # LONG1: 16 GB of float32
    p.write_bytes(bytes(b))
    assert p.stat().st_size < 1000
    r = load_checkpoint_child(tmp_path, p)
    assert_refused(tmp_path, "checkpoint: legacy format declaring a 16 GB storage", r, (str(p), "not a zip"))


# ------------------------------------------------------------------------------------------- parquet
def frames_parquet_of_nulls(path: Path, rows: int, h: int = 480, w: int = 640) -> Path:
    """A frames.parquet with synbench's metadata whose image column holds ``rows`` null h x w frames: one
    16-row chunk written over and over (a few hundred bytes per row group)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    meta = {"kind": "frames", "height": h, "width": w, "n_frames": rows}
    schema = pa.schema([("image", pa.binary(h * w * 3)), ("episode", pa.int32()), ("t", pa.float64())],
                       metadata={b"synbench": json.dumps(meta).encode()})
    k = 16
    chunk = pa.table({"image": pa.array([None] * k, pa.binary(h * w * 3)), "episode": pa.array([0] * k, pa.int32()),
                      "t": pa.array([0.0] * k)}, schema=schema)
    table = pa.concat_tables([chunk] * (rows // k))             # zero-copy: the same 16 rows repeated
    pq.write_table(table, path, row_group_size=1 << 20, compression="zstd")
    return path


def test_frames_parquet_declaring_huge_images(tmp_path):
    p = frames_parquet_of_nulls(tmp_path / "frames.parquet", rows=64_000)     # 64000 x 921600 B = 59 GB
    assert p.stat().st_size < 200_000
    r = run_child(tmp_path, "-c", f"from synbench.io import read_frames; read_frames({str(p)!r})")
    assert_refused(tmp_path, "frames.parquet: 64000 null 480x640 frames (59 GB)", r,
                   (str(p), "64000 rows", "'image'", "memory"))


def test_parquet_table_declaring_huge_rows(tmp_path):
    # read_parquet (episodes, history, saliency tables): the same file through the generic reader
    p = frames_parquet_of_nulls(tmp_path / "episodes.parquet", rows=64_000)
    r = run_child(tmp_path, "-c", f"from synbench.io import read_parquet; read_parquet({str(p)!r})")
    assert_refused(tmp_path, "episodes.parquet: 64000 null 921600-byte rows (read_parquet)", r,
                   (str(p), "64000 rows", "memory"))


def test_frames_parquet_whose_metadata_disagrees(tmp_path):
    p = frames_parquet_of_nulls(tmp_path / "frames.parquet", rows=64, h=40, w=60)
    import pyarrow.parquet as pq
    t = pq.read_table(p)
    md = dict(t.schema.metadata)
    md[b"synbench"] = json.dumps({"kind": "frames", "height": 40000, "width": 60000, "n_frames": 64}).encode()
    pq.write_table(t.replace_schema_metadata(md), p)
    r = run_child(tmp_path, "-c", f"from synbench.io import read_frames; read_frames({str(p)!r})")
    assert_refused(tmp_path, "frames.parquet: metadata says 40000x60000 frames", r,
                   (str(p), "40000x60000", "fixed_size_binary[7200]"))
