"""``sim=external``: a world driven by a worker process in another interpreter (outside-world protocol v1).

synbench stays the master: it spawns ``sim.python synbench/sim/worker_protocol.py sim.worker`` with
pipes for stdin/stdout (the protocol; stderr is captured for error messages), sends the spawns and
the policy's commands, and computes every metric from the poses the worker returns, applying the
crash rule of docs/science.md §5.2 itself (sim.road_width, sim.max_heading_rad) on top of any crash the
worker reports. Protocol spec: synbench/sim/worker_protocol.py and docs/extending.md, "Bring your own
simulator". Pipes rather than a socket: nothing to bind or clean up, the worker ends when synbench
does (end of input), and a round trip costs tens of microseconds (measured by ``bench simulate``).

Any failure of the worker (exit, hang past sim.timeout_s, a malformed or inconsistent reply, an
error it reports) is a UserError naming the worker and what was wrong; outputs are written only
after the drive (stages/simulate.py), so nothing is half-written.
"""
from __future__ import annotations

import atexit
import collections
import fcntl
import json
import math
import mmap
import os
import select
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from synbench.errors import UserError
from synbench.seeding import spawn_offsets
from synbench.sim import worker_protocol as wp
from synbench.sim.spec import WorldSpec, episode_steps

HELPER = Path(wp.__file__).resolve()
F_SETPIPE_SZ = 1031            # Linux fcntl: pipe capacity (fewer wake-ups for large frame batches)
PIPE_BYTES = 1 << 20
#: pose fields that must be finite for every car still driving
FINITE = ("t", "x", "y", "yaw", "lateral_offset", "heading_error", "distance")
_OPEN: dict[str, "Worker"] = {}     # workers started by world_contract, reused by external_worlds
_LAST: dict = {}                    # protocol timing of the last finished drive (bench simulate reads it)


