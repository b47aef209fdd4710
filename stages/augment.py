"""augment stage: data/<name>/ -> data/<name>-aug/ (same frames schema): the recorded episodes,
photometric copies, and Guided Policy Learning recovery snippets (docs/science.md §4), plus a PNG of recorded
vs recovery views under results/figures/.

Added episodes keep their source episode's split and season; episodes.parquet gains ``kind``
(recorded | photometric | gpl), ``parent`` (source episode) and, for GPL, the start offsets.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from omegaconf import DictConfig

from synbench import console
from synbench.data import gpl
from synbench.data.augment import augment_episode
from synbench.data.readers_common import curvature_range
from synbench.data.recording import Recording
from synbench.data.validate import validate_recording
from synbench.errors import UserError
from synbench.io import (FRAME_COLUMNS, atomic_path, provenance, read_frames, read_parquet, refuse_overwrite,
                         write_frames, write_parquet)
from synbench.paths import dataset_dir, dataset_name

VIEWS = ("auto", "render", "synthesize")


def run(cfg: DictConfig) -> dict:
    a = cfg.augment
    name = dataset_name(cfg)
    src, out = dataset_dir(cfg, name), dataset_dir(cfg, f"{name}-aug")
    refuse_overwrite(out / "frames.parquet", bool(cfg.overwrite))
    images, df, meta = read_frames(src / "frames.parquet")
    eps = read_parquet(src / "episodes.parquet")
    rows = {int(e): np.flatnonzero(df["episode"].to_numpy() == e) for e in eps["episode"]}
    ep_info = eps.set_index("episode")
    parts: list[tuple[np.ndarray, dict, dict]] = []      # (images, columns, episode row) per output episode

    def add(imgs, cols, parent, kind, **extra):
        info = ep_info.loc[parent]
        keep = {k: info[k] for k in info.index if k not in ("n_frames", "length_m", "kind", "parent")}
        parts.append((imgs, cols, {**keep, "kind": kind, "parent": parent, **extra}))

    for e, r in rows.items():
        if a.keep_original:
            add(images[r], {c: df[c].to_numpy()[r] for c in FRAME_COLUMNS}, e, "recorded")
        for c in range(int(a.photometric.copies)):
            aug, _ = augment_episode(images[r], int(a.seq_len), a.photometric, int(cfg.seed), 1_000_000 * (c + 1) + e)
            add(aug, {col: df[col].to_numpy()[r] for col in FRAME_COLUMNS}, e, "photometric")
    snippets = _gpl(cfg, images, df, meta, eps, rows) if a.gpl.enabled else []
    for i, (sn, views) in enumerate(snippets):
        if a.photometric.enabled:
            views, _ = augment_episode(views, int(a.seq_len), a.photometric, int(cfg.seed), 2_000_000 + i)
        r = sn.ref
        cols = {"t": sn.t, "curvature": sn.kappa, "speed": sn.speed, "x": sn.x, "y": sn.y, "yaw": sn.yaw,
                "lateral_offset": df["lateral_offset"].to_numpy()[r] + sn.d,
                "heading_error": df["heading_error"].to_numpy()[r] + sn.e, "season": df["season"].to_numpy()[r]}
        add(views, cols, sn.episode, "gpl", start_frame=int(df["frame"].iloc[sn.start_row]),
            lateral0_m=sn.lateral0, yaw0_rad=sn.yaw0)
    if not parts:
        raise UserError("augment: nothing to write (augment.keep_original=false, no copies and no GPL snippets)")
    rec = _assemble(parts, meta, str(src))
    validate_recording(rec)
    figure = _figure(cfg, name, images, snippets, df["curvature"].to_numpy()) if (a.figure and snippets) else None
    with atomic_path(out) as tmp:
        tmp.mkdir()
        fmeta = {**provenance(cfg), **{k: v for k, v in meta.items() if k not in ("config", "config_hash")},
                 "augmented_from": str(src)}
        write_frames(tmp / "frames.parquet", rec.images, rec.columns, fmeta)
        write_parquet(rec.episodes, tmp / "episodes.parquet", {"kind": "episodes", **provenance()})
    n_in, n_out = len(df), rec.images.shape[0]
    summary = {"dataset": str(out), "frames_in": int(n_in), "frames_out": int(n_out), "ratio": n_out / max(n_in, 1),
               "gpl_snippets": len(snippets), "gpl_frames": int(sum(len(s.t) for s, _ in snippets)),
               "views": _views_mode(cfg, meta, eps) if snippets else None, "figure": str(figure) if figure else None}
    console.out.print(f"[green]augmented[/] {n_in} -> {n_out} frames ({len(snippets)} recovery snippets) -> {out}")
    return summary


def _views_mode(cfg, meta, eps) -> str:
    mode = str(cfg.augment.gpl.views)
    if mode not in VIEWS:
        raise UserError(f"augment.gpl.views={mode!r} is not valid; valid: {', '.join(VIEWS)}")
    if mode == "auto":
        return "render" if gpl.can_render(meta, eps) else "synthesize"
    if mode == "render" and not gpl.can_render(meta, eps):
        raise UserError("augment.gpl.views=render needs a roadsim recording (meta 'roadsim', episodes road_seed/road_id)")
    return mode


def _gpl(cfg, images, df, meta, eps, rows):
    mode = _views_mode(cfg, meta, eps)
    ref = {c: df[c].to_numpy(dtype=np.float64) for c in ("x", "y", "yaw", "curvature", "speed", "t")}
    for c, v in ref.items():
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise UserError(f"frames.parquet: row {int(bad[0])}: column {c!r} is not finite (GPL needs poses; "
                            "re-ingest with this version, which dead-reckons them)")
    if mode == "render":
        season = eps.set_index("episode")["season"]
        views = gpl.rendered_views(meta, eps, lambda e: str(season.loc[e]))
    else:
        intr = meta.get("camera")
        if not isinstance(intr, dict) or not {"fx", "fy", "cx", "cy", "height_m", "pitch_rad"} <= set(intr):
            raise UserError("frames.parquet: metadata 'camera' lacks the intrinsics view synthesis needs")
        views = gpl.synthesised_views(images, intr)
    return gpl.make_snippets(ref, rows, cfg.augment.gpl, int(cfg.seed), views, len(df))


def _assemble(parts, meta, origin) -> Recording:
    images = np.concatenate([p[0] for p in parts])
    cols: dict[str, list] = {c: [] for c in FRAME_COLUMNS}
    ep_rows = []
    for i, (imgs, c, info) in enumerate(parts):
        n = len(imgs)
        t = np.asarray(c["t"], np.float64)
        for k in FRAME_COLUMNS:
            if k == "episode":
                cols[k].append(np.full(n, i, np.int32))
            elif k == "frame":
                cols[k].append(np.arange(n, dtype=np.int32))
            elif k == "t":
                cols[k].append(t - t[0])
            else:
                cols[k].append(np.broadcast_to(np.asarray(c[k]), (n,)))
        ds = np.diff(t) * 0.5 * (np.asarray(c["speed"])[1:] + np.asarray(c["speed"])[:-1])
        ep_rows.append({"episode": i, "n_frames": n, "length_m": float(ds.sum()), **info})
    columns = {k: np.concatenate(v) for k, v in cols.items()}
    columns["season"] = columns["season"].astype(object)
    return Recording(images, columns, pd.DataFrame(ep_rows), meta, origin=origin)


def _figure(cfg, name: str, images, snippets, curvature) -> Path:
    """results/figures/gpl_<name>.png: per snippet, the recorded frame and the recovery views over time;
    below, every snippet's recovery command (1/km) against the recording's curvature range (p0.5..p99.5)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chosen = snippets[: int(cfg.augment.figure_snippets)]
    cols = 5
    fig = plt.figure(figsize=(2.6 * cols, 1.25 * len(chosen) + 2.4))
    grid = fig.add_gridspec(len(chosen) + 1, cols, height_ratios=[1.0] * len(chosen) + [1.6])
    for i, (sn, views) in enumerate(chosen):
        row = [fig.add_subplot(grid[i, j]) for j in range(cols)]
        steps = np.linspace(0, len(views) - 1, cols - 1).round().astype(int)
        row[0].imshow(images[sn.start_row])
        row[0].set_title("recorded", fontsize=7)
        for ax, k in zip(row[1:], steps):
            ax.imshow(views[k])
            ax.set_title(f"t={sn.t[k]:.1f}s d={sn.d[k]:+.2f}m e={np.degrees(sn.e[k]):+.1f}° "
                         f"κ={sn.kappa[k] * 1000:+.1f}/km", fontsize=6)
        for ax in row:
            ax.axis("off")
    ax = fig.add_subplot(grid[len(chosen), :])
    lo, hi = curvature_range(curvature)
    ax.axhspan(lo, hi, color="0.85", label=f"recording p0.5..p99.5 ({lo:+.0f}..{hi:+.0f} /km)")
    for sn, _ in snippets:
        ax.plot(sn.t, sn.kappa * 1000, lw=0.6, color="C0", alpha=0.5)
    ax.plot([], [], color="C0", label=f"recovery commands ({len(snippets)} snippets)")
    ax.set_xlabel("time in snippet, s", fontsize=7)
    ax.set_ylabel("curvature, 1/km", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.legend(fontsize=6, loc="best")
    fig.suptitle(f"GPL recovery snippets of {name}: recorded view, then the recovery controller's views", fontsize=8)
    fig.tight_layout()
    path = Path(cfg.paths.results) / "figures" / f"gpl_{name}.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130, format="png")
    plt.close(fig)
    return path
