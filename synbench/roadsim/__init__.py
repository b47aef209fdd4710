"""roadsim: the embedded driving world (procedural roads, front camera in summer and winter, kinematic
bicycle, expert driver, batched closed loop). Public API::

    roads = make_roads(cfg.roadsim, "train", n, seed)      # disjoint road sets per split
    cam = Camera.from_cfg(cfg.roadsim.camera)
    fleet = Fleet(roads, cam, cfg.roadsim, "winter", seed)
    frames = fleet.observe(); fleet.step(fleet.expert()); fleet.state()
"""
from synbench.roadsim.camera import Camera
from synbench.roadsim.fleet import Fleet, render_views
from synbench.roadsim.road import Road, RoadPack, make_roads

SEASONS = ("summer", "winter")

__all__ = ["Camera", "Fleet", "Road", "RoadPack", "SEASONS", "make_roads", "render_views"]