class Worker:
    """One worker process and its pipes; ``call`` sends a message and waits for the reply."""

    def __init__(self, python: str, spec: str, timeout_s: float, config: dict, seed: int, frame, dt,
                 shared_memory: bool = True):
        self.spec, self.timeout, self.shared_memory = str(spec), float(timeout_s), bool(shared_memory)
        self.name = f"sim.worker={self.spec}"
        self.stderr = collections.deque(maxlen=50)
        try:
            self.proc = subprocess.Popen([str(python), str(HELPER), self.spec], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=0)
        except OSError as e:
            raise UserError(f"{self.name}: cannot start sim.python={python} ({e.strerror or e})") from None
        self.name = f"{self.name} (pid {self.proc.pid})"
        for f in (self.proc.stdin, self.proc.stdout):
            try:
                fcntl.fcntl(f.fileno(), F_SETPIPE_SZ, PIPE_BYTES)
            except OSError:
                pass
        self._err = threading.Thread(target=self._drain, daemon=True)
        self._err.start()
        atexit.register(self.kill)
        self.rtt, self.work = [], []      # round trips of step messages and the worker's own time, s
        self.max_payload = 1 << 16        # bytes a reply may carry (raised to a batch's frames and poses by reset)
        t0 = time.perf_counter()
        self.hello = self.call("hello", {"protocol": wp.PROTOCOL, "config": config, "seed": int(seed),
                                         "frame": frame, "dt": dt})[0]
        got = self.hello.get("protocol")
        if got != wp.PROTOCOL:
            self.kill()
            raise UserError(f"{self.name}: speaks protocol version {got}, synbench speaks {wp.PROTOCOL}; "
                            f"use the worker_protocol.py of this synbench ({HELPER})")
        fr, dt_w = self.hello.get("frame"), self.hello.get("dt")
        if not (isinstance(fr, list) and len(fr) == 2 and all(isinstance(v, int) and v > 0 for v in fr)):
            self.fail(f"hello declares frame={fr!r}, not [H, W] of positive ints")
        if not (isinstance(dt_w, (int, float)) and dt_w > 0 and math.isfinite(dt_w)):
            self.fail(f"hello declares dt={dt_w!r}, not a positive number of seconds")
        self.frame, self.dt = (int(fr[0]), int(fr[1])), float(dt_w)
        self.start_s = time.perf_counter() - t0      # process start, imports and the worker's constructor

    def _drain(self):
        for line in iter(self.proc.stderr.readline, b""):
            self.stderr.append(line.decode("utf-8", "replace").rstrip())

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def fail(self, what: str):
        """Stop the worker and raise one line naming it, what was wrong and its last stderr line."""
        self.kill()
        self._err.join(timeout=1.0)
        last = next((ln for ln in reversed(self.stderr) if ln.strip()), None)
        # drop it when it repeats the error (a traceback's last line names the exception's module: a.b.UserError: ...)
        last = None if last is None or last.strip() in what or last.split(": ", 1)[-1].strip() in what else last
        raise UserError(f"{self.name}: {what}" + (f"; its last stderr line: {last.strip()[:300]}" if last else ""))

    def _read(self, n: int, deadline: float, op: str) -> bytearray:
        buf = bytearray(n)
        view, got, fd = memoryview(buf), 0, self.proc.stdout.fileno()
        while got < n:
            left = deadline - time.perf_counter()
            if left <= 0 or not select.select([fd], [], [], left)[0]:
                self.fail(f"no reply to {op} within sim.timeout_s={self.timeout:g} s (hung?)")
            k = os.readv(fd, [view[got:]])
            if k == 0:
                self.fail(f"{self._exit_status()} before replying to {op}")
            got += k
        return buf

    def _exit_status(self) -> str:
        try:
            return f"exited with status {self.proc.wait(timeout=5)}"
        except subprocess.TimeoutExpired:
            return "closed its stdout"

    def call(self, op: str, header: dict | None = None, arrays: dict | None = None) -> tuple[dict, dict]:
        """Send ``op`` and return the reply (header, arrays); any failure raises UserError via fail()."""
        t0 = time.perf_counter()
        try:
            wp.write_message(self.proc.stdin.fileno(), {"op": op, **(header or {})}, arrays)
        except OSError:
            self.fail(f"{self._exit_status()} before {op} could be sent")
        deadline = t0 + self.timeout
        hl, pl = wp.PREFIX.unpack(self._read(wp.PREFIX.size, deadline, op))
        if hl > wp.MAX_HEADER or pl > self.max_payload:
            self.fail(f"malformed reply to {op}: header of {hl} and payload of {pl} bytes (at most {wp.MAX_HEADER} "
                      f"and {self.max_payload})")
        body = self._read(hl + pl, deadline, op)      # header and payload in as few reads as the pipe allows
        try:
            head, arr = wp.decode(bytes(body[:hl]), memoryview(body)[hl:])
        except (wp.ProtocolError, ValueError, OverflowError, KeyError, TypeError) as e:   # anything a bad header gives
            self.fail(f"malformed reply to {op}: {e}")
        if head["op"] == "error":
            self.fail(f"failed in {op}: {head.get('message', '?')}")
        if head["op"] != {"hello": "hello", "close": "bye"}.get(op, "frame"):
            self.fail(f"malformed reply to {op}: op {head['op']!r}")
        return head, arr

    def close(self):
        if self.proc.poll() is None:
            try:
                self.call("close")
            finally:
                try:
                    self.proc.wait(timeout=self.timeout)
                except subprocess.TimeoutExpired:
                    self.kill()
        for f in (self.proc.stdin, self.proc.stdout):
            f.close()


