"""render stage: a look at roadsim without training anything.

Writes under paths.results/figures/:
- roadsim_contact_sheet.png: roadsim.preview.columns frames, summer row above winter row at the very
  same poses (the paper's dataset figure), each titled with the road curvature under the car;
- roadsim_birdseye.png: one training road from above with the expert's path (and a car holding the
  wheel straight, which leaves the road), and below it the expert's lateral offset against the crash
  limits of docs/science.md §5 with the road curvature.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from synbench import console
from synbench.data.sources.sim import season_seed
from synbench.io import atomic_path, refuse_overwrite
from synbench.roadsim import Camera, Fleet, make_roads, render_views


def run(cfg: DictConfig) -> dict:
    rc = cfg.roadsim
    out = Path(cfg.paths.results) / "figures"
    sheet, bev = out / "roadsim_contact_sheet.png", out / "roadsim_birdseye.png"
    for p in (sheet, bev):
        refuse_overwrite(p, bool(cfg.overwrite))
    import matplotlib
    matplotlib.use("Agg")
    cam = Camera.from_cfg(rc.camera)
    seed = season_seed(int(cfg.seed), "summer")       # the summer training roads of `ingest`
    cols = int(rc.preview.columns)
    roads = make_roads(rc, "train", cols, seed)
    poses = expert_poses(roads, cam, rc, seed)
    frames = {s: render_views(roads, cam, poses["x"], poses["y"], poses["yaw"], s, rc) for s in ("summer", "winter")}
    _save(contact_sheet(frames, poses["road_curvature"]), sheet)
    fig, info = birdseye(roads[0], cam, rc, seed, int(rc.preview.steps))
    _save(fig, bev)
    console.out.print(f"[green]wrote[/] {sheet} and {bev}")
    return {"contact_sheet": str(sheet), "birdseye": str(bev), "height": cam.height, "width": cam.width, **info}


def expert_poses(roads, cam, rc, seed: int) -> dict:
    """Car j drives road j with the expert for 30 + 25 j steps (varied spots along the roads)."""
    fleet = Fleet(roads, cam, rc, "summer", seed)
    stops = 30 + 25 * np.arange(len(roads))
    keep = {k: np.zeros(len(roads)) for k in ("x", "y", "yaw", "road_curvature")}
    for step in range(int(stops.max()) + 1):
        st = fleet.state()
        for k in keep:
            keep[k] = np.where(stops == step, st[k], keep[k])
        fleet.step(fleet.expert())
    return keep


def contact_sheet(frames: dict, kappa: np.ndarray):
    import matplotlib.pyplot as plt

    n, h, w, _ = frames["summer"].shape
    fig, axes = plt.subplots(2, n, figsize=(2.4 * n, 2 * 2.4 * h / w + 0.9), squeeze=False)
    for r, season in enumerate(("summer", "winter")):
        for j in range(n):
            ax = axes[r, j]
            ax.imshow(frames[season][j], interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(f"κ = {kappa[j] * 1000:+.1f} /km", fontsize=8)
            if j == 0:
                ax.set_ylabel(season, fontsize=9)
    fig.suptitle(f"roadsim frames ({h}x{w} px): summer above, winter below, same poses", fontsize=9)
    fig.tight_layout()
    return fig


def birdseye(road, cam, rc, seed: int, steps: int):
    """Top view of ``road`` with the expert's and a straight-wheel car's paths; lateral offset below."""
    import matplotlib.pyplot as plt

    fleet = Fleet([road, road], cam, rc, "summer", seed)
    trace = []
    for _ in range(steps):
        st = fleet.state()
        trace.append({k: st[k].copy() for k in ("x", "y", "s", "lateral_offset", "road_curvature", "crashed")})
        cmd = fleet.expert()
        cmd[1] = 0.0                                   # car 1 holds the wheel straight
        fleet.step(cmd)
    tr = {k: np.stack([t[k] for t in trace]) for k in trace[0]}   # (steps, 2)
    live = ~tr["crashed"]
    fig, (a0, a1) = plt.subplots(2, 1, figsize=(8, 8.5), gridspec_kw={"height_ratios": [2.2, 1]})
    s_end = min(road.length, float(tr["s"][:, 0].max()) + 60)
    s = np.linspace(0, s_end, 2000)
    half = float(rc.road.lane_width_m) + float(rc.road.shoulder_m)
    for d, style in ((half, "k-"), (-half, "k-"), (0.0, "k--")):
        x, y, _ = road.pose(s, d)
        a0.plot(x, y, style, lw=0.8 if d else 0.5)
    x, y, _ = road.pose(s, float(rc.road.lane_center_m))
    a0.plot(x, y, color="0.6", lw=0.5, label="lane centre (reference path)")
    a0.plot(tr["x"][live[:, 0], 0], tr["y"][live[:, 0], 0], "g-", lw=1.2, label="expert")
    m = live[:, 1]
    a0.plot(tr["x"][m, 1], tr["y"][m, 1], "r-", lw=1.0, label="wheel held straight")
    crash_i = int(m.sum())
    if crash_i < steps:
        a0.plot(tr["x"][crash_i - 1, 1], tr["y"][crash_i - 1, 1], "rx", ms=9, label="crash")
    a0.set_aspect("equal")
    a0.set_xlabel("x, m")
    a0.set_ylabel("y, m")
    a0.legend(fontsize=8, loc="best")
    a0.set_title(f"road {road.road_id}: {road.length:.0f} m, |κ| ≤ {np.abs(road.kappa).max() * 1000:.1f} /km", fontsize=9)
    lim = float(rc.crash.road_width_m) / 2
    a1.plot(tr["s"][:, 0], tr["lateral_offset"][:, 0], "g-", lw=1, label="expert lateral offset")
    a1.axhline(lim, color="r", lw=0.6, ls=":", label="crash limit")
    a1.axhline(-lim, color="r", lw=0.6, ls=":")
    a1.set_xlabel("arc length s, m")
    a1.set_ylabel("lateral offset, m")
    b = a1.twinx()
    b.plot(tr["s"][:, 0], tr["road_curvature"][:, 0] * 1000, color="0.5", lw=0.8)
    b.set_ylabel("road curvature, 1/km", color="0.4")
    a1.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    info = {"expert_steps": steps, "expert_crashed": bool(tr["crashed"][-1, 0]),
            "expert_max_abs_lateral_m": float(np.abs(tr["lateral_offset"][:, 0]).max()),
            "straight_wheel_crash_step": crash_i if crash_i < steps else None}
    return fig, info


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=150)
    plt.close(fig)
