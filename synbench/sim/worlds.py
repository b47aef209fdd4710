"""Closed-loop backends (``sim=roadsim|replay|vista``): each yields one batched world per season.

A backend is ``fn(cfg, input_size, noise_levels) -> iterator of WorldSpec``; the world inside holds
len(noise_levels) x episodes cars (see synbench.sim.closedloop) whose spawns repeat per noise group.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from synbench.errors import UserError
from synbench.registry import Registry

WORLDS: Registry = Registry("sim")


@dataclass
class WorldSpec:
    """A world of len(noise_levels) * episodes cars for one season; steps of dt s, at most ``steps``."""
    season: str
    world: Any
    episodes: int
    steps: int
    dt: float
    meta: dict = field(default_factory=dict)


def episode_steps(sim_cfg, dt: float) -> int:
    """simulate.steps if set, else round(simulate.seconds / dt) (at least 1)."""
    if sim_cfg.get("steps"):
        return int(sim_cfg.steps)
    return max(1, int(round(float(sim_cfg.seconds) / dt)))


def spawn_offsets(seed: int, episodes: int, lateral_m: float, yaw_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-episode spawn offsets (lateral m, yaw rad), uniform in +-limit, from (seed, episode) only,
    so an episode's spawn is the same in every noise group, batch size and season."""
    lat, yaw = np.zeros(episodes), np.zeros(episodes)
    for e in range(episodes):
        r = np.random.default_rng(np.random.SeedSequence([int(seed), int(e), 0x5BA4]))
        lat[e], yaw[e] = r.uniform(-1, 1, 2) * (lateral_m, yaw_rad)
    return lat, yaw


def world_contract(cfg) -> dict:
    """The world contract (synbench.contract) of the world sim=<name> is about to drive."""
    name = str(cfg.sim.name)
    if name == "roadsim":
        from synbench.contract import contract_of_roadsim
        return contract_of_roadsim(cfg)
    if name == "replay":
        from synbench.sim.replay import replay_contract
        return replay_contract(cfg)
    if name == "vista" and cfg.sim.get("camera_size"):   # the adapter resizes VISTA's frames to the policy's size
        return {"image_size": [int(v) for v in cfg.sim.camera_size], "adapts": ["image_size"]}
    return {}


@WORLDS.register("roadsim")
def roadsim_worlds(cfg, input_size, noise_levels):
    """roadsim test roads (never seen in training), one Fleet per season, roads repeated per noise group."""
    from synbench.roadsim import Camera, Fleet, make_roads

    sc = cfg.simulate
    e = int(sc.episodes)
    g = len(noise_levels)
    cam = Camera.from_cfg(cfg.roadsim.camera)
    if (int(cam.height), int(cam.width)) != tuple(input_size):
        raise UserError(f"roadsim.camera is {cam.height}x{cam.width} but the checkpoint's input size is "
                        f"{input_size[0]}x{input_size[1]}; simulate with the roadsim preset it was trained on")
    roads = list(make_roads(cfg.roadsim, split="test", n=e, seed=int(cfg.seed)))
    dt = float(cfg.roadsim.dt)
    lat, yaw = spawn_offsets(int(cfg.seed), e, float(sc.spawn_lateral_m), float(sc.spawn_yaw_rad))
    for season in sc.seasons:
        # episodes= names car g*E + e as episode e, so its speed and streams match in every group
        fleet = Fleet(roads * g, cam, cfg.roadsim, season=str(season), seed=int(cfg.seed),
                      episodes=np.tile(np.arange(e), g))
        s0 = None if sc.spawn_s_m is None else np.full(e * g, float(sc.spawn_s_m))
        fleet.reset(s0=s0, lateral=np.tile(lat, g), yaw=np.tile(yaw, g))
        yield WorldSpec(str(season), fleet, e, episode_steps(sc, dt), dt, {"roads": "test"})


@WORLDS.register("replay")
def replay_worlds(cfg, input_size, noise_levels):
    from synbench.sim.replay import replay_worlds as _replay
    yield from _replay(cfg, input_size, noise_levels)


@WORLDS.register("vista")
def vista_worlds(cfg, input_size, noise_levels):
    from synbench.sim.vista_adapter import vista_worlds as _vista
    yield from _vista(cfg, input_size, noise_levels)