class ExternalWorld:
    """The Fleet protocol (synbench.sim.closedloop) over a worker: N cars, one message per reset / step.

    ``steps`` (the most steps the loop drives) goes to the worker as spawn_steps. Episode flags the worker
    reports (worker_protocol.EPISODE_FLAGS: cut_short, crashed_vista) are kept per car, sticky, from replies
    while that car still drives, and appear in state() as sim=vista's do (closedloop.EPISODE_FLAGS)."""

    def __init__(self, worker: Worker, season: str, episode, s0, lateral, yaw, road_width: float, max_heading: float,
                 steps: int = 0):
        self.w, self.n = worker, len(episode)
        self.slots = None
        self.road_width, self.max_heading = float(road_width), float(max_heading)
        self.crashed = np.zeros(self.n, bool)
        self.done = np.zeros(self.n, bool)
        self.reasons: list[str | None] = [None] * self.n
        self.flags: dict[str, np.ndarray] = {}     # wp.EPISODE_FLAGS the worker reports, sticky while a car drives
        arrays = {"episode": np.asarray(episode, "<i8"), "spawn_s": np.asarray(s0, "<f8"),
                  "spawn_lateral": np.asarray(lateral, "<f8"), "spawn_yaw": np.asarray(yaw, "<f8"),
                  "spawn_steps": np.full(self.n, int(steps), "<i8")}
        head = {"season": str(season)}
        shape = (self.n, *worker.frame, 3)
        u1, f8, b1 = (np.dtype(t) for t in (np.uint8, np.float64, np.bool_))
        self.want = {"frames": (shape, u1), **{k: ((self.n,), f8) for k in wp.STATE_FIELDS},
                     **{k: ((self.n,), b1) for k in wp.FLAGS}}          # every reply's arrays: (shape, dtype)
        worker.max_payload = (int(np.prod(shape)) + self.n * (8 * len(wp.STATE_FIELDS) + len(wp.FLAGS) + len(wp.EPISODE_FLAGS))
                              + (1 << 16))
        if worker.shared_memory and worker.hello.get("shm") is True and self.n:
            # frames through a file both processes map (one copy, in the worker) instead of the pipe (two
            # copies and a wake-up per pipe-full); unlinked once the worker has it open, so nothing is left behind
            fd, path = tempfile.mkstemp(prefix=f"synbench-frames-{os.getpid()}-", dir="/dev/shm" if os.path.isdir("/dev/shm") else None)
            try:
                os.ftruncate(fd, 2 * int(np.prod(shape)))
                self.slots = np.frombuffer(mmap.mmap(fd, 2 * int(np.prod(shape))), np.uint8).reshape(2, *shape)
                head["shm"] = {"path": path, "slots": 2, "shape": list(shape)}
                self._take("reset", *worker.call("reset", head, arrays))
            finally:
                os.close(fd)
                os.unlink(path)
        else:
            self._take("reset", *worker.call("reset", head, arrays))

    def _take(self, op: str, head: dict, arr: dict) -> None:
        h, w = self.w.frame
        slot = head.get("frames_slot")
        if slot is not None:
            if self.slots is None or slot not in (0, 1) or "frames" in arr:
                self.w.fail(f"malformed reply to {op}: frames_slot={slot!r} (shared memory offered: "
                            f"{self.slots is not None}, slots 0 and 1)")
            arr = {**arr, "frames": self.slots[slot]}    # valid until the step after next overwrites the slot
        for k, (shape, dt) in self.want.items():
            a = arr.get(k)
            if a is None:
                self.w.fail(f"malformed reply to {op}: no array {k!r}")
            if a.shape != shape or a.dtype != dt:
                self.w.fail(f"malformed reply to {op}: {k} is {a.dtype}{list(a.shape)}, expected "
                            f"{dt}{list(shape)} (frame {h}x{w} declared in hello, {self.n} cars)")
        for k in wp.EPISODE_FLAGS:
            a = arr.get(k)
            if a is not None and (a.shape != (self.n,) or a.dtype != np.bool_):
                self.w.fail(f"malformed reply to {op}: {k} is {a.dtype}{list(a.shape)}, expected bool[{self.n}]")
        live = ~(self.crashed | self.done)
        for k in wp.EPISODE_FLAGS:       # e.g. cut_short: the master must never count that episode as safe
            if k in arr:
                self.flags[k] = self.flags.get(k, np.zeros(self.n, bool)) | (live & arr[k])
        finite = np.isfinite(np.concatenate([arr[k] for k in FINITE])).reshape(len(FINITE), self.n)   # one check
        if not finite[:, live].all():
            k = FINITE[int(np.flatnonzero(~finite[:, live].all(axis=1))[0])]
            self.w.fail(f"malformed reply to {op}: {k} has NaN or inf for a car still driving")
        reasons = head.get("crash") or {}
        if not isinstance(reasons, dict):
            self.w.fail(f"malformed reply to {op}: crash is not an object {{car: reason}}")
        self.frames = arr["frames"]
        self.st = {k: arr[k] for k in wp.STATE_FIELDS}
        rule_lat = np.abs(arr["lateral_offset"]) > self.road_width / 2
        rule_head = np.abs(arr["heading_error"]) > self.max_heading
        now = live & (arr["crashed"] | rule_lat | rule_head)
        for i in now.nonzero()[0]:
            self.reasons[i] = (str(reasons.get(str(i))) if str(i) in reasons else
                               "lateral" if rule_lat[i] else "heading" if rule_head[i] else "worker")
        self.crashed |= now
        self.done |= live & arr["done"]

    def observe(self) -> np.ndarray:
        return self.frames

    def step(self, kappa) -> None:
        kappa = np.broadcast_to(np.asarray(kappa, np.float64), (self.n,))
        if not np.all(np.isfinite(kappa)):
            raise ValueError("ExternalWorld.step: kappa has NaN or inf entries")
        t0 = time.perf_counter()
        head, arr = self.w.call("step", None, {"kappa": kappa, "live": ~(self.crashed | self.done)})
        self._take("step", head, arr)
        self.w.rtt.append(time.perf_counter() - t0)        # message out, worker, reply in, checked
        work = head.get("work_s")
        self.w.work.append(float(work) if isinstance(work, (int, float)) else math.nan)

    def state(self) -> dict:
        return {**{k: v.copy() for k, v in self.st.items()}, "crashed": self.crashed.copy(), "done": self.done.copy(),
                **{k: v.copy() for k, v in self.flags.items()}}


