"""``sim=vista``: drive MIT VISTA 2 (PyPI ``vista`` 2.0.6) World / Car / Camera on trace folders.

VISTA is an optional extra with constraints of its own (see docs/references.md §3): ffmpeg on the
PATH, ``PYOPENGL_PLATFORM=egl`` for head-less rendering (Mesa llvmpipe works without a GPU), and
numpy < 1.24 or the shims ``np.int = int`` / ``np.fromstring -> np.frombuffer``; its package declares
no dependencies (the ``vista`` extra lists them). :func:`vista_missing` checks all of it in seconds;
where VISTA cannot run, the stage prints one line and skips (reproduce.vista.run=true: an error).

VISTA's built-in LaneFollowing task is broken in 2.0.6 (``.theta``), so this adapter drives the
cars directly; what it changes against VISTA's defaults, and why (docs/references.md §3):

- Logging: VISTA's logger calls ``inspect.stack()`` twice per message even when the level filters
  the message out, 6-7x the cost of a step; :func:`patch_logging` makes its module functions check
  the level first (same messages when enabled, same frames).
- Start frames: episode e starts at a frame drawn (seeded from (seed, e), so every noise group
  starts there) among the frames that leave the whole episode inside the trace; a car that still
  reaches the end of its trace before ``steps`` is flagged ``cut_short`` (reported apart, never
  counted as a safe episode).
- Signs and reference line: VISTA's ``relative_state.x`` is positive to the right of the recorded
  path; synbench's lateral offset is positive to the left of the lane centre (roadsim). The
  adapter reports ``lateral_offset = lane(t) - relative_state.x`` and ``heading_error =
  heading(t) + relative_state.yaw``, lane(t) and heading(t) the recorded car's own offsets from
  its lane centre (the trace's synbench_lane.csv, written by export-trace; zero for a trace
  without one: then the recorded path is the reference). Spawn offsets follow the same signs.
- Crashes: ``crashed`` is synbench's rule (docs/science.md §5.2) on those lane-centre offsets;
  ``crashed_vista`` is VISTA's own lane-boundary rule (|relative_state.x| > road_width / 2 or
  |relative_state.yaw| > pi/10, from the recorded path) over the same steps, reported beside it.
- Speed, with the same frames: VISTA meshes every camera's image grid in a Python loop over its pixels (about 1 s
  a camera at 200x78), twice per camera; :func:`patch_view_synthesis` builds the grid with numpy, once per size.
  And every VISTA frame renders a second, object scene that holds no object here; a renderer wrapped by
  :class:`SkipEmptyScene` returns that empty scene's frame (black, zero depth) without drawing it.
- Frames: VISTA renders at ``sim.render_scale`` x the trace's camera size (its column 0 and last
  row are black: the principal point moves to w/2), then the frame goes through the crop and
  resize of the policy's training data (its world contract, synbench.contract), the final shrink
  with INTER_AREA unless that contract names another interpolation. BGR -> RGB. VISTA renders (its
  ``step_sensors``) in ``observe``, for the cars that moved since their last render: the same frames as
  rendering in ``step``, timed as render (bench simulate), and none after the last step. A world built with
  ``frames=False`` (for the reference drivers, which read the state: synbench.sim.reference) spawns
  no camera and never renders; ``observe`` then refuses.
- Reference drivers (:meth:`VistaWorld.feedforward`, :meth:`VistaWorld.expert`): the recorded curvature
  (the trace's yaw rate / speed) at the car's place along its trace, ``preview_s`` ahead, plus for the
  expert roadsim's lateral and heading feedback (synbench.roadsim.expert, its gains) on the lane-centre
  offsets above.
"""
from __future__ import annotations

import functools
import json
import os
import sys
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from synbench.data.vista_trace import VIEW_FILE, read_lane, read_params, read_view
from synbench.errors import UserError
from synbench.roadsim.expert import expert_command
from synbench.seeding import spawn_offsets
from synbench.sim.spec import WorldSpec, episode_steps

#: seconds of trace a start frame must leave beyond the episode itself (VISTA's closest-frame search
#: looks one frame ahead, and a car off the recorded path advances along it a little unevenly)
END_MARGIN_S = 1.0
#: every VISTA camera's pyrender renderer ever made in this process, kept alive: pyrender's EGL clean-up
#: terminates the display that all of them share, so a world freed before the next one is made (bench
#: simulate, one world per network) would break every later render (eglMakeCurrent error 12296)
_RENDERERS: list = []
#: the worlds :func:`vista_worlds` built last, by what they were built from (traces, sim config, cars, frame
#: geometry): the next run on the same traces (each of reproduce's VISTA workers drives several networks and seeds) respawns
#: their cars instead of loading the traces and spawning the cameras again (docs/design.md §7)
_WORLDS: dict[str, "VistaWorld"] = {}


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


