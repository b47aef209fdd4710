"""Reference worker of the outside-world protocol: roadsim in a subprocess (``sim.worker=synbench.sim.worker_roadsim``).

It builds exactly the Fleet that ``sim=roadsim`` builds in-process (test roads of the run's seed, car
g*E + e on road e, the same spawns), so a drive through it gives the same frames, episodes and metrics
(tests/test_external_worker.py). Its ``sim.config``: ``roadsim`` (a whole roadsim config node, as
``bench simulate`` passes it), else ``experiment`` (the preset whose roadsim group it composes, default
``default``) and ``overrides`` (a list of further config overrides, e.g. ``["roadsim.camera.width=64"]``).
``threads`` (default: library default) sets its torch / numba threads as synbench's ``threads`` does.
It needs synbench importable in ``sim.python``.
"""
from __future__ import annotations

import numpy as np


class World:
    """Batched: one Fleet of N cars per reset."""

    def __init__(self, config: dict, seed: int, frame, dt):
        from omegaconf import OmegaConf

        from synbench.config import compose
        from synbench.roadsim import Camera

        if config.get("roadsim") is not None:
            self.rcfg = OmegaConf.create(config["roadsim"])
        else:
            overrides = [f"experiment={config.get('experiment', 'default')}", *map(str, config.get("overrides", []))]
            self.rcfg = compose(overrides).roadsim
        if config.get("threads"):
            from synbench.seeding import set_threads
            set_threads(int(config["threads"]))
        self.seed = int(seed)
        self.cam = Camera.from_cfg(self.rcfg.camera)
        self.fleet = None

    def info(self) -> dict:
        from synbench.contract import contract_of_roadsim
        from omegaconf import OmegaConf

        c = contract_of_roadsim(OmegaConf.create({"roadsim": self.rcfg}))
        return {"name": "roadsim (reference worker)", "frame": c["image_size"], "dt": c["dt"], "camera": c["camera"],
                "crop": c["crop"], "resize": c["resize"]}

    def reset(self, season: str, episode, spawn: dict, out=None):
        from synbench.roadsim import Fleet, make_roads

        episode = np.asarray(episode, np.int64)
        roads = make_roads(self.rcfg, split="test", n=int(episode.max()) + 1 if episode.size else 0, seed=self.seed)
        self.fleet = Fleet([roads[e] for e in episode], self.cam, self.rcfg, season=season, seed=self.seed,
                           episodes=episode)
        s0 = spawn["s"]
        self.fleet.reset(s0=None if np.isnan(s0).all() else s0, lateral=spawn["lateral"], yaw=spawn["yaw"])
        return self._reply(out)

    def step(self, kappa, live, out=None):
        self.fleet.step(kappa)       # the Fleet freezes crashed cars itself; cars past their end drive on unused
        return self._reply(out)

    def _reply(self, out):
        """(frames, state); frames rendered straight into ``out`` (the protocol's shared slot) when given."""
        st = self.fleet.state()
        st["done"] = st.pop("at_end")
        return self.fleet.observe(out=out), st

    def close(self) -> None:
        self.fleet = None
