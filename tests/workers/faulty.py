"""Workers that break the outside-world protocol in one way each (tests/test_external_worker.py).

Loaded by synbench/sim/worker_protocol.py as ``tests/workers/faulty.py:Class``; imports only numpy.
"""
import os
import sys
import time

import numpy as np

import worker_protocol as wp   # the helper that loaded this file (no synbench here)

FIELDS = ("t", "x", "y", "yaw", "lateral_offset", "heading_error", "road_curvature", "distance")


class Good:
    """Drives straight and never crashes: frames of (step index) grey, x = speed * t."""

    frame, dt = [8, 12], 0.1

    def __init__(self, config, seed, frame, dt):
        self.frame = list(config.get("frame", self.frame))

    def info(self):
        return {"frame": self.frame, "dt": self.dt, "name": type(self).__name__}

    def reset(self, season, episode, spawn):
        self.n, self.k = len(episode), 0
        return self._reply()

    def _reply(self):
        f = np.full((self.n, *self.frame, 3), self.k % 256, np.uint8)
        st = {k: np.zeros(self.n) for k in FIELDS}
        st["t"] = st["t"] + self.k * self.dt
        st["x"] = st["t"] * 10.0
        st["distance"] = st["x"].copy()
        return f, st

    def step(self, kappa, live):
        self.k += 1
        return self._reply()

    def close(self):
        pass


class CrashStart(Good):
    def __init__(self, config, seed, frame, dt):
        print("CrashStart: the simulator's licence server is down", file=sys.stderr, flush=True)
        os._exit(3)


class CrashMid(Good):
    def step(self, kappa, live):
        if self.k == 1:
            print("CrashMid: segmentation fault in the physics engine", file=sys.stderr, flush=True)
            os._exit(4)
        return super().step(kappa, live)


class Raises(Good):
    def step(self, kappa, live):
        raise RuntimeError("road network has no lane 7")


class Hang(Good):
    def step(self, kappa, live):
        time.sleep(60)


class BadJson(Good):
    def step(self, kappa, live):
        os.write(wp.OUT_FD, wp.PREFIX.pack(6, 0) + b"{oops}")
        time.sleep(60)


class Huge(Good):
    def step(self, kappa, live):
        os.write(wp.OUT_FD, wp.PREFIX.pack(2, (1 << 32) - 1) + b"{}")   # claims 4 GiB: refused before reading it
        time.sleep(60)


class WrongSize(Good):
    def step(self, kappa, live):
        self.frame = [8, 10]
        return super().step(kappa, live)


class NanPose(Good):
    """Car 1's heading error turns NaN on the second step while it still drives."""

    def _reply(self):
        f, st = super()._reply()
        if self.k >= 2:
            st["heading_error"][1] = np.nan
        return f, st


class OldVersion(Good):
    def __init__(self, config, seed, frame, dt):
        super().__init__(config, seed, frame, dt)
        wp.PROTOCOL = 99


class SlowClock(Good):
    dt = 0.05


class OneCar:
    """Unbatched (one car per instance): frames of the car's episode id, crashes on its own at step 3."""

    batched = False

    def __init__(self, config, seed, frame, dt):
        self.k = 0

    def info(self):
        return {"frame": [4, 6], "dt": 0.1}

    def reset(self, season, episode, spawn):
        self.e, self.k = episode, 0
        return self._reply()

    def _reply(self):
        st = {k: 0.0 for k in FIELDS}
        st["t"] = self.k * 0.1
        st["crashed"] = self.e == 1 and self.k >= 3
        st["crash"] = "collision" if st["crashed"] else None
        return np.full((4, 6, 3), self.e, np.uint8), st

    def step(self, kappa):
        self.k += 1
        return self._reply()

    def close(self):
        pass


class Isolated(Good):
    """Names, in its hello, every synbench module loaded in the worker process (none: the helper is standalone)."""

    def info(self):
        return {**super().info(), "name": ",".join(sorted(m for m in sys.modules if m.split(".")[0] == "synbench"))}


class EndsEarly(Good):
    """Reports the optional episode flags (worker_protocol.EPISODE_FLAGS): car 1's recording runs out 4 steps before
    the spawn_steps synbench sent (done + cut_short); car 0's own crash rule (crashed_vista) fires at step 3 while it
    drives on; a crashed_vista reported for car 1 after it ended must not count."""

    def reset(self, season, episode, spawn):
        self.end = int(spawn["steps"][1]) - 4
        return super().reset(season, episode, spawn)

    def _reply(self):
        f, st = super()._reply()
        car = np.arange(self.n)
        st["done"] = (car == 1) & (self.k >= self.end)
        st["cut_short"] = st["done"].copy()
        st["crashed_vista"] = ((car == 0) & (self.k >= 3)) | ((car == 1) & (self.k >= self.end + 1))
        return f, st


class IntoSlot(Good):
    """Renders into the shared slot when the protocol offers one (``out``): pixel [0, 0, 0, 1] says whether it
    got one (1) and [0, 0, 0, 2] which reply wrote it, so the master can see both."""

    def reset(self, season, episode, spawn, out=None):
        self.n, self.k = len(episode), 0
        return self._into(out)

    def step(self, kappa, live, out=None):
        self.k += 1
        return self._into(out)

    def _into(self, out):
        f, st = self._reply()
        if out is None:
            return f, st
        out[:] = f
        out[0, 0, 0, 1:] = (1, self.k)
        return out, st
