"""``source=sim``: a recording driven by roadsim's expert on procedural roads (no data needed).

Per season, roadsim.dataset.train_episodes + val_episodes cars each drive their own road (train and
val roads come from disjoint seed streams; test roads are left for closed loop), all of a split in one
batched Fleet. Each episode spawns with a small seeded lateral/heading offset that the expert
recovers from. The ``curvature`` label is the curvature the expert commanded at that frame (what
was driven, as yaw_rate / speed is for real recordings); pose, lateral offset and heading error are
exact. season=all records both seasons (summer first) into one recording; its summer part equals
the season=summer recording and its winter part the season=winter one, apart from episode numbers.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from omegaconf import OmegaConf

from synbench.data.recording import Recording
from synbench.errors import UserError
from synbench.roadsim import SEASONS, Camera, Fleet, make_roads
from synbench.seeding import SPAWN_RECORDING, spawn_offsets

SEASON_CODE = {"summer": 1, "winter": 2}


def season_seed(seed: int, season: str) -> int:
    """The road/noise seed of one season: each season has its own roads, fixed by (seed, season)."""
    return int(np.random.SeedSequence([int(seed), SEASON_CODE[season]]).generate_state(1)[0])


def read(cfg) -> Recording:
    """Drive the expert and record; sizes from roadsim.dataset, world from roadsim.*."""
    rc = cfg.roadsim
    dset = rc.dataset
    seasons = SEASONS if str(cfg.season) == "all" else (str(cfg.season),)
    cam = Camera.from_cfg(rc.camera)
    frames, dt = int(dset.frames), float(rc.dt)
    plan = [("train", int(dset.train_episodes)), ("val", int(dset.val_episodes))]
    if frames < 1 or min(n for _, n in plan) < 0 or sum(n for _, n in plan) < 1:
        raise UserError("roadsim.dataset: frames and train_episodes + val_episodes must be >= 1")
    need = float(rc.spawn.s_m) + frames * dt * (float(rc.car.speed) + float(rc.car.speed_spread)) \
        + float(rc.road.end_margin_m)
    if need > float(rc.road.length_m):
        raise UserError(f"roadsim.road.length_m={float(rc.road.length_m)} is too short for roadsim.dataset.frames="
                        f"{frames} at this speed: episodes need {need:.0f} m")
    n_ep = len(seasons) * sum(n for _, n in plan)
    images = np.empty((n_ep * frames, cam.height, cam.width, 3), np.uint8)
    keys = ("t", "curvature", "speed", "x", "y", "yaw", "lateral_offset", "heading_error")
    cols = {k: np.empty(n_ep * frames) for k in keys}
    season_col = np.empty(n_ep * frames, dtype=object)
    episodes, ep0 = [], 0
    for season in seasons:
        rseed, local0 = season_seed(int(cfg.seed), season), 0
        for split, n in plan:
            if n == 0:
                continue
            roads = make_roads(rc, split, n, rseed)
            local = local0 + np.arange(n)                     # names the episodes' random streams
            fleet = Fleet(roads, cam, rc, season, rseed, episodes=local)
            lat, yaw = spawn_offsets(rseed, local, float(dset.lateral_jitter_m), float(dset.yaw_jitter_rad),
                                     SPAWN_RECORDING)
            fleet.reset(lateral=lat, yaw=yaw)
            rows = (ep0 + np.arange(n))[:, None] * frames + np.arange(frames)[None, :]   # (n, frames)
            for f in range(frames):
                st = fleet.state()
                images[rows[:, f]] = fleet.observe()
                kappa = fleet.expert()
                for k in keys:
                    cols[k][rows[:, f]] = kappa if k == "curvature" else st[k]
                fleet.step(kappa)
            st = fleet.state()
            if st["crashed"].any():
                bad = int(np.flatnonzero(st["crashed"])[0])
                raise UserError(f"roadsim: the expert left the road on {split} road {bad} ({season}); lower "
                                f"roadsim.dataset.lateral_jitter_m or roadsim.expert.noise_kappa/wander_m")
            season_col[rows.ravel()] = season
            for j in range(n):
                episodes.append({"episode": ep0 + j, "split": split, "n_frames": frames, "season": season,
                                 "source": "sim", "road_id": j, "road_seed": rseed,
                                 "length_m": float(st["distance"][j])})
            ep0, local0 = ep0 + n, local0 + n
    cols["episode"] = np.repeat(np.arange(n_ep), frames).astype(np.int32)
    cols["frame"] = np.tile(np.arange(frames), n_ep).astype(np.int32)
    cols["season"] = season_col
    meta = {"camera": cam.intrinsics(), "fps": 1.0 / dt, "dt": dt, "seasons": list(seasons),
            "label": "curvature = the expert's commanded curvature at the frame, 1/m",
            "roads": "make_roads(roadsim, split, 1, road_seed, start=road_id) rebuilds an episode's road",
            "roadsim": OmegaConf.to_container(rc, resolve=True) if not isinstance(rc, dict) else dict(rc)}
    return Recording(images, cols, pd.DataFrame(episodes), meta, origin=f"roadsim(seed={int(cfg.seed)})")
