"""The worker side of synbench's outside-world protocol (``sim=external``), version 1. Pure stdlib + numpy.

This file must stay importable without synbench: synbench starts it as a script in the worker's own
interpreter (``sim.python``), ``PYTHON worker_protocol.py SPEC``, and it loads SPEC (``path/to/file.py``
or ``package.module``, optionally ``:ClassName``, default ``World``), builds one instance and answers
synbench's messages until ``close`` or end of input. A lab may also copy this file next to its simulator.
The spec is docs/extending.md, "Bring your own simulator"; in short:

Wire: every message is ``struct "<II"`` (header length, payload length, bytes) + a UTF-8 JSON header +
the payload, the raw bytes of the arrays the header lists in ``"arrays": [[name, dtype, shape], ...]``
(dtypes ``u1 b1 i8 f8``, little-endian, C order, concatenated in that order). Nothing is pickled.

Master -> worker ``op``: ``hello`` {protocol, config, seed, frame [H, W], dt} · ``reset`` {season} +
arrays episode i8 (N,), spawn_s / spawn_lateral / spawn_yaw f8 (N,) (spawn_s NaN: the world's default),
spawn_steps i8 (N,) (the most steps synbench drives the car, for a world that picks start points that fit) ·
``step`` + arrays kappa f8 (N,) (curvature, 1/m), live b1 (N,) (cars synbench still drives) · ``close``.
Worker -> master: ``hello`` {protocol, name, batched, shm, frame [H, W], dt, (camera, crop, resize)} ·
``frame`` {work_s, crash: {car: reason}, (frames_slot)} + arrays frames u1 (N, H, W, 3) and STATE_FIELDS
f8 (N,), crashed / done b1 (N,), optionally EPISODE_FLAGS b1 (N,) (after a reset and after every step) ·
``bye`` · ``error`` {message}
(then the worker exits). Large frame batches may travel through a shared-memory file instead of the
pipe: ``reset`` may carry {"shm": {path, slots, shape}} (offered only to a worker whose hello says
shm: true); the reply then has ``frames_slot`` k instead of the frames array, the frames lying in
slot k of that file.

The worker class (batched, the default)::

    class World:
        def __init__(self, config: dict, seed: int, frame: list, dt: float | None): ...
        def info(self) -> dict        # {"frame": [H, W], "dt": s, "name": str} (+ camera/crop/resize)
        def reset(self, season: str, episode, spawn: dict) -> tuple[frames, state]
        def step(self, kappa, live) -> tuple[frames, state]      # (N,) arrays in, same out
        # optional: reset(..., out=None) / step(..., out=None) take the shared slot, uint8 (N, H, W, 3),
        # to render into and return as frames (no copy of the batch in the worker)
        def close(self) -> None

``frames`` uint8 (N, H, W, 3) RGB; ``state`` a dict of (N,) arrays with every STATE_FIELDS key, optional
``crashed``, ``done``, EPISODE_FLAGS (bool) and ``crash`` (list of N reasons or None). A class with ``batched = False``
drives one car per instance: ``reset(season, episode: int, spawn: dict of floats) -> (frame, state of
scalars)``, ``step(kappa: float) -> (frame, state)``; this module makes N of them and stacks their replies.
"""
from __future__ import annotations

import importlib
import importlib.util
import inspect
import json
import math
import mmap
import os
import struct
import sys
import time
import traceback
from pathlib import Path

import numpy as np

PROTOCOL = 1                      #: the protocol version this file speaks
PREFIX = struct.Struct("<II")     #: header length, payload length (bytes)
MAX_HEADER = 1 << 20              #: a longer header is malformed
DTYPES = {"u1": np.dtype("u1"), "b1": np.dtype("?"), "i8": np.dtype("<i8"), "f8": np.dtype("<f8")}
#: per-car pose fields of every frame reply (closedloop.STATE_FIELDS, plus the distance driven)
STATE_FIELDS = ("t", "x", "y", "yaw", "lateral_offset", "heading_error", "road_curvature", "distance")
FLAGS = ("crashed", "done")
#: optional per-car flags a frame reply may carry (synbench.sim.closedloop.EPISODE_FLAGS): ``cut_short``, the world
#: ended the episode early without a crash (its recording ran out: never counted as a safe episode);
#: ``crashed_vista``, a crash rule of the world's own, reported beside synbench's (sticky on the master)
EPISODE_FLAGS = ("crashed_vista", "cut_short")
OUT_FD: int | None = None         #: the protocol's output descriptor while serving (the real stdout; fd 1 is stderr)


