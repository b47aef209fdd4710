"""ingest stage: a source (roadsim or a real recording) -> data/<name>/frames.parquet + episodes.parquet."""
from __future__ import annotations

from omegaconf import DictConfig

from synbench import console
from synbench.contract import ingest_geometry
from synbench.data.sources import get_reader
from synbench.data.validate import validate_recording
from synbench.io import atomic_path, provenance, refuse_overwrite, write_frames, write_parquet
from synbench.paths import dataset_dir
from synbench.seeding import seed_everything


def run(cfg: DictConfig) -> dict:
    out = dataset_dir(cfg)
    refuse_overwrite(out / "frames.parquet", bool(cfg.overwrite))
    seed_everything(int(cfg.seed))
    rec = get_reader(str(cfg.source))(cfg)
    validate_recording(rec)
    meta = {**provenance(cfg), **rec.meta, **ingest_geometry(cfg), "source": str(cfg.source), "origin": rec.origin}
    with atomic_path(out) as tmp:   # both files appear together or not at all
        tmp.mkdir()
        write_frames(tmp / "frames.parquet", rec.images, rec.columns, meta)
        write_parquet(rec.episodes, tmp / "episodes.parquet", {"kind": "episodes", **provenance()})
    n, h, w, _ = rec.images.shape
    summary = {"dataset": str(out), "frames": int(n), "episodes": int(len(rec.episodes)),
               "height": int(h), "width": int(w), "source": str(cfg.source)}
    console.out.print(f"[green]ingested[/] {n} frames ({h}x{w}) in {len(rec.episodes)} episodes -> {out}")
    return summary
