"""``sim=vista``: drive MIT VISTA 2 (PyPI ``vista`` 2.0.6) World / Car / Camera on trace folders.

VISTA is an optional extra with constraints of its own (see docs/references.md): ffmpeg on the PATH,
``PYOPENGL_PLATFORM=egl`` for head-less rendering (Mesa llvmpipe works without a GPU), and
numpy < 1.24 or the shims ``np.int = int`` / ``np.fromstring -> np.frombuffer``; its package declares
no dependencies (it needs scipy, h5py, ffio, pyrender, shapely, opencv, torch). When ``import vista``
fails the stage prints one line and skips.

VISTA's built-in LaneFollowing task is broken in 2.0.6 (``.theta``), so this adapter drives the
cars directly and applies synbench's own noise (in the policy) and crash rule:
|relative_state.x| > road_width / 2 or |relative_state.yaw| > max_heading_rad. Spawns: for episode
e the world's sampler is seeded from (seed, e), so every noise group starts at the same place, and
the spawn offset is added through ``initial_dynamics_fn`` (VISTA's x is lateral at reset).
Frames: VISTA's camera output (BGR, config ``bgr``) is converted to RGB and, only when
``sim.camera_size`` differs from the policy's input size, resized explicitly with INTER_AREA.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from synbench.data.vista_trace import read_params
from synbench.errors import UserError
from synbench.seeding import spawn_offsets
from synbench.sim.spec import WorldSpec, episode_steps


def numpy_shims() -> None:
    """VISTA 2.0.6 and ffio were written for numpy < 1.24: give them ``np.int`` and a binary-mode
    ``np.fromstring`` (-> ``np.frombuffer``). Applied only on the sim=vista path, before import."""
    if not hasattr(np, "int"):
        np.int = int  # type: ignore[attr-defined]
    if not getattr(np.fromstring, "_synbench_shim", False):
        original = np.fromstring

        def fromstring(string, dtype=float, count=-1, *, sep="", **kw):
            if sep == "":
                return np.frombuffer(string, dtype=dtype, count=count).copy()
            return original(string, dtype=dtype, count=count, sep=sep, **kw)

        fromstring._synbench_shim = True  # type: ignore[attr-defined]
        np.fromstring = fromstring


def vista_missing() -> str | None:
    """None if ``import vista`` works, else the one-line reason to skip."""
    import importlib.util
    if importlib.util.find_spec("vista") is None:    # not installed: no shims, no environment changes
        return ("VISTA is not importable (no module named 'vista'); install the optional extra "
                "`pip install synbench[vista]` (needs ffmpeg, PYOPENGL_PLATFORM=egl, numpy<1.24 or shims)")
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")   # must be set before pyrender is imported
    numpy_shims()
    try:
        import vista  # noqa: F401
    except Exception as e:  # noqa: BLE001 - any failure to import means "not usable here"
        return (f"VISTA is not importable ({type(e).__name__}: {' '.join(str(e).split())[:120]}); "
                "install the optional extra `pip install synbench[vista]` (needs ffmpeg, PYOPENGL_PLATFORM=egl, "
                "numpy<1.24 or shims)")
    return None


class VistaWorld:
    """E * G VISTA cars in one World (Fleet protocol of synbench.sim.closedloop)."""

    def __init__(self, vista, traces, sc, episodes: int, groups: int, seed: int, input_size, lateral, yaw):
        self.sc, self.input_size = sc, tuple(int(v) for v in input_size)
        size = tuple(int(v) for v in sc.camera_size) if sc.get("camera_size") else self.input_size
        self.world = vista.World([str(p) for p in traces], trace_config={"road_width": float(sc.road_width)})
        car_cfg = {"length": float(sc.car_length), "width": float(sc.car_width), "wheel_base": float(sc.wheel_base),
                   "steering_ratio": float(sc.steering_ratio), "lookahead_road": False}
        self.cars = []
        for _ in range(episodes * groups):
            car = self.world.spawn_agent(car_cfg)
            car.spawn_camera({"name": str(sc.camera), "size": size})
            self.cars.append(car)
        for e in range(episodes):
            self.world.set_seed(int(np.random.SeedSequence([int(seed), e, 0x7157]).generate_state(1)[0]))
            loc = self.world.sample_new_location()
            fn = _offset_fn(float(lateral[e]), float(yaw[e]))
            for g in range(groups):
                self.cars[g * episodes + e].reset(*loc, initial_dynamics_fn=fn)
        n = len(self.cars)
        self.dt = float(sc.dt)
        self.t, self.dist = np.zeros(n), np.zeros(n)
        self.crashed, self.done = np.zeros(n, bool), np.zeros(n, bool)
        self._check()

    def _check(self):
        lat = np.array([c.relative_state.x for c in self.cars], float)
        head = np.array([c.relative_state.yaw for c in self.cars], float)
        self.crashed |= (np.abs(lat) > float(self.sc.road_width) / 2) | (np.abs(head) > float(self.sc.max_heading_rad))
        self.done |= np.array([bool(c.done) for c in self.cars])

    def observe(self) -> np.ndarray:
        import cv2
        h, w = self.input_size
        out = np.empty((len(self.cars), h, w, 3), np.uint8)
        for i, car in enumerate(self.cars):
            img = np.asarray(car.observations[str(self.sc.camera)])
            if bool(self.sc.bgr):
                img = img[..., ::-1]
            if img.shape[:2] != (h, w):
                img = cv2.resize(np.ascontiguousarray(img), (w, h), interpolation=cv2.INTER_AREA)
            out[i] = img
        return out

    def step(self, kappa) -> None:
        for i, car in enumerate(self.cars):
            if self.crashed[i] or self.done[i]:
                continue   # VISTA asserts on stepping a finished car
            v = float(self.sc.speed) if self.sc.get("speed") is not None else float(car.human_speed)
            car.step_dynamics(np.array([float(kappa[i]), v]), dt=self.dt)
            car.step_sensors()
            self.t[i] += self.dt
            self.dist[i] += float(car.speed) * self.dt
        self._check()

    def state(self) -> dict:
        c = self.cars
        return {"t": self.t.copy(), "x": np.array([k.ego_dynamics.x for k in c], float),
                "y": np.array([k.ego_dynamics.y for k in c], float),
                "yaw": np.array([k.ego_dynamics.yaw for k in c], float),
                "lateral_offset": np.array([k.relative_state.x for k in c], float),
                "heading_error": np.array([k.relative_state.yaw for k in c], float),
                "road_curvature": np.array([k.human_curvature for k in c], float),
                "crashed": self.crashed.copy(), "distance": self.dist.copy(), "done": self.done.copy()}


def _offset_fn(lateral: float, yaw: float):
    def fn(x, y, yaw0, steering, speed):
        return [x + lateral, y, yaw0 + yaw, steering, speed]
    return fn


def vista_worlds(cfg, input_size, noise_levels):
    """sim=vista backend: one VistaWorld over cfg.sim.traces (their season label: sim.season)."""
    if vista_missing():
        raise UserError(vista_missing())
    import vista

    traces = [Path(p) for p in cfg.sim.traces]
    if not traces:
        raise UserError("config key sim.traces is empty: give VISTA trace folders, e.g. sim.traces=[data/trace]")
    for p in traces:
        if not (p / "camera_front.csv").exists() and not (p / "params.xml").exists():
            raise UserError(f"{p}: not a VISTA trace folder (no params.xml / camera_front.csv)")
        if (p / "params.xml").is_file():
            read_params(p / "params.xml")  # refuses a DTD before VISTA's own parser reads the file
    e, g = int(cfg.simulate.episodes), len(noise_levels)
    lat, yaw = spawn_offsets(int(cfg.seed), e, float(cfg.simulate.spawn_lateral_m), float(cfg.simulate.spawn_yaw_rad))
    world = VistaWorld(vista, traces, cfg.sim, e, g, int(cfg.seed), input_size, lat, yaw)
    yield WorldSpec(str(cfg.sim.season), world, e, episode_steps(cfg.simulate, float(cfg.sim.dt)), float(cfg.sim.dt),
                    {"traces": [str(p) for p in traces]})
