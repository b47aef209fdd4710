"""export-trace stage: a frames dataset (a roadsim recording) -> VISTA 2 trace folders, one per episode.

Reads data/<name>/frames.parquet (name = data.name or <source>-<season>); writes
<data.trace.out or paths.data/<name>-vista>/episode_NNNN/ with camera_front.avi (data.trace.codec),
camera_front.csv, speed.csv, imu.csv, params.xml and (when the frames carry lateral_offset and
heading_error) synbench_lane.csv (see synbench.data.vista_trace), so the same
world can be driven in VISTA (``sim=vista``) or read back with ``source=vista``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from synbench import console
from synbench.data.vista_trace import write_trace
from synbench.errors import UserError
from synbench.io import atomic_path, provenance, read_frames, read_parquet, refuse_overwrite, write_json
from synbench.paths import dataset_dir, dataset_name

INTRINSICS = ("fx", "fy", "cx", "cy", "height_m", "pitch_rad")


def run(cfg: DictConfig) -> dict:
    tc = cfg.data.trace
    name = dataset_name(cfg)
    src = dataset_dir(cfg, name) / "frames.parquet"
    out = Path(str(tc.out)) if tc.get("out") else Path(cfg.paths.data) / f"{name}-vista"
    refuse_overwrite(out, bool(cfg.overwrite))
    images, df, meta = read_frames(src)
    intr = meta.get("camera")
    if not isinstance(intr, dict) or not set(INTRINSICS) <= set(intr):
        raise UserError(f"{src}: metadata 'camera' lacks the intrinsics {', '.join(INTRINSICS)} a trace needs")
    episodes = sorted(int(e) for e in df["episode"].unique())
    if tc.get("episodes") is not None:
        want = [int(e) for e in tc.episodes]
        missing = sorted(set(want) - set(episodes))
        if missing:
            raise UserError(f"data.trace.episodes: episode {missing[0]} is not in {src}")
        episodes = want
    if tc.get("split") is not None:
        eps = read_parquet(src.parent / "episodes.parquet")
        keep = set(eps.loc[eps["split"] == str(tc.split), "episode"].astype(int))
        episodes = [e for e in episodes if e in keep]
    if not episodes:
        raise UserError(f"{src}: no episode to export (data.trace.episodes / data.trace.split select none)")
    written = []
    with atomic_path(out) as tmp:
        tmp.mkdir()
        for e in episodes:
            rows = np.flatnonzero(df["episode"].to_numpy() == e)
            t = df["t"].to_numpy()[rows]
            dt = np.diff(t)
            if len(rows) < 2 or (dt <= 0).any():
                raise UserError(f"{src}: episode {e}: needs >= 2 frames with increasing t to make a trace")
            if dt.max() >= 0.2:
                raise UserError(f"{src}: episode {e}: frames {dt.max():.3f} s apart; VISTA splits traces at gaps "
                                ">= 0.2 s")
            folder = tmp / f"episode_{e:04d}"
            lane = (tuple(df[k].to_numpy()[rows] for k in ("lateral_offset", "heading_error"))
                    if {"lateral_offset", "heading_error"} <= set(df.columns) else None)
            write_trace(folder, images[rows], t, df["speed"].to_numpy()[rows], df["curvature"].to_numpy()[rows],
                        {k: float(intr[k]) for k in INTRINSICS}, fps=1.0 / float(np.median(dt)), codec=str(tc.codec),
                        lane=lane)
            written.append(folder.name)
        write_json({"source": str(src), "episodes": episodes, **provenance(cfg)}, tmp / "export.json")
    console.out.print(f"[green]exported[/] {len(written)} VISTA traces -> {out}")
    return {"traces": str(out), "episodes": len(written), "frames": int(df["episode"].isin(episodes).sum()),
            "codec": str(tc.codec)}