def patch_logging(vlog=None) -> bool:
    """Make ``vista.utils.logging``'s debug/info/warning/error/critical check the logger's level before
    they look at the caller (VISTA's own call ``inspect.stack()`` twice for every message, filtered or
    not). An enabled message reads as VISTA's: ``[<module path from 'vista'>.<function>] msg``.
    Idempotent; returns True once patched. ``vlog``: the module (default: import it)."""
    if vlog is None:
        from vista.utils import logging as vlog
    if getattr(vlog, "_synbench_patched", False):
        return True
    logger = vlog.logger

    def make(name: str):
        level = getattr(vlog, name.upper())

        def log(msg, *_a, **_k):
            if not logger.isEnabledFor(level):
                return
            f = sys._getframe(1)
            parts = os.path.splitext(f.f_code.co_filename)[0].split("/")
            idx = [i for i, v in enumerate(parts) if v == "vista"]
            where = ".".join(parts[idx[-1]:]) if idx else parts[0]
            getattr(logger, name)(f"[{where}.{f.f_code.co_name}] {msg}")

        log.__name__ = name
        return log

    vlog._synbench_originals = {n: getattr(vlog, n) for n in ("debug", "info", "warning", "error", "critical")}
    for name in vlog._synbench_originals:
        setattr(vlog, name, make(name))
    vlog._synbench_patched = True
    return True


