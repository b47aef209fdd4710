"""Closed-loop backends (``sim=roadsim|replay|vista|external``): each yields one batched world per season.

A backend is ``fn(cfg, input_size, noise_levels) -> iterator of WorldSpec`` (synbench.sim.spec); the
world inside holds len(noise_levels) x episodes cars (see synbench.sim.closedloop) whose spawns
(synbench.seeding.spawn_offsets) repeat per noise group. This module is the name -> backend table:
it imports the backends, none of which imports it.
"""
from __future__ import annotations

import numpy as np

from synbench.errors import UserError
from synbench.registry import Registry
from synbench.seeding import spawn_offsets
from synbench.sim.external import external_contract, external_worlds
from synbench.sim.replay import replay_contract, replay_worlds
from synbench.sim.spec import WorldSpec, episode_steps
from synbench.sim.vista_adapter import vista_worlds

WORLDS: Registry = Registry("sim")


def world_contract(cfg) -> dict:
    """The world contract (synbench.contract) of the world sim=<name> is about to drive."""
    name = str(cfg.sim.name)
    if name == "roadsim":
        from synbench.contract import contract_of_roadsim
        return contract_of_roadsim(cfg)
    if name == "replay":
        return replay_contract(cfg)
    if name == "external":            # starts the worker: its hello declares frame size, dt (+ camera, crop, resize)
        return external_contract(cfg)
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


WORLDS.register("replay")(replay_worlds)
WORLDS.register("vista")(vista_worlds)
WORLDS.register("external")(external_worlds)
