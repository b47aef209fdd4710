"""Guided Policy Learning: recovery snippets that start off the recorded path.

A snippet starts at a recorded frame j0 with the car displaced by (lateral d0, yaw e0) from the
recorded pose (the reference path is the recorded trajectory, as in VISTA). A privileged
recovery controller — roadsim's expert law (synbench.roadsim.expert.expert_command) without its
noise, wander and preview: curvature feed-forward plus lateral/heading feedback —

    kappa = kappa_ref - (omega / v)^2 d - (2 zeta omega / v) e

(linearised: d'' = -omega^2 d - 2 zeta omega d', a damped return to the path) drives the car back
with exact arcs at the recorded speed. Each step's view is that of the nearest recorded frame
ahead (at most half a frame's spacing away, as in VISTA-1), seen from the car's offset (d, e):
rendered exactly by roadsim for sim recordings, synthesised by the ground-plane homography for
real ones. The label is the controller's command at that frame.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from synbench.roadsim.expert import expert_command
from synbench.roadsim.vehicle import arc_step, wrap_angle

#: views(ref_rows (L,), lateral (L,), yaw (L,), x (L,), y (L,), heading (L,), episode row) -> uint8 (L, H, W, 3)
ViewFn = Callable[..., np.ndarray]
#: the recovery controller's speed floor, m/s: its gains grow as 1/v, kept finite when nearly stopped
MIN_SPEED = 0.5


@dataclass
class Snippet:
    """One recovery snippet (L frames). ref: recorded row shown at each step; d, e: offset from it;
    x, y, yaw: car pose; kappa: label (1/m); speed (m/s); t (s from the snippet start)."""
    episode: int
    start_row: int
    lateral0: float
    yaw0: float
    ref: np.ndarray
    d: np.ndarray
    e: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    kappa: np.ndarray
    speed: np.ndarray
    t: np.ndarray


def drive_snippet(ref: dict, rows: np.ndarray, start: int, lateral0: float, yaw0: float, length: int,
                  omega: float, zeta: float, search: int = 20) -> Snippet:
    """Drive the recovery controller from recorded row rows[start] displaced by (lateral0, yaw0).

    ref: dict of (N,) arrays x, y, yaw, curvature, speed, t of the whole recording; rows: the
    episode's rows in order. The snippet stops early at the episode's last frame.
    """
    k = start
    x0, y0, h0 = ref["x"][rows[k]], ref["y"][rows[k]], ref["yaw"][rows[k]]
    X, Y, H = x0 - np.sin(h0) * lateral0, y0 + np.cos(h0) * lateral0, h0 + yaw0
    out = {n: [] for n in ("ref", "d", "e", "x", "y", "yaw", "kappa", "speed", "t")}
    t = 0.0
    for _ in range(length):
        r = rows[k]
        dx, dy = X - ref["x"][r], Y - ref["y"][r]
        d = -np.sin(ref["yaw"][r]) * dx + np.cos(ref["yaw"][r]) * dy
        e = float(wrap_angle(H - ref["yaw"][r]))
        v = float(ref["speed"][r])
        kappa = float(expert_command(float(ref["curvature"][r]), d, e, max(v, MIN_SPEED), omega, zeta))
        for n, val in zip(out, (r, d, e, X, Y, H, kappa, v, t)):
            out[n].append(val)
        if k + 1 >= len(rows):
            break
        dt = float(ref["t"][rows[k + 1]] - ref["t"][r])
        X, Y, H = arc_step(X, Y, H, kappa, v * dt)
        t += dt
        lo, hi = k, min(k + search, len(rows))          # nearest recorded pose ahead (monotone)
        cand = rows[lo:hi]
        k = lo + int(np.argmin((ref["x"][cand] - X) ** 2 + (ref["y"][cand] - Y) ** 2))
    arr = {n: np.asarray(v) for n, v in out.items()}
    return Snippet(episode=-1, start_row=int(rows[start]), lateral0=float(lateral0), yaw0=float(yaw0),
                   ref=arr["ref"].astype(np.int64), **{n: arr[n].astype(np.float64) for n in
                                                        ("d", "e", "x", "y", "yaw", "kappa", "speed", "t")})


def plan_snippets(episode_rows: dict[int, np.ndarray], gcfg: Any, total_frames: int, seed: int):
    """(episode, start index, lateral0, yaw0) per snippet: ratio * total_frames / snippet_len snippets,
    episodes drawn in proportion to their usable length, offsets uniform in +-max (seeded)."""
    L = int(gcfg.snippet_len)
    usable = {e: len(r) - 1 for e, r in episode_rows.items() if len(r) >= 2}
    if not usable:
        return []
    n = int(round(float(gcfg.ratio) * total_frames / L))
    rng = np.random.default_rng([int(seed), 0x6B1])
    eps = np.array(sorted(usable))
    w = np.array([usable[e] for e in eps], np.float64)
    plan = []
    for e in rng.choice(eps, size=n, p=w / w.sum()):
        nrow = len(episode_rows[int(e)])
        start = int(rng.integers(0, max(nrow - L, 0) + 1))
        plan.append((int(e), start, float(rng.uniform(-1, 1) * float(gcfg.lateral_max_m)),
                     float(rng.uniform(-1, 1) * float(gcfg.yaw_max_rad))))
    return plan


def make_snippets(ref: dict, episode_rows: dict[int, np.ndarray], gcfg: Any, seed: int, views: ViewFn,
                  total_frames: int) -> list[tuple[Snippet, np.ndarray]]:
    """Plan and drive every snippet, then get its views: [(snippet, uint8 (L, H, W, 3))]."""
    out = []
    for e, start, lat0, yaw0 in plan_snippets(episode_rows, gcfg, total_frames, seed):
        sn = drive_snippet(ref, episode_rows[e], start, lat0, yaw0, int(gcfg.snippet_len),
                           float(gcfg.omega), float(gcfg.zeta))
        sn.episode = e
        out.append((sn, views(sn)))
    return out


def synthesised_views(images: np.ndarray, intrinsics: dict) -> ViewFn:
    """Views for real recordings: the reference frame warped by the ground-plane homography."""
    from synbench.data.synthesis import synthesize_view

    def fn(sn: Snippet) -> np.ndarray:
        return synthesize_view(images[sn.ref], intrinsics, sn.d, sn.e)
    return fn


def rendered_views(meta: dict, episodes, season_of: Callable[[int], str], cam=None) -> ViewFn:
    """Views for roadsim recordings: exact renders at the car's world pose on the episode's own road
    (rebuilt from the recording's roadsim config, road_seed and road_id), by the recording's camera or
    ``cam`` (a synbench.roadsim.Camera). The returned fn takes anything with episode, x, y, yaw (m, m, rad)."""
    from omegaconf import OmegaConf

    from synbench.roadsim import Camera, make_roads, render_views

    rc = OmegaConf.create(meta["roadsim"])
    cam = cam or Camera.from_cfg(rc.camera)
    by_ep = episodes.set_index("episode")
    cache: dict[int, Any] = {}

    def fn(sn: Snippet) -> np.ndarray:
        if sn.episode not in cache:
            row = by_ep.loc[sn.episode]
            cache[sn.episode] = make_roads(rc, str(row["split"]), 1, int(row["road_seed"]), start=int(row["road_id"]))[0]
        road = cache[sn.episode]
        n = len(sn.x)
        return render_views([road] * n, cam, sn.x, sn.y, sn.yaw, season_of(sn.episode), rc)
    return fn


def can_render(meta: dict, episodes) -> bool:
    """True when a recording carries what exact roadsim renders need."""
    return "roadsim" in meta and {"road_seed", "road_id", "split"} <= set(episodes.columns)