@functools.lru_cache(maxsize=8)
def image_grid(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """VISTA's background mesh of an (height, width) px image: (homogeneous pixel coordinates (3, H*W) int64,
    rows x, y, 1 in row-major pixel order; triangles (3, 2 (H-1)(W-1)) int64 of flat pixel indices, for each
    pixel (i, j) but the last row and column, row-major, first (i, j) (i, j+1) (i+1, j+1), then (i, j) (i+1, j+1)
    (i+1, j)): the arrays ViewSynthesis._get_homogeneous_image_coords builds pixel by pixel. Read-only."""
    yy, xx = np.mgrid[0:height, 0:width]
    coords = np.stack((xx.reshape(-1), yy.reshape(-1), np.ones(height * width, np.int64))).astype(np.int64)
    b = (np.arange(height - 1)[:, None] * width + np.arange(width - 1)[None, :]).reshape(-1).astype(np.int64)
    upper = np.stack((b, b + 1, b + width + 1))
    lower = np.stack((b, b + width + 1, b + width))
    faces = np.stack((upper, lower), axis=2).reshape(3, -1)
    coords.flags.writeable = faces.flags.writeable = False
    return coords, faces


def patch_view_synthesis(vs_class=None) -> bool:
    """Make VISTA's ViewSynthesis build its image grids with :func:`image_grid` (numpy, cached per size) in place
    of its loop over every pixel; the same arrays. Idempotent; returns True once patched. ``vs_class``: the class
    (default: import it)."""
    if vs_class is None:
        from vista.entities.sensors.camera_utils.ViewSynthesis import ViewSynthesis as vs_class
    if getattr(vs_class, "_synbench_patched", False):
        return True

    def grid(self, camera_param, get_mesh=False):
        coords, faces = image_grid(int(camera_param.get_height()), int(camera_param.get_width()))
        return (coords.copy(), faces.copy()) if get_mesh else coords.copy()

    vs_class._synbench_original_grid = vs_class._get_homogeneous_image_coords
    vs_class._get_homogeneous_image_coords = grid
    vs_class._synbench_patched = True
    return True


#: multisample count of every pyrender framebuffer made from now on in this process (:func:`set_msaa`)
_MSAA = {"samples": 4}


def set_msaa(on: bool, renderer_module=None) -> None:
    """pyrender's 4x multisampling on or off for the framebuffers its renderers make from now on (sim.msaa).

    pyrender renders VISTA's cameras into a 4-sample framebuffer and resolves it at every read; off, the
    framebuffer has one sample. VISTA's frames are rendered at sim.render_scale (2) x the trace's size and shrunk
    with INTER_AREA, which antialiases them already; dropping the multisampling took 34 % of a VISTA job's CPU (20
    cars x 100 steps at noise 0: 75 -> 50 s, 20.4 -> 28.6 car-steps a second) and moved its outputs little (lateral
    offset by 1.8 mm on average, 9.7 mm at most; the predicted curvature by 0.4 % of its mean size; the same
    crashes). ``renderer_module``: pyrender.renderer (default: import it)."""
    if renderer_module is None:
        import pyrender.renderer as renderer_module
    _MSAA["samples"] = 4 if on else 0
    if getattr(renderer_module, "_synbench_msaa", False):
        return
    original = renderer_module.glRenderbufferStorageMultisample

    def storage(target, samples, fmt, width, height):
        return original(target, min(int(samples), _MSAA["samples"]), fmt, width, height)

    renderer_module.glRenderbufferStorageMultisample = storage
    renderer_module._synbench_msaa = True


def patch_video_info(reader_class=None) -> bool:
    """Make VISTA's video reader (``ffio.FFReader``) ask ffmpeg for a video's stream info once per file and
    version (path, size, mtime) rather than at every open: VISTA opens a stream per camera at every car reset,
    and each ``ffmpeg -i`` costs ~0.17 s (3.5 s of a 20-car world's 8.5 s respawn). The same info (ffmpeg's text
    differs between runs only in the pointers it prints). Idempotent; returns True once patched. ``reader_class``:
    the class (default: import it)."""
    if reader_class is None:
        from ffio import FFReader as reader_class
    if vars(reader_class).get("_synbench_patched", False):
        return True
    original, infos = reader_class.get_info, {}

    def get_info(self):
        if hasattr(self, "info"):
            return self.info
        st = os.stat(self.path)
        key = (str(self.path), st.st_size, st.st_mtime_ns)
        if key not in infos:
            infos[key] = original(self)
        return infos[key]

    reader_class._synbench_original_get_info = original
    reader_class.get_info = get_info
    reader_class._synbench_patched = True
    return True


class SkipEmptyScene:
    """A pyrender OffscreenRenderer that renders a scene with no mesh on a black background as what drawing it
    gives, without drawing: colour (H, W, 3) uint8 zeros and depth (H, W) float32 zeros (pyrender's depth is 0
    where nothing is drawn). Everything else is the wrapped renderer's."""

    def __init__(self, renderer):
        self._wrapped = renderer

    def __getattr__(self, name):
        return getattr(self._wrapped, name)

    def render(self, scene, flags=0, seg_node_map=None):
        if scene.mesh_nodes or flags or seg_node_map is not None or np.any(np.asarray(scene.bg_color)[:3]):
            return self._wrapped.render(scene, flags, seg_node_map)
        h, w = int(self._wrapped.viewport_height), int(self._wrapped.viewport_width)
        return np.zeros((h, w, 3), np.uint8), np.zeros((h, w), np.float32)


#: what a machine needs for VISTA besides the vista extra (the README and the skip reasons name it)
NEEDS = "the vista extra (`pip install synbench[vista]`), ffmpeg on the PATH and Mesa's EGL (apt-get install ffmpeg libegl1 libegl-mesa0 libgl1-mesa-dri)"

#: a child process that makes an EGL context through pyrender's off-screen renderer and draws one empty frame
#: (a broken EGL can abort the process that tries it, so it is never tried in this one)
_EGL_PROBE = """
import os, sys
os.environ["PYOPENGL_PLATFORM"] = "egl"
import numpy as np, pyrender
r = pyrender.OffscreenRenderer(8, 8)
scene = pyrender.Scene(bg_color=[0, 0, 0])
scene.add(pyrender.PerspectiveCamera(yfov=1.0))
color, _ = r.render(scene)
r.delete()
sys.exit(0 if color.shape[:2] == (8, 8) else 3)
"""


@functools.lru_cache(maxsize=None)
def vista_missing() -> str | None:
    """None if VISTA can run here, else the one-line reason it cannot: ``vista`` is installed, ffmpeg is on
    the PATH and decodes a tiny clip written as export-trace writes its traces (MJPG .avi), ``import vista``
    works, and an EGL context can be made (in a child process). Each is what a VISTA run needs; found out
    in seconds (about 3 s, most of it the EGL child) and once per process."""
    import importlib.util
    if importlib.util.find_spec("vista") is None:    # not installed: no shims, no environment changes
        return f"VISTA is not installed (no module named 'vista'); it needs {NEEDS}"
    why = ffmpeg_missing()
    if why:
        return why
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")   # must be set before pyrender is imported
    numpy_shims()
    try:
        import vista  # noqa: F401
    except Exception as e:  # noqa: BLE001 - any failure to import means "not usable here"
        return f"VISTA is not importable ({type(e).__name__}: {' '.join(str(e).split())[:120]}); it needs {NEEDS}"
    return egl_missing()


def ffmpeg_missing(timeout_s: float = 20.0) -> str | None:
    """None if ffmpeg is on the PATH and decodes a 3-frame 16x16 MJPG .avi to raw RGB, else why not."""
    import shutil
    import subprocess
    import tempfile

    import cv2

    exe = shutil.which("ffmpeg")
    if exe is None:
        return "ffmpeg is not on the PATH (VISTA decodes its traces with it; apt-get install ffmpeg)"
    with tempfile.TemporaryDirectory(prefix="synbench-ffmpeg-") as tmp:
        clip = Path(tmp) / "clip.avi"
        vw = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (16, 16))
        for k in range(3):
            vw.write(np.full((16, 16, 3), 40 * k, np.uint8))
        vw.release()
        try:
            r = subprocess.run([exe, "-v", "error", "-nostdin", "-i", str(clip), "-f", "rawvideo", "-pix_fmt", "rgb24",
                                "-"], capture_output=True, timeout=timeout_s)
        except (OSError, subprocess.TimeoutExpired) as e:
            return f"ffmpeg ({exe}) cannot be run: {type(e).__name__}: {' '.join(str(e).split())[:120]}"
    if r.returncode != 0 or len(r.stdout) != 3 * 16 * 16 * 3:
        err = " ".join(r.stderr.decode(errors="replace").split())[:120]
        return f"ffmpeg ({exe}) cannot decode an MJPG .avi (exit {r.returncode}: {err or 'no message'})"
    return None


