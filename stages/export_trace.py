"""export-trace stage: a frames dataset (a roadsim recording) -> VISTA 2 trace folders, one per episode.

Reads data/<name>/frames.parquet (name = data.name or <source>-<season>); writes
<data.trace.out or paths.data/<name>-vista>/episode_NNNN/ with camera_front.avi (data.trace.codec),
camera_front.csv, speed.csv, imu.csv, params.xml and (when the frames carry lateral_offset and
heading_error) synbench_lane.csv (see synbench.data.vista_trace), so the same
world can be driven in VISTA (``sim=vista``) or read back with ``source=vista``.

VISTA can only show what the recording saw: a car off the recorded pose sees black where the recorded
camera did not look. A roadsim recording is therefore exported, by default, from a wider camera (same
focal length, ``data.trace.margin`` px around the recorded frame: roadsim's renders at the recorded
poses, whose centre is checked to be the recorded frame bit for bit), and synbench_view.json says where
the recorded frame lies, so sim=vista hands the policy that part of VISTA's render.
"""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
from omegaconf import DictConfig

from synbench import console
from synbench.data.gpl import can_render, rendered_views
from synbench.data.synthesis import view_margin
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
    wide = wide_camera(cfg, src, images.shape[1:3], df, meta, episodes, intr)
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
            frames, cam_intr, view = images[rows], {k: float(intr[k]) for k in INTRINSICS}, None
            if wide is not None:
                frames, cam_intr, view = wide.frames(src, e, rows, images)
            write_trace(folder, frames, t, df["speed"].to_numpy()[rows], df["curvature"].to_numpy()[rows],
                        cam_intr, fps=1.0 / float(np.median(dt)), codec=str(tc.codec), lane=lane, view=view)
            written.append(folder.name)
        write_json({"source": str(src), "episodes": episodes, "margin_px": None if wide is None else list(wide.margin),
                    **provenance(cfg)}, tmp / "export.json")
    console.out.print(f"[green]exported[/] {len(written)} VISTA traces -> {out}")
    return {"traces": str(out), "episodes": len(written), "frames": int(df["episode"].isin(episodes).sum()),
            "codec": str(tc.codec), "margin_px": None if wide is None else list(wide.margin)}


class WideCamera:
    """roadsim's camera widened by margin (rows, columns) px on each side at the same focal length, and its
    renders at a recording's poses."""

    def __init__(self, meta, eps, df, margin: tuple[int, int], covers: dict):
        from omegaconf import OmegaConf

        from synbench.roadsim import Camera

        c0 = Camera.from_cfg(OmegaConf.create(meta["roadsim"]).camera)
        w = c0.width + 2 * margin[1]
        self.cam = Camera(c0.height + 2 * margin[0], w, float(np.degrees(2 * np.arctan(w / 2 / c0.fx))),
                          c0.pitch_deg, c0.height_m, c0.max_dist_m)
        season = eps.set_index("episode")["season"]
        self.views = rendered_views(meta, eps, lambda e: str(season.loc[e]), self.cam)
        self.df, self.margin, self.covers, self.hw = df, margin, covers, (c0.height, c0.width)

    def frames(self, src, e: int, rows: np.ndarray, images: np.ndarray):
        """(uint8 (N, H', W', 3) renders at episode e's recorded poses, their intrinsics, synbench_view.json)."""
        x, y, yaw = (self.df[k].to_numpy()[rows] for k in ("x", "y", "yaw"))
        chunks = np.array_split(np.arange(len(rows)), max(1, len(rows) // 256))
        out = np.concatenate([self.views(SimpleNamespace(episode=e, x=x[c], y=y[c], yaw=yaw[c])) for c in chunks])
        (mv, mh), (h, w) = self.margin, self.hw
        same = (out[:, mv:mv + h, mh:mh + w] == images[rows]).all(axis=(1, 2, 3))
        if not same.all():
            frame = int(self.df["frame"].to_numpy()[rows][int(np.flatnonzero(~same)[0])])
            raise UserError(f"{src}: episode {e}, frame {frame}: the recorded frame is not roadsim's render at its "
                            "recorded pose (edited or augmented frames?), so no margin can be rendered around it; "
                            "export the frames as recorded with data.trace.margin=null")
        intr = {k: float(v) for k, v in self.cam.intrinsics().items()}
        view = {"box": [mh, mv, mh + w, mv + h], "recorded_hw": [h, w], "margin_px": [mv, mh], "covers": self.covers}
        return out, intr, view


def wide_camera(cfg, src, hw, df, meta, episodes, intr) -> WideCamera | None:
    """The camera data.trace.margin asks for, or None (margin null, or a recording roadsim cannot re-render:
    said in one line)."""
    m = cfg.data.trace.get("margin")
    if m is None:
        return None
    eps = read_parquet(src.parent / "episodes.parquet")
    if not can_render(meta, eps) or not {"x", "y", "yaw", "frame"} <= set(df.columns):
        console.out.print(f"[yellow]no margin[/]: {src} is not a roadsim recording, so nothing can be rendered "
                          "around its frames: in VISTA a car off the recorded pose sees black where the recording "
                          "did not look")
        return None
    fwd = m.get("forward_m")
    if fwd is None:     # half the longest step between frames: the farthest a car can be from its nearest frame
        step = [np.max(df["speed"].to_numpy()[r][:-1] * np.diff(df["t"].to_numpy()[r]), initial=0.0)
                for r in (np.flatnonzero(df["episode"].to_numpy() == e) for e in episodes)]
        fwd = max(step) / 2
    covers = {"lateral_m": float(m.lateral_m), "yaw_rad": float(m.yaw_rad), "forward_m": float(fwd)}
    return WideCamera(meta, eps, df, view_margin(intr, int(hw[0]), int(hw[1]), **covers), covers)