class ProtocolError(Exception):
    """A message that does not follow the protocol (the text says what was wrong)."""


# ------------------------------------------------------------------------------------- wire
def dtype_code(a: np.ndarray) -> str:
    for code, dt in DTYPES.items():
        if a.dtype == dt:
            return code
    raise ProtocolError(f"array dtype {a.dtype} is not one of {', '.join(DTYPES)}")


def encode(header: dict, arrays: dict | None = None) -> list:
    """[prefix, header bytes, array buffers...] of one message (write them in order; no copies of the arrays)."""
    arrays = {k: np.ascontiguousarray(v) for k, v in (arrays or {}).items()}
    head = dict(header, arrays=[[k, dtype_code(v), list(v.shape)] for k, v in arrays.items()])
    hb = json.dumps(head, allow_nan=False, separators=(",", ":")).encode()
    bufs = [memoryview(v).cast("B") for v in arrays.values()]
    return [PREFIX.pack(len(hb), sum(b.nbytes for b in bufs)), hb, *bufs]


def write_message(fd: int, header: dict, arrays: dict | None = None) -> None:
    """One message in one gathering write (the reader wakes once, not once per array) where the pipe takes it."""
    parts = [memoryview(p).cast("B") for p in encode(header, arrays)]
    while parts:
        n = os.writev(fd, parts[:1024])          # IOV_MAX
        while parts and n >= parts[0].nbytes:
            n -= parts[0].nbytes
            parts.pop(0)
        if parts and n:
            parts[0] = parts[0][n:]