def egl_missing(timeout_s: float = 60.0) -> str | None:
    """None if a child process can make an EGL context and render a frame with pyrender, else why not."""
    import subprocess

    env = {**os.environ, "PYOPENGL_PLATFORM": "egl"}
    try:
        r = subprocess.run([sys.executable, "-c", _EGL_PROBE], capture_output=True, timeout=timeout_s, env=env)
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"no EGL context could be made for VISTA's renderer ({type(e).__name__}); it needs {NEEDS}"
    if r.returncode != 0:
        lines = [x for x in r.stderr.decode(errors="replace").splitlines() if x.strip()]
        last = " ".join(lines[-1].split())[:120] if lines else f"exit {r.returncode}"
        return f"no EGL context could be made for VISTA's renderer ({last}); it needs {NEEDS}"
    return None


def frame_geometry(raw_hw, input_size, contract: dict | None, render_scale: int, camera_size=None, view=None):
    """How a VISTA render becomes the policy's frame.

    raw_hw: (H, W) px of the trace's camera (params.xml); input_size: the policy's (H, W);
    contract: the checkpoint's world contract (its crop box is in the recording's px, its resize names the
    interpolation); camera_size: an explicit render size (sim.camera_size) or None for render_scale x raw;
    view: the recording's frame (x0, y0, x1, y1) inside a trace exported with a margin around it
    (synbench_view.json), None for the whole frame. Returns (render (H, W), crop box (x0, y0, x1, y1) in
    render px, interpolation name). A crop whose size is not the input size with no resize in the contract
    is a UserError.
    """
    hr, wr = (int(v) for v in raw_hw)
    h, w = (int(v) for v in input_size)
    contract = contract or {}
    render = ((int(camera_size[0]), int(camera_size[1])) if camera_size else
              (hr * int(render_scale), wr * int(render_scale)))
    sy, sx = render[0] / hr, render[1] / wr
    vx, vy, vx1, vy1 = (int(v) for v in (view or (0, 0, wr, hr)))
    box = contract.get("crop") or [0, 0, vx1 - vx, vy1 - vy]
    x0, y0, x1, y1 = (int(v) for v in box)
    if not (0 <= x0 < x1 <= vx1 - vx and 0 <= y0 < y1 <= vy1 - vy):
        raise UserError(f"the checkpoint's crop {list(box)} does not fit the {vx1 - vx}x{vy1 - vy} recorded frames")
    resize = contract.get("resize")
    if resize is None and not camera_size and (y1 - y0, x1 - x0) != (h, w):
        raise UserError(f"the trace frames are {y1 - y0}x{x1 - x0} (after the training crop) but the policy takes "
                        f"{h}x{w}: export the trace from the policy's training data, or set sim.camera_size")
    interp = str(resize["interpolation"]) if resize else "area"
    x0, x1, y0, y1 = x0 + vx, x1 + vx, y0 + vy, y1 + vy
    return render, (round(x0 * sx), round(y0 * sy), round(x1 * sx), round(y1 * sy)), interp