def _key(cfg) -> str:
    from omegaconf import OmegaConf
    s = cfg.sim
    return json.dumps([str(s.python), str(s.worker), float(s.timeout_s), bool(s.shared_memory), OmegaConf.to_container(s.config, resolve=True),
                       int(cfg.seed)])


def _python(cfg) -> str:
    return sys.executable if cfg.sim.get("python") in (None, "") else str(cfg.sim.python)


def open_worker(cfg, frame=None) -> Worker:
    """The worker of cfg.sim (started now, or the one world_contract started for this config)."""
    from omegaconf import OmegaConf
    if not cfg.sim.get("worker"):
        raise UserError("config key sim.worker is empty: name the worker, e.g. sim.worker=synbench.sim.worker_roadsim "
                        "or sim.worker=path/to/my_world.py")
    if float(cfg.sim.timeout_s) <= 0:
        raise UserError(f"config key sim.timeout_s={cfg.sim.timeout_s}: must be > 0 s")
    key = _key(cfg)
    if key in _OPEN and _OPEN[key].proc.poll() is None:
        return _OPEN[key]
    w = Worker(_python(cfg), str(cfg.sim.worker), float(cfg.sim.timeout_s),
               OmegaConf.to_container(cfg.sim.config, resolve=True) or {}, int(cfg.seed),
               None if frame is None else [int(v) for v in frame], None, bool(cfg.sim.shared_memory))
    _OPEN[key] = w
    return w


def external_contract(cfg) -> dict:
    """The world contract (synbench.contract) the worker declares in its hello: image_size, dt (+ camera, crop, resize)."""
    w = open_worker(cfg)
    out = {"image_size": list(w.frame), "dt": w.dt}
    for k in ("camera", "crop", "resize"):
        if k in w.hello:
            out[k] = w.hello[k]
    return out


def last_stats() -> dict:
    """Protocol timing of the last finished sim=external drive (see Worker.rtt / work)."""
    return dict(_LAST)


def external_worlds(cfg, input_size, noise_levels):
    """sim=external backend: one ExternalWorld per season of simulate.seasons, all on one worker process."""
    sc = cfg.simulate
    e, g = int(sc.episodes), len(noise_levels)
    key = _key(cfg)
    w = open_worker(cfg, input_size)
    try:
        if w.frame != tuple(int(v) for v in input_size):
            w.fail(f"frames are {w.frame[0]}x{w.frame[1]} (hello) but the checkpoint's input size is "
                   f"{input_size[0]}x{input_size[1]}")
        lat, yaw = spawn_offsets(int(cfg.seed), e, float(sc.spawn_lateral_m), float(sc.spawn_yaw_rad))
        s0 = np.full(e * g, math.nan if sc.spawn_s_m is None else float(sc.spawn_s_m))
        for season in sc.seasons:
            steps = episode_steps(sc, w.dt)
            world = ExternalWorld(w, str(season), np.tile(np.arange(e), g), s0, np.tile(lat, g), np.tile(yaw, g),
                                  float(cfg.sim.road_width), float(cfg.sim.max_heading_rad), steps)
            yield WorldSpec(str(season), world, e, steps, w.dt,
                            {"worker": w.spec, "worker_name": w.hello.get("name")})
        rtt, work = np.array(w.rtt), np.array(w.work)
        _LAST.clear()
        _LAST.update({"worker": w.spec, "steps": int(rtt.size), "cars": e * g, "start_s": w.start_s,
                      "rtt_median_s": float(np.median(rtt)) if rtt.size else math.nan,
                      "work_median_s": float(np.nanmedian(work)) if work.size else math.nan,
                      # NaN where the worker reports no work_s: its overhead is then unknown, not zero
                      "overhead_median_s": float(np.nanmedian(rtt - work)) if rtt.size else math.nan})
        w.close()
    finally:
        _OPEN.pop(key, None)
        w.kill()