def decode(hb: bytes, payload) -> tuple[dict, dict]:
    """(header, {name: array}) of one message; arrays are views into ``payload`` (writable, no copy)."""
    try:
        header = json.loads(hb.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as e:
        raise ProtocolError(f"header is not JSON ({e})") from None
    if not isinstance(header, dict) or not isinstance(header.get("op"), str):
        raise ProtocolError("header is not a JSON object with a string 'op'")
    arrays, at = {}, 0
    specs = header.get("arrays", [])
    if not isinstance(specs, list):
        raise ProtocolError("'arrays' is not a list")
    for spec in specs:
        if not (isinstance(spec, list) and len(spec) == 3 and isinstance(spec[0], str) and spec[1] in DTYPES
                and isinstance(spec[2], list) and all(isinstance(d, int) and d >= 0 for d in spec[2])):
            raise ProtocolError(f"array spec {str(spec)[:80]} is not [name, one of {'/'.join(DTYPES)}, [dims >= 0]]")
        name, code, shape = spec
        count = math.prod(shape)             # Python ints: exact, and ~50x cheaper than np.prod on a short list
        n = DTYPES[code].itemsize * count
        if at + n > len(payload):
            raise ProtocolError(f"array {name!r} {code}{shape} needs {at + n} payload bytes, the message has {len(payload)}")
        arrays[name] = np.frombuffer(payload, DTYPES[code], count, at).reshape(shape)
        at += n
    if at != len(payload):
        raise ProtocolError(f"the arrays take {at} bytes but the payload has {len(payload)}")
    return header, arrays


def read_exact(fd: int, n: int) -> bytearray | None:
    """n bytes from fd (blocking); None at end of input before the first byte."""
    buf = bytearray(n)
    view, got = memoryview(buf), 0
    while got < n:
        k = os.readv(fd, [view[got:]])
        if k == 0:
            if got == 0:
                return None
            raise ProtocolError(f"input ended after {got} of {n} bytes")
        got += k
    return buf


def read_message(fd: int) -> tuple[dict, dict] | None:
    """The next message on fd (blocking), or None at end of input."""
    prefix = read_exact(fd, PREFIX.size)
    if prefix is None:
        return None
    hl, pl = PREFIX.unpack(prefix)
    if hl > MAX_HEADER:
        raise ProtocolError(f"header of {hl} bytes (at most {MAX_HEADER})")
    body = read_exact(fd, hl + pl) or bytearray()
    return decode(bytes(body[:hl]), memoryview(body)[hl:])


# ------------------------------------------------------------------------------------- worker
class Unbatched:
    """N instances of a one-car class behind the batched interface."""

    batched = False

    def __init__(self, cls, config, seed, frame, dt):
        self.cls, self.args = cls, (config, seed, frame, dt)
        self.cars = []
        self.first = cls(*self.args)

    def info(self) -> dict:
        return self.first.info()

    def reset(self, season, episode, spawn):
        for car in self.cars[1:]:
            car.close()
        n = len(episode)
        self.cars = [self.first] + [self.cls(*self.args) for _ in range(n - 1)] if n else []
        out = [car.reset(season, int(e), {k: float(v[i]) for k, v in spawn.items()})
               for i, (car, e) in enumerate(zip(self.cars, episode))]
        self.last = out
        return self._stack(out)

    def step(self, kappa, live):
        for i, car in enumerate(self.cars):
            if live[i]:
                self.last[i] = car.step(float(kappa[i]))
        return self._stack(self.last)

    @staticmethod
    def _stack(out):
        frames = np.stack([np.asarray(f) for f, _ in out]) if out else np.zeros((0, 0, 0, 3), np.uint8)
        keys = set().union(*(s.keys() for _, s in out)) if out else set()
        state = {k: [s.get(k) for _, s in out] for k in keys}
        return frames, state

    def close(self):
        for car in self.cars or [self.first]:
            car.close()


class SharedFrames:
    """The frame slots synbench offered in ``reset`` {"shm": {path, slots, shape}}: a file both map; reply k
    puts its frames in slot k % slots (synbench reads them before it sends the step after next)."""

    def __init__(self, path: str, slots: int, shape: list):
        self.slots, self.shape = int(slots), tuple(int(v) for v in shape)
        size = self.slots * int(np.prod(self.shape))
        with open(path, "r+b") as f:
            self.map = mmap.mmap(f.fileno(), size) if size else None
        self.view = None if self.map is None else np.frombuffer(self.map, np.uint8).reshape(self.slots, *self.shape)

    def put(self, frames: np.ndarray, slot: int) -> bool:
        """Copy frames into slot (nothing to copy when the world rendered into it: ``out``); False (send them
        inline) when they are not uint8 of the offered shape."""
        if self.view is None or frames.dtype != np.uint8 or frames.shape != self.shape:
            return False
        if frames.ctypes.data != self.view[slot].ctypes.data:
            np.copyto(self.view[slot], frames)
        return True



def _takes_out(method) -> bool:
    """Whether a world's reset / step has an ``out`` parameter (the shared slot to render into)."""
    try:
        return "out" in inspect.signature(method).parameters
    except (TypeError, ValueError):
        return False


def reply_arrays(frames, state, n: int) -> tuple[dict, dict]:
    """(extra header, arrays) of a frame reply from a worker's (frames, state)."""
    arrays = {"frames": np.asarray(frames)}
    for k in STATE_FIELDS:
        if k not in state:
            raise ProtocolError(f"the worker's state has no {k!r} (needs {', '.join(STATE_FIELDS)})")
        arrays[k] = np.asarray(state[k], dtype="<f8").reshape(-1)
    for k in FLAGS:
        arrays[k] = np.asarray(state.get(k, np.zeros(n, bool)), dtype="?").reshape(-1)
    for k in EPISODE_FLAGS:
        if k in state:
            arrays[k] = np.asarray(state[k], dtype="?").reshape(-1)
    crash = state.get("crash")
    reasons = {} if crash is None else {str(i): str(r) for i, r in enumerate(crash) if r}
    return {"crash": reasons}, arrays


def load(spec: str):
    """The class named by ``FILE.py[:Class]`` or ``MODULE[:Class]`` (default class name World)."""
    target, _, name = spec.partition(":")
    if target.endswith(".py") or os.sep in target:
        path = Path(target).resolve()
        if not path.is_file():
            raise ProtocolError(f"no worker file {target}")
        sys.path.insert(0, str(path.parent))
        mspec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(mspec)
        sys.modules[path.stem] = module
        mspec.loader.exec_module(module)
    else:
        sys.path.insert(0, os.getcwd())
        module = importlib.import_module(target)
    name = name or "World"
    if not hasattr(module, name):
        raise ProtocolError(f"{target} has no class {name}")
    return getattr(module, name)


def serve(spec: str, fd_in: int, fd_out: int) -> int:
    """Answer messages on fd_in with replies on fd_out until close / end of input; the exit status."""
    world, n, op, shm, replies, into = None, 0, "start", None, 0, {}

    def fail(why: str) -> int:
        try:
            write_message(fd_out, {"op": "error", "message": " ".join(why.split())[:2000]})
        except OSError:
            pass
        return 1

    try:
        while True:
            msg = read_message(fd_in)
            if msg is None:                          # synbench went away: stop quietly
                break
            header, arrays = msg
            op = header["op"]
            if op == "hello":
                cls = load(spec)
                args = (header.get("config") or {}, header.get("seed"), header.get("frame"), header.get("dt"))
                world = Unbatched(cls, *args) if getattr(cls, "batched", True) is False else cls(*args)
                into = {op_: _takes_out(getattr(world, op_)) for op_ in ("reset", "step")}
                info = dict(world.info())
                write_message(fd_out, {"op": "hello", "protocol": PROTOCOL, "name": str(info.pop("name", spec)),
                                       "batched": getattr(world, "batched", True) is not False, "shm": True, **info})
                continue
            if op == "close":
                if world is not None:
                    world.close()
                write_message(fd_out, {"op": "bye"})
                break
            if world is None:
                raise ProtocolError(f"{op!r} before hello")
            t0 = time.perf_counter()
            if op == "reset":
                shm = None if header.get("shm") is None else SharedFrames(**header["shm"])
            # a world that renders into the shared slot gets the one this reply's frames go to
            slot = into.get(op) and shm is not None and shm.view is not None
            out = {"out": shm.view[replies % shm.slots]} if slot else {}
            if op == "reset":
                episode = arrays["episode"]
                n = len(episode)
                spawn = {k[len("spawn_"):]: v for k, v in arrays.items() if k.startswith("spawn_")}
                frames, state = world.reset(str(header.get("season")), episode, spawn, **out)
            elif op == "step":
                frames, state = world.step(arrays["kappa"], arrays["live"], **out)
            else:
                raise ProtocolError(f"unknown op {op!r}")
            work = time.perf_counter() - t0          # the world's own time: the protocol's cost is the rest
            extra, out = reply_arrays(frames, state, n)
            if shm is not None and shm.put(out["frames"], replies % shm.slots):
                extra["frames_slot"] = replies % shm.slots
                del out["frames"]
            replies += 1
            write_message(fd_out, {"op": "frame", "work_s": work, **extra}, out)
    except BrokenPipeError:
        return 1
    except Exception as e:  # noqa: BLE001 - every failure goes back to synbench as one line
        traceback.print_exc(file=sys.stderr)
        return fail(f"{type(e).__name__}: {e}")
    return 0


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: PYTHON worker_protocol.py FILE.py[:Class] | MODULE[:Class]", file=sys.stderr)
        return 2
    # the protocol owns the original stdin/stdout; whatever the simulator prints goes to stderr
    global OUT_FD
    fd_in, fd_out = os.dup(0), os.dup(1)
    OUT_FD = fd_out
    os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    return serve(argv[0], fd_in, fd_out)


if __name__ == "__main__":
    here = str(Path(__file__).resolve().parent)
    sys.path[:] = [p for p in sys.path if p and str(Path(p).resolve()) != here]   # no bare imports of synbench/sim/*
    sys.modules.setdefault("worker_protocol", sys.modules[__name__])
    sys.exit(main(sys.argv[1:]))