def start_locations(world, episodes: int, seed: int, need_s: float, need_m: float | None):
    """(trace, segment, frame index) per episode: drawn uniformly (seeded by (seed, e)) over the frames of
    every trace segment that leave need_s s of recording (need_m m of recorded distance if not None)."""
    cands = []
    for ti, tr in enumerate(world.traces):
        segs = tr.good_timestamps[tr.multi_sensor.master_sensor]
        for si, ts in enumerate(segs):
            ts = np.asarray(ts, np.float64)
            if need_m is None:
                ok = np.flatnonzero(ts[-1] - ts >= need_s)
            else:
                v = np.asarray(tr.f_speed(ts), np.float64)
                s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(ts))])
                ok = np.flatnonzero(s[-1] - s >= need_m)
            cands += [(ti, si, int(f)) for f in ok]
    if not cands:
        longest = max((float(np.ptp(ts)) for tr in world.traces
                       for ts in tr.good_timestamps[tr.multi_sensor.master_sensor]), default=0.0)
        need = f"{need_s:.1f} s" if need_m is None else f"{need_m:.0f} m"
        raise UserError(f"sim.traces: no start frame leaves {need} of trace for one episode (simulate.seconds plus "
                        f"{END_MARGIN_S:g} s); the longest trace segment is {longest:.1f} s: give longer traces "
                        "or shorter episodes")
    return [cands[int(np.random.default_rng(np.random.SeedSequence([int(seed), e, 0x7157])).integers(len(cands)))]
            for e in range(episodes)]


