"""VISTA as a worker of the outside-world protocol: ``sim=external sim.worker=synbench/sim/worker_vista.py``.

It drives exactly the :class:`~synbench.sim.vista_adapter.VistaWorld` that ``sim=vista`` drives in-process
(VISTA's logging patched, start frames that leave the whole episode inside its trace, ``cut_short`` for a car
that still reaches the end, lateral offset + left of the lane centre as roadsim, render at ``render_scale`` x
and shrink, VISTA's lane-boundary rule as ``crashed_vista`` beside synbench's), only in the interpreter
``sim.python`` names, e.g. a venv of its own with VISTA's pins. The master (synbench) computes every metric
from the poses; the reply carries ``cut_short`` and ``crashed_vista`` (worker_protocol.EPISODE_FLAGS), so a
cut-short episode is left out of the crash counts there as in-process, never counted as safe.

**Needs synbench importable in sim.python** (with the ``vista`` extra: ``VENV/bin/pip install -e
'PATH/TO/synbench[vista]'``, numpy >= 1.24 with synbench's shims): this file imports synbench.sim.vista_adapter
rather than keep a second copy of its logic. Its ``sim.config`` (all optional but ``traces``):

- every key of conf/sim/vista.yaml, with the defaults there: ``traces`` (trace folders, or folders of them),
  ``render_scale``, ``camera_size``, ``speed``, ``dt``, ``road_width``, ``max_heading_rad``, ``season`` ...;
- ``overrides``: config overrides composed before those (e.g. ``["platform=small_robot"]``, whose lane width
  the vista.yaml defaults take);
- ``frame`` [H, W], ``crop`` [x0, y0, x1, y1] (px of the recorded frames) and ``resize`` {size, interpolation}:
  the policy's input size and its training data's crop and resize (the world contract, synbench.contract;
  in-process sim=vista reads them from the checkpoint). Defaults: the hello's frame, else the recorded frame's
  size after crop / resize (a margin trace's synbench_view.json box, else the trace's frames); no crop, no
  resize. The hello declares frame, dt, crop and resize, so synbench refuses a checkpoint trained on other
  frames.

Each ``reset`` builds one VISTA world of N = G x E cars (car g*E + e drives episode e, as synbench sends
them) for ``spawn_steps`` steps; ``spawn_s`` is ignored (VISTA's start frames are drawn as in-process) and so is
``live`` (the world freezes its own crashed and finished cars: the same rule on the same poses as the master's).
Only ``season`` = the config's season is driven: VISTA's traces are of one season.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

# loaded as a file, worker_protocol puts synbench/sim/ first on sys.path: keep its modules from shadowing others
_HERE = str(Path(__file__).resolve().parent)
sys.path[:] = [p for p in sys.path if not p or str(Path(p).resolve()) != _HERE]

#: sim.config keys besides conf/sim/vista.yaml's
OWN_KEYS = ("overrides", "frame", "crop", "resize")


class World:
    """Batched: one VistaWorld of N cars per reset."""

    def __init__(self, config: dict, seed: int, frame, dt):
        try:
            from synbench.sim import vista_adapter as va
        except ImportError as e:
            raise RuntimeError(f"the VISTA worker needs synbench in this interpreter ({e}): install it here with "
                               "`pip install -e 'PATH/TO/synbench[vista]'`") from None
        from omegaconf import OmegaConf

        from synbench.config import compose
        from synbench.data.vista_trace import read_params
        from synbench.errors import UserError

        self.va, self.UserError = va, UserError
        config = dict(config or {})
        full = compose(["sim=vista", *map(str, config.get("overrides") or [])])
        base = OmegaConf.create(OmegaConf.to_container(full.sim, resolve=True))   # ${platform...} need the root
        unknown = sorted(set(config) - set(base) - set(OWN_KEYS) - {"name"})
        if unknown:
            raise UserError(f"sim.config.{unknown[0]} is not a key of the VISTA worker; valid: {', '.join(OWN_KEYS)}, "
                            f"{', '.join(k for k in base if k != 'name')}")
        self.sc = OmegaConf.merge(base, {k: v for k, v in config.items() if k in base})
        why = va.vista_missing()
        if why:
            raise UserError(why)
        import vista
        self.vista = vista
        if bool(self.sc.fast_logging):
            va.patch_logging()
        self.traces = va.trace_folders(self.sc)
        self.seed = int(seed)
        crop, resize = config.get("crop"), config.get("resize")
        self.contract = {"crop": None if crop is None else [int(v) for v in crop],
                         "resize": None if resize is None else dict(resize)}
        params = self.traces[0] / "params.xml"
        intr = read_params(params) if params.is_file() else None
        raw = None if intr is None else (int(intr["height"]), int(intr["width"]))
        view = None if raw is None else va.trace_view(self.traces, raw)
        if config.get("frame") is not None or frame is not None:
            self.frame = tuple(int(v) for v in (config.get("frame") or frame))
        elif self.contract["resize"] is not None:
            self.frame = tuple(int(v) for v in self.contract["resize"]["size"])
        elif self.contract["crop"] is not None:
            x0, y0, x1, y1 = self.contract["crop"]
            self.frame = (y1 - y0, x1 - x0)
        elif view is not None:
            self.frame = (view[3] - view[1], view[2] - view[0])
        elif raw is not None:
            self.frame = raw
        else:
            raise UserError("sim.config.frame: the traces have no params.xml to take the frame size from; give [H, W]")
        if raw is not None:       # the in-process checks, now rather than at the first reset
            va.frame_geometry(raw, self.frame, self.contract, int(self.sc.render_scale), self.sc.get("camera_size"),
                              view)
        self.world = None

    def info(self) -> dict:
        return {"name": f"VISTA {getattr(self.vista, '__version__', '?')} (worker_vista)", "frame": list(self.frame),
                "dt": float(self.sc.dt), **self.contract}

    def reset(self, season: str, episode, spawn: dict):
        if season != str(self.sc.season):
            raise self.UserError(f"the VISTA worker drives traces of season {self.sc.season!r} (sim.config.season), "
                                 f"not {season!r}: drive them once, with simulate.seasons=[{self.sc.season}]")
        episode = np.asarray(episode, np.int64)
        n = episode.size
        e = int(episode.max()) + 1 if n else 0
        g = n // e if e else 0
        if n == 0 or g * e != n or not np.array_equal(episode, np.tile(np.arange(e), g)):
            raise self.UserError(f"reset: episodes {episode.tolist()[:12]} are not G repeats of 0..E-1")
        lat, yaw = (np.asarray(spawn[k], np.float64) for k in ("lateral", "yaw"))
        if not (np.array_equal(lat, np.tile(lat[:e], g)) and np.array_equal(yaw, np.tile(yaw[:e], g))):
            raise self.UserError("reset: the spawns of an episode differ between its noise groups")
        steps = np.asarray(spawn.get("steps", [0]), np.int64)
        if steps.size == 0 or steps.min() < 1 or (steps != steps[0]).any():
            raise self.UserError("reset: no spawn_steps (the most steps synbench drives): a synbench older than "
                                 "this worker? update it")
        self.world = None        # the last world's cameras are kept alive by vista_adapter (shared EGL display)
        self.world = self.va.VistaWorld(self.vista, self.traces, self.sc, e, g, self.seed, self.frame, lat[:e],
                                        yaw[:e], int(steps[0]), self.contract)
        return self._reply()

    def step(self, kappa, live):
        self.world.step(np.asarray(kappa, np.float64))
        return self._reply()

    def _reply(self):
        return self.world.observe(), self.world.state()

    def close(self) -> None:
        self.world = None
