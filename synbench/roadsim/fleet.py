"""Batched closed loop: N cars, car n on roads[n], stepped together (one render, one vehicle update).

The reference path of every car is the centre of its lane (road.lane_center_m from the centreline);
lateral_offset and heading_error are measured from it, and the crash rule of docs/science.md §5 applies to
them. Crashes are sticky and freeze the car where it left the road (its t and distance stop too).
"""
from __future__ import annotations

import numpy as np

from synbench.roadsim.camera import Camera
from synbench.roadsim.expert import OUNoise, expert_command
from synbench.roadsim.looks import look_for
from synbench.roadsim.render import backend_name, geometry, render
from synbench.roadsim.road import Road, RoadPack
from synbench.roadsim.vehicle import arc_step, crashed, steer_step, steering_angle, wrap_angle


class Fleet:
    """N = len(roads) cars in ``season``; per-car random streams come from (seed, episodes[n]).

    ``episodes`` (default 0..N-1) names the cars' episodes, so that episode e draws the same
    speed and expert noise whatever batch it is run in.
    """

    def __init__(self, roads: list[Road], cam: Camera, roadsim_cfg, season: str, seed: int,
                 episodes: np.ndarray | None = None):
        self.cfg, self.cam, self.season, self.seed = roadsim_cfg, cam, season, int(seed)
        self.roads = list(roads)
        self.pack = RoadPack.of(self.roads)
        self.n = len(self.roads)
        self.episodes = np.arange(self.n) if episodes is None else np.asarray(episodes, np.int64)
        self.look = look_for(cam, season, int(roadsim_cfg.look.texture_seed))
        self.geom = geometry(roadsim_cfg.road)
        self.backend = backend_name(str(roadsim_cfg.backend))
        self.dt = float(roadsim_cfg.dt)
        self.lane = float(roadsim_cfg.road.lane_center_m)
        car, ex, cr = roadsim_cfg.car, roadsim_cfg.expert, roadsim_cfg.crash
        # plain floats: OmegaConf attribute access costs microseconds, and step() runs thousands of times
        self.wheelbase, self.ratio = float(car.wheelbase_m), float(car.steering_ratio)
        self.max_steer, self.tau = float(car.max_steer_rad), float(car.steer_tau_s)
        self.road_width, self.max_heading = float(cr.road_width_m), float(cr.max_heading_rad)
        self.omega, self.zeta, self.preview = float(ex.omega), float(ex.zeta), float(ex.preview_s)
        self.noise_kappa, self.wander, self.noise_tau = float(ex.noise_kappa), float(ex.wander_m), float(ex.noise_tau_s)
        self.end_margin = float(roadsim_cfg.road.end_margin_m)
        sp = roadsim_cfg.spawn
        self.spawn = (float(sp.s_m), float(sp.lateral_m), float(sp.yaw_rad))
        spread = np.array([np.random.default_rng(np.random.SeedSequence([self.seed, int(e), 0x5BD])).uniform(-1, 1)
                           for e in self.episodes])
        self.speed = float(car.speed) + float(car.speed_spread) * spread       # (N,) m/s, fixed per episode
        self.reset()

    # ------------------------------------------------------------------------------- episode
    def reset(self, s0=None, lateral=None, yaw=None) -> None:
        """Spawn car n at arc length s0[n] (m), lateral[n] m left of its lane centre, yaw[n] rad off the
        road heading (None: roadsim.spawn defaults); tyres at the road's steady-state angle."""
        sp = self.spawn
        s0 = np.broadcast_to(np.asarray(sp[0] if s0 is None else s0, np.float64), (self.n,)).copy()
        lat = np.broadcast_to(np.asarray(sp[1] if lateral is None else lateral, np.float64), (self.n,))
        dyaw = np.broadcast_to(np.asarray(sp[2] if yaw is None else yaw, np.float64), (self.n,))
        poses = np.array([r.pose(s, self.lane + d) for r, s, d in zip(self.roads, s0, lat)])   # (N, 3)
        self.x, self.y, self.yaw = poses[:, 0].copy(), poses[:, 1].copy(), poses[:, 2] + dyaw
        self.delta = np.arctan(self.wheelbase * self.pack.curvature(s0))
        self.t = np.zeros(self.n)
        self.distance = np.zeros(self.n)
        self.crashed = np.zeros(self.n, bool)
        self.noise = OUNoise(self.seed, self.episodes, 2, self.dt, self.noise_tau)
        self._frenet(s0)
        self._check()

    def _frenet(self, s_guess: np.ndarray) -> None:
        s, d = self.pack.project(self.x, self.y, s_guess)
        self.s = s
        self.lateral = d - self.lane
        self.heading_error = wrap_angle(self.yaw - self.pack.heading_at(s))

    def _check(self) -> None:
        self.crashed |= crashed(self.lateral, self.heading_error, self.road_width, self.max_heading)

    # ------------------------------------------------------------------------------- interface
    def observe(self, cars: slice | None = None, out: np.ndarray | None = None) -> np.ndarray:
        """uint8 (N, H, W, 3) RGB camera frames of every car, one batched render; ``cars`` (a slice of
        0..N-1) renders only those cars, (len, H, W, 3), the same bits as the rows of the full render.
        The numba kernel releases the GIL, so a worker thread can render one slice while the caller runs
        the policy on another (the cars' poses must not change meanwhile). ``out``: an array of the
        frames' shape to render into and return (no copy), e.g. the outside-world protocol's shared slot."""
        if cars is None:
            return render(self.pack, self.cam, self.look, self.geom, self.x, self.y, self.yaw, self.s, self.backend,
                          out)
        pk = self.pack
        sub = RoadPack(pk.roads[cars], pk.ds, pk.cx[cars], pk.cy[cars], pk.cos_h[cars], pk.sin_h[cars],
                       pk.heading[cars], pk.kappa[cars], pk.count[cars], pk.table[cars])
        return render(sub, self.cam, self.look, self.geom, self.x[cars], self.y[cars], self.yaw[cars], self.s[cars],
                      self.backend)

    def feedforward(self) -> np.ndarray:
        """(N,) the expert's feed-forward term, 1/m: the road's curvature speed x preview_s metres ahead."""
        return self.pack.curvature(self.s + self.speed * self.preview)

    def expert(self, noisy: bool = True) -> np.ndarray:
        """(N,) the expert's curvature command, 1/m; ``noisy=False`` drops the human-like noise."""
        ahead = self.feedforward()
        wander = noise = 0.0
        if noisy:
            wander = self.wander * self.noise.value[:, 0]
            noise = self.noise_kappa * self.noise.value[:, 1]
        return expert_command(ahead, self.lateral, self.heading_error, self.speed, self.omega, self.zeta,
                              wander, noise)

    def step(self, kappa_cmd) -> None:
        """Advance every live car by dt under commanded curvature kappa_cmd (N,) 1/m; crashed cars stay put."""
        kappa_cmd = np.broadcast_to(np.asarray(kappa_cmd, np.float64), (self.n,))
        if not np.all(np.isfinite(kappa_cmd)):
            raise ValueError("Fleet.step: kappa_cmd has NaN or inf entries")
        live = ~self.crashed
        delta = steer_step(self.delta, kappa_cmd, self.dt, self.wheelbase, self.max_steer, self.tau)
        x, y, yaw = arc_step(self.x, self.y, self.yaw, np.tan(delta) / self.wheelbase, self.speed * self.dt)
        self.delta = np.where(live, delta, self.delta)
        self.x, self.y, self.yaw = (np.where(live, a, b) for a, b in ((x, self.x), (y, self.y), (yaw, self.yaw)))
        self.t = self.t + live * self.dt
        self.distance = self.distance + live * self.speed * self.dt
        self._frenet(self.s + live * self.speed * self.dt)
        self._check()
        self.noise.advance(live)

    def state(self) -> dict[str, np.ndarray]:
        """(N,) arrays: t (s), x, y (m), yaw (rad), s (m), lateral_offset (m, + left), heading_error (rad),
        road_curvature (1/m), speed (m/s), steering_angle (rad, S_v arctan(L_v kappa) of the tyre angle),
        crashed (bool, sticky), distance (m driven), at_end (bool: within end_margin_m of the road's end)."""
        kappa = np.tan(self.delta) / self.wheelbase
        return {"t": self.t.copy(), "x": self.x.copy(), "y": self.y.copy(), "yaw": self.yaw.copy(),
                "s": self.s.copy(), "lateral_offset": self.lateral.copy(), "heading_error": self.heading_error.copy(),
                "road_curvature": self.pack.curvature(self.s), "speed": self.speed.copy(),
                "steering_angle": steering_angle(kappa, self.wheelbase, self.ratio),
                "crashed": self.crashed.copy(), "distance": self.distance.copy(),
                "at_end": self.s > self.pack.length - self.end_margin}


def render_views(roads: list[Road], cam: Camera, x, y, yaw, season: str, roadsim_cfg=None,
                 backend: str | None = None) -> np.ndarray:
    """uint8 (N, H, W, 3) exact renders of car n at world pose (x[n], y[n], yaw[n]) (m, m, rad) on roads[n].

    roadsim_cfg supplies the road geometry, textures and backend (None: the packaged defaults).
    """
    if roadsim_cfg is None:
        from synbench.config import compose
        roadsim_cfg = compose([]).roadsim
    pack = RoadPack.of(list(roads))
    x, y = (np.broadcast_to(np.asarray(v, np.float64), (len(roads),)) for v in (x, y))
    s_near = pack.nearest_s(x, y)
    s, _ = pack.project(x, y, s_near)
    look = look_for(cam, season, int(roadsim_cfg.look.texture_seed))
    return render(pack, cam, look, geometry(roadsim_cfg.road), x, y, yaw, s,
                  backend or str(roadsim_cfg.backend))