class VistaWorld:
    """E * G VISTA cars in one World (Fleet protocol of synbench.sim.closedloop)."""

    def __init__(self, vista, traces, sc, episodes: int, groups: int, seed: int, input_size, lateral, yaw,
                 steps: int, contract: dict | None = None, frames: bool = True, expert: dict | None = None):
        """frames: False for drivers that see no frames (no camera, no render); expert: {omega rad/s, zeta,
        preview_s s} of the reference drivers (roadsim.expert's; None: :meth:`expert` and :meth:`feedforward`
        refuse)."""
        self.sc, self.input_size, self.steps = sc, tuple(int(v) for v in input_size), int(steps)
        self.frames, self.gains = bool(frames), None if expert is None else dict(expert)
        raw = [read_params(Path(p) / "params.xml") for p in traces] if (Path(traces[0]) / "params.xml").is_file() \
            else []
        sizes = {(p["height"], p["width"]) for p in raw}
        if len(sizes) > 1 and self.frames:
            raise UserError(f"sim.traces: the traces' cameras differ in size ({sorted(sizes)}); VISTA renders one size")
        raw_hw = sizes.pop() if sizes else self.input_size
        self.view = trace_view(traces, raw_hw)
        if self.frames and self.view is None and raw:
            from synbench import console
            console.out.print(f"[yellow]warning[/] sim.traces: no {VIEW_FILE}, so the traces are exactly the "
                              "recorded view: off the recorded pose VISTA paints black where the recording did not "
                              "look, and policies steer into it (docs/vista.md); export roadsim recordings with "
                              "data.trace.margin")
        self.render = self.box = self.interp = None
        self.window = None      # (H, W) render px: VISTA renders only this centred window (the recorded view)
        if self.frames:
            self.render, self.box, self.interp = frame_geometry(raw_hw, self.input_size, contract,
                                                                int(sc.render_scale), sc.get("camera_size"), self.view)
            if self.view is not None and bool(sc.get("render_view_only", True)):
                self.window, self.box = view_window(raw_hw, self.render, self.view, self.box)
        patch_view_synthesis()
        patch_video_info()
        if self.frames:
            set_msaa(bool(sc.get("msaa", False)))
        self.world = vista.World([str(p) for p in traces], trace_config={"road_width": float(sc.road_width)})
        self.lanes = [read_lane(Path(p)) for p in traces]
        car_cfg = {"length": float(sc.car_length), "width": float(sc.car_width), "wheel_base": float(sc.wheel_base),
                   "steering_ratio": float(sc.steering_ratio), "lookahead_road": False}
        self.cars = []
        for _ in range(episodes * groups):
            car = self.world.spawn_agent(car_cfg)
            if self.frames:
                cam = car.spawn_camera({"name": str(sc.camera), "size": self.render})
                if getattr(cam, "view_synthesis", None) is not None:
                    _RENDERERS.append(cam.view_synthesis._renderer)
                    if self.window is not None:
                        _RENDERERS.append(narrow_camera(cam, self.window))
                    cam.view_synthesis._renderer = SkipEmptyScene(cam.view_synthesis._renderer)
            self.cars.append(car)
        self.dt, self.episodes, self.groups = float(sc.dt), int(episodes), int(groups)
        self.respawn(seed, lateral, yaw, self.steps, self.gains)

    def respawn(self, seed: int, lateral, yaw, steps: int, expert: dict | None) -> None:
        """Start every car's episode afresh as a world built with these arguments would (the same start frames,
        offsets, sensor streams and first render), keeping the loaded traces, cars and cameras: lateral, yaw (E,)
        m and rad, + left; steps: the episode length; expert: the reference drivers' gains (as in __init__)."""
        self.steps, self.gains = int(steps), None if expert is None else dict(expert)
        episodes, groups = self.episodes, self.groups
        need_s = self.steps * self.dt + END_MARGIN_S
        need_m = None if self.sc.get("speed") is None else float(self.sc.speed) * need_s
        locs = start_locations(self.world, episodes, int(seed), need_s, need_m)
        for e, loc in enumerate(locs):
            fn = _offset_fn(float(lateral[e]), float(yaw[e]))
            for g in range(groups):
                self.cars[g * episodes + e].reset(*loc, initial_dynamics_fn=fn)   # no camera: no render
        n = len(self.cars)
        self.t, self.dist, self.n_steps = np.zeros(n), np.zeros(n), np.zeros(n, np.int64)
        self.crashed, self.crashed_vista = np.zeros(n, bool), np.zeros(n, bool)
        self.done, self.cut_short = np.zeros(n, bool), np.zeros(n, bool)
        self.stale = np.zeros(n, bool)     # moved since its last render: observe renders it (VISTA's step_sensors)
        self._check()

    def _lane(self, i: int) -> tuple[float, float]:
        """The recorded car's (lateral offset m + left, heading error rad) from its lane centre at car i's time."""
        car = self.cars[i]
        lane = self.lanes[int(car.trace_index)] if hasattr(car, "trace_index") else None
        if lane is None:
            return 0.0, 0.0
        t, lat, head = lane
        ts = float(car.timestamp)
        return float(np.interp(ts, t, lat)), float(np.interp(ts, t, head))

    def offsets(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(lateral_offset m + left of the lane centre, heading_error rad + left, VISTA's relative_state.x
        m + right of the recorded path, relative_state.yaw rad), each (N,)."""
        rx = np.array([c.relative_state.x for c in self.cars], float)
        ryaw = np.array([c.relative_state.yaw for c in self.cars], float)
        lane = np.array([self._lane(i) for i in range(len(self.cars))], float).reshape(-1, 2)
        return lane[:, 0] - rx, lane[:, 1] + ryaw, rx, ryaw

    def _check(self):
        lat, head, rx, ryaw = self.offsets()
        live = ~(self.crashed | self.done)
        half, max_yaw = float(self.sc.road_width) / 2, float(self.sc.max_heading_rad)
        self.crashed |= live & ((np.abs(lat) > half) | (np.abs(head) > max_yaw))
        self.crashed_vista |= live & ((np.abs(rx) > half) | (np.abs(ryaw) > max_yaw))
        ended = live & ~self.crashed & np.array([bool(c.done) for c in self.cars])
        self.cut_short |= ended & (self.n_steps < self.steps)
        self.done |= ended

    def _need_gains(self, what: str) -> dict:
        if self.gains is None:
            raise UserError(f"sim=vista: the {what} reference driver needs the expert's gains (roadsim.expert); "
                            "this world was built without them")
        return self.gains

    def feedforward(self) -> np.ndarray:
        """(N,) 1/m: the recorded curvature (the trace's yaw rate / speed, VISTA's ``f_curvature``) where the
        recorded car was ``preview_s`` x (this car's speed / the recorded speed) s after the car's current place
        along its trace (VISTA's ``timestamp``): the road ahead by speed x preview_s metres, as roadsim's expert
        looks; clipped to the trace segment's last frame."""
        preview = float(self._need_gains("feedforward")["preview_s"])
        out = np.empty(len(self.cars))
        for i, car in enumerate(self.cars):
            tr, ts = car.trace, float(car.timestamp)
            if preview:
                seg = tr.good_timestamps[tr.multi_sensor.master_sensor][int(car.segment_index)]
                ts = min(ts + preview * float(car.speed) / max(float(tr.f_speed(ts)), 1e-3), float(seg[-1]))
            out[i] = float(tr.f_curvature(ts))
        return out

    def expert(self, noisy: bool = False) -> np.ndarray:
        """(N,) 1/m: roadsim's expert without its noise (synbench.roadsim.expert.expert_command): :meth:`feedforward`
        minus its lateral and heading feedback on the lane-centre offsets (+ left), at each car's speed. ``noisy``
        must be False: VISTA's world has no human-like noise model."""
        if noisy:
            raise UserError("sim=vista: the expert drives noise-free only (VISTA's world has no human-like noise)")
        g = self._need_gains("expert")
        lat, head, _, _ = self.offsets()
        speed = np.maximum(np.array([float(c.speed) for c in self.cars]), 1e-3)
        return expert_command(self.feedforward(), lat, head, speed, float(g["omega"]), float(g["zeta"]))

    def observe(self) -> np.ndarray:
        from synbench.data.readers_common import crop_resize
        if not self.frames:
            raise RuntimeError("VistaWorld built with frames=False (a driver that sees no frames) has no camera")
        h, w = self.input_size
        out = np.empty((len(self.cars), h, w, 3), np.uint8)
        for i, car in enumerate(self.cars):
            if self.stale[i]:      # rendered here, not in step: the same frame (the pose has not changed since)
                car.step_sensors()
                self.stale[i] = False
            img = np.asarray(car.observations[str(self.sc.camera)])
            if bool(self.sc.bgr):
                img = img[..., ::-1]
            out[i] = crop_resize(np.ascontiguousarray(img), self.box, (h, w), self.interp)
        return out

    def step(self, kappa) -> None:
        for i, car in enumerate(self.cars):
            if self.crashed[i] or self.done[i]:
                continue   # VISTA asserts on stepping a finished car
            v = float(self.sc.speed) if self.sc.get("speed") is not None else float(car.human_speed)
            car.step_dynamics(np.array([float(kappa[i]), v]), dt=self.dt)
            self.stale[i] = self.frames
            self.t[i] += self.dt
            self.n_steps[i] += 1
            self.dist[i] += float(car.speed) * self.dt
        self._check()

    def state(self) -> dict:
        c = self.cars
        lat, head, _, _ = self.offsets()
        return {"t": self.t.copy(), "x": np.array([k.ego_dynamics.x for k in c], float),
                "y": np.array([k.ego_dynamics.y for k in c], float),
                "yaw": np.array([k.ego_dynamics.yaw for k in c], float),
                "lateral_offset": lat, "heading_error": head,
                "road_curvature": np.array([k.human_curvature for k in c], float),
                "crashed": self.crashed.copy(), "crashed_vista": self.crashed_vista.copy(),
                "cut_short": self.cut_short.copy(), "distance": self.dist.copy(), "done": self.done.copy()}


def view_window(raw_hw, render, view, box):
    """(window (H, W) render px, box in the window's px) when the recorded view is centred in the trace camera
    and its render scales to whole pixels on each side (as export-trace writes it); else (None, box)."""
    x0, y0, x1, y1 = view
    pad = [(render[k] - (b - a) * render[k] / raw_hw[k]) / 2 for k, (a, b) in enumerate(((y0, y1), (x0, x1)))]
    if x0 + x1 != raw_hw[1] or y0 + y1 != raw_hw[0] or any(p != int(p) for p in pad):
        return None, box
    oy, ox = (int(p) for p in pad)
    return (render[0] - 2 * oy, render[1] - 2 * ox), (box[0] - ox, box[1] - oy, box[2] - ox, box[3] - oy)


def narrow_camera(cam, window):
    """Make VISTA camera ``cam`` (spawned at the trace camera's render size) render only the centred ``window``
    (H, W) px of it, at the same focal length: its virtual camera shrinks to the window and its view synthesis
    is rebuilt without VISTA's own background mesh, so that Camera.reset meshes the trace camera's whole frame
    (the margin stays visible to the car) at the ground plane's depth (VISTA's own mesh, from the virtual
    camera, sits at depth / 1.1: its lateral parallax over-shoots ~10 %). Returns the new renderer."""
    from vista.entities.sensors.camera_utils.ViewSynthesis import ViewSynthesis

    vc = cam._virtual_cam
    vc._height, vc._width = int(window[0]), int(window[1])
    vc._cx, vc._cy = window[1] / 2, window[0] / 2
    vc._CameraParams__compute_other_forms()
    cam._view_synthesis = ViewSynthesis(vc, cam._config, init_with_bg_mesh=False)
    return cam._view_synthesis._renderer


def trace_view(traces, raw_hw) -> tuple[int, int, int, int] | None:
    """The recording's frame inside the traces' camera (synbench_view.json, the same in every trace), or None."""
    views = {read_view(Path(p), raw_hw) for p in traces}
    if len(views) > 1:
        raise UserError(f"sim.traces: the traces place the recorded frame differently ({VIEW_FILE}: "
                        f"{sorted(views, key=str)}); export them with one data.trace.margin")
    return views.pop()


def _offset_fn(lateral: float, yaw: float):
    """VISTA initial_dynamics_fn: lateral m + left (VISTA's x is + right), yaw rad + left (as VISTA's)."""
    def fn(x, y, yaw0, steering, speed):
        return [x - lateral, y, yaw0 + yaw, steering, speed]
    return fn


def _expand(p: Path) -> list[Path]:
    """A trace folder as given, or a folder of them (export-trace's output: episode_NNNN/ each with
    params.xml) as its trace folders in name order."""
    if p.is_dir() and not (p / "params.xml").exists() and not (p / "camera_front.csv").exists():
        inner = sorted(q for q in p.iterdir() if (q / "params.xml").is_file())
        if inner:
            return inner
    return [p]


def trace_folders(sc) -> list[Path]:
    """The trace folders of a sim=vista config node (``sc.traces`` expanded by :func:`_expand`), each checked to
    be a VISTA trace (params.xml refused if it has a DTD), and sc.render_scale checked; bad input: UserError."""
    traces = [t for p in sc.traces for t in _expand(Path(p))]
    if not traces:
        raise UserError("config key sim.traces is empty: give VISTA trace folders, e.g. sim.traces=[data/trace]")
    for p in traces:
        if not (p / "camera_front.csv").exists() and not (p / "params.xml").exists():
            raise UserError(f"{p}: not a VISTA trace folder (no params.xml / camera_front.csv)")
        if (p / "params.xml").is_file():
            read_params(p / "params.xml")  # refuses a DTD before VISTA's own parser reads the file
    if int(sc.render_scale) < 1:
        raise UserError(f"config key sim.render_scale={sc.render_scale}: must be an integer >= 1")
    return traces


def vista_worlds(cfg, input_size, noise_levels, contract: dict | None = None, frames: bool = True):
    """sim=vista backend: one VistaWorld over cfg.sim.traces (their season label: sim.season).
    contract: the checkpoint's world contract (its crop and resize are applied to VISTA's frames); frames: False
    for a driver that sees none (the reference drivers: no camera is spawned, nothing is rendered). The reference
    drivers' gains are roadsim.expert's, their preview sim.reference_preview_s (null: roadsim.expert.preview_s)."""
    if vista_missing():
        raise UserError(vista_missing())
    import vista

    if bool(cfg.sim.get("fast_logging", True)):
        patch_logging()
    traces = trace_folders(cfg.sim)
    e, g = int(cfg.simulate.episodes), len(noise_levels)
    lat, yaw = spawn_offsets(int(cfg.seed), e, float(cfg.simulate.spawn_lateral_m), float(cfg.simulate.spawn_yaw_rad))
    steps = episode_steps(cfg.simulate, float(cfg.sim.dt))
    ex = cfg.get("roadsim", {}).get("expert")
    expert = None
    if ex is not None:
        pv = cfg.sim.get("reference_preview_s")
        expert = {"omega": float(ex.omega), "zeta": float(ex.zeta),
                  "preview_s": float(ex.preview_s if pv is None else pv)}
    key = json.dumps([[str(p) for p in traces], OmegaConf.to_container(cfg.sim, resolve=True), e, g,
                      [int(v) for v in input_size], contract, bool(frames)], sort_keys=True, default=str)
    world = _WORLDS.pop(key, None)
    if world is None:
        world = VistaWorld(vista, traces, cfg.sim, e, g, int(cfg.seed), input_size, lat, yaw, steps, contract,
                           frames=frames, expert=expert)
    else:
        world.respawn(int(cfg.seed), lat, yaw, steps, expert)
    _WORLDS[key] = world
    while len(_WORLDS) > 2:              # one with cameras, one without (the reference drivers)
        _WORLDS.pop(next(iter(_WORLDS)))
    yield WorldSpec(str(cfg.sim.season), world, e, steps, float(cfg.sim.dt),
                    {"traces": [str(p) for p in traces], "render": None if world.render is None else list(world.render)})


vista_worlds.wants_contract = True   # synbench.sim.closedloop passes the checkpoint's world contract
vista_worlds.wants_frames = True     # ... and frames=False for a driver that sees none (policy.needs_frames)
