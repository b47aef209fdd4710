"""What a closed-loop backend (synbench.sim.worlds) hands the loop: one WorldSpec per season.

Backends (replay, vista_adapter, worlds' roadsim) import this module; worlds imports the backends
to register them, so every import points one way.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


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
