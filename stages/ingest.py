"""ingest stage: a source (roadsim or a real recording) -> data/<name>/frames.parquet + episodes.parquet.

The summary names what the recording holds that a user must know: the split (blocks, guard
frames), the curvature range (p0.5 / p99.5, 1/km), grayscale frames converted (data.allow_gray),
frames a reader dropped by its documented rule (VISTA's speed and curvature limits) and frames
with speed <= 0 (kept as recorded).
"""
from __future__ import annotations

from omegaconf import DictConfig

from synbench import console
from synbench.contract import ingest_geometry
from synbench.data.readers_common import curvature_range
from synbench.data.recording import Recording
from synbench.data.sources import get_reader
from synbench.data.validate import validate_recording
from synbench.errors import UserError
from synbench.io import atomic_path, provenance, refuse_overwrite, write_frames, write_parquet
from synbench.paths import dataset_dir
from synbench.seeding import seed_everything


def run(cfg: DictConfig) -> dict:
    out = dataset_dir(cfg)
    refuse_overwrite(out / "frames.parquet", bool(cfg.overwrite))
    seed_everything(int(cfg.seed))
    rec = get_reader(str(cfg.source))(cfg)
    validate_recording(rec)
    if str(cfg.source) != "sim":
        check_held_out(rec, cfg)
    meta = {**provenance(cfg), **rec.meta, **ingest_geometry(cfg), "source": str(cfg.source), "origin": rec.origin}
    with atomic_path(out) as tmp:   # both files appear together or not at all
        tmp.mkdir()
        write_frames(tmp / "frames.parquet", rec.images, rec.columns, meta)
        write_parquet(rec.episodes, tmp / "episodes.parquet", {"kind": "episodes", **provenance()})
    n, h, w, _ = rec.images.shape
    frames_by_split = {str(k): int(v) for k, v in rec.episodes.groupby("split")["n_frames"].sum().items()}
    lo, hi = curvature_range(rec.columns["curvature"])
    report = rec.meta.get("report") or {}
    summary = {"dataset": str(out), "frames": int(n), "episodes": int(len(rec.episodes)),
               "height": int(h), "width": int(w), "source": str(cfg.source), "frames_by_split": frames_by_split,
               "curvature_p0.5_per_km": lo, "curvature_p99.5_per_km": hi, **report}
    console.out.print(f"[green]ingested[/] {n} frames ({h}x{w}) in {len(rec.episodes)} episodes -> {out}")
    console.out.print("  frames by split: " + ", ".join(f"{k} {v}" for k, v in sorted(frames_by_split.items()))
                      + ("  (guard: kept in frames.parquet, used by neither training nor validation)"
                         if "guard" in frames_by_split else ""))
    console.out.print(f"  curvature p0.5 / p99.5: {lo:+.1f} / {hi:+.1f} 1/km")
    if "gray_converted" in report:
        g = report["gray_converted"]
        console.out.print(f"  [yellow]{g['count']} grayscale frames converted to RGB[/] (data.allow_gray), first: "
                          + "; ".join(g["first"]))
    if "dropped" in report:
        r = report["dropped"]
        console.out.print(f"  [yellow]{r['count']} frames dropped[/]: {r['why']}; first rows: "
                          + ", ".join(map(str, r["first_rows"])))
    if "nonpositive_speed" in report:
        s = report["nonpositive_speed"]
        console.out.print(f"  [yellow]{s['count']} frames with speed <= 0[/] (kept as recorded), first rows: "
                          + ", ".join(map(str, s["first_rows"])))
    return summary


def check_held_out(rec: Recording, cfg: DictConfig) -> None:
    """A real recording must give both a training and a validation block (unless data.val_fraction=0)."""
    d = cfg.data
    splits = set(rec.episodes["split"])
    if float(d.val_fraction) <= 0 or {"train", "val"} <= splits:
        return
    sp = rec.meta["split"]
    if sp["block_s"] is None:
        raise UserError(f"{rec.origin}: {sp['drives']} drive(s) cannot give both a training and a validation "
                        f"episode: record at least 2 drives (split by gaps > data.max_gap_s={d.max_gap_s} s) or "
                        "set data.block_s")
    if sp["blocks"] >= 2:
        raise UserError(f"{rec.origin}: data.guard_s={sp['guard_s']:g} s leaves no training frame beside the "
                        "validation block(s): lower data.guard_s")
    raise UserError(f"{rec.origin}: {sp['seconds']:.1f} s in {sp['drives']} drive(s) makes {sp['blocks']} block(s) of "
                    f"data.block_s={sp['block_s']:g} s, too short for a training and a validation block: a drive "
                    f"must be at least {2 * sp['block_s']:g} s long (or lower data.block_s)")
