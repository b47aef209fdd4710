"""The one place that seeds every random generator and sets the process's CPU threads and heap, and the per-episode
spawn offsets."""
from __future__ import annotations

import contextlib
import functools
import os
import random
import sys

import numpy as np
import torch


def seed_everything(seed: int) -> np.random.Generator:
    """Seed python, numpy and torch from ``seed``; returns a numpy Generator for local use."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


#: salts of the two spawn-offset streams: closed-loop episodes (sim.worlds, replay, vista) and the
#: recorded episodes of source=sim (data.sources.sim), so the two never share spawns
SPAWN_CLOSED_LOOP, SPAWN_RECORDING = 0x5BA4, 0x59A


def spawn_offsets(seed: int, episodes, lateral_m: float, yaw_rad: float,
                  salt: int = SPAWN_CLOSED_LOOP) -> tuple[np.ndarray, np.ndarray]:
    """Per-episode spawn offsets (lateral m (E,), yaw rad (E,)), uniform in +-(lateral_m, yaw_rad).

    episodes: a count E (episodes 0..E-1) or (E,) episode ids. Episode e draws from
    SeedSequence([seed, e, salt]) only, so its spawn is the same in every noise group, batch and season.
    """
    ids = range(episodes) if isinstance(episodes, (int, np.integer)) else episodes
    u = np.array([np.random.default_rng(np.random.SeedSequence([int(seed), int(e), int(salt)])).uniform(-1, 1, 2)
                  for e in ids]).reshape(-1, 2)
    return u[:, 0] * lateral_m, u[:, 1] * yaw_rad


def set_threads(threads: int) -> None:
    """Use ``threads`` CPU threads in torch and OpenCV (0 = leave the library defaults)."""
    if threads and threads > 0:
        torch.set_num_threads(int(threads))
        os.environ.setdefault("OMP_NUM_THREADS", str(threads))
        try:
            import cv2
            cv2.setNumThreads(int(threads))
        except ImportError:  # pragma: no cover
            pass
        try:  # the roadsim renderer's prange loops would otherwise use every core
            import numba
            numba.set_num_threads(min(int(threads), numba.config.NUMBA_NUM_THREADS))
        except ImportError:
            pass


#: glibc's mallopt parameters (malloc.h) and their defaults
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD, M_MMAP_MAX = -1, -3, -4
#: what keep_heap(False) sets: glibc's mmap count limit, and its mmap and trim thresholds where its dynamic rule takes
#: them in a process that has freed big blocks (the mmap threshold rises to each freed mmap'd block's size, up to 32 MiB
#: on 64 bits, the trim threshold to twice it); any mallopt call turns that rule off for good
GLIBC_MMAP_MAX, GLIBC_MMAP_THRESHOLD, GLIBC_TRIM_THRESHOLD = 65536, 32 * 2 ** 20, 64 * 2 ** 20


@functools.lru_cache(maxsize=None)
def glibc():
    """This process's C library through ctypes where it is glibc (it has gnu_get_libc_version), else None."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes
    try:
        libc = ctypes.CDLL(None)
    except OSError:  # pragma: no cover
        return None
    return libc if hasattr(libc, "gnu_get_libc_version") and hasattr(libc, "mallopt") else None


def keep_heap(keep: bool = True) -> bool:
    """Keep freed memory in this process's heap (glibc's mallopt: no mmap for big blocks, no trimming of the heap).

    A block over glibc's mmap threshold (at most 32 MiB) is otherwise mapped afresh at every allocation and unmapped
    at its free, and the kernel zeroes each of its pages on first touch: a train step's activations (conv1's output
    alone is 96 MiB for 16 x 16 frames of 78 x 200) then cost ~80 000 page faults a step, about a tenth of the step
    (docs/design.md §7). Kept, the next step reuses the same pages; the process's resident size stays at its peak,
    which is higher (memalign'd blocks fragment the heap: 1.0 GiB against 0.74 GiB for a 78 x 200 training, steady
    over its steps). ``keep=False`` undoes it where this process had set it, to glibc's limits as its dynamic rule
    leaves them in a process that has freed big blocks (GLIBC_MMAP_THRESHOLD; the rule itself stays off). The
    numbers computed are the same either way (PyTorch aligns every block to 64 bytes). Returns whether the heap is
    kept now (False off glibc: macOS, musl)."""
    global _KEPT
    libc = glibc()
    if libc is None or keep == _KEPT:
        return _KEPT                      # never set off glibc
    if keep:
        ok = libc.mallopt(M_MMAP_MAX, 0) and libc.mallopt(M_TRIM_THRESHOLD, -1)     # -1: never trim
    else:
        ok = (libc.mallopt(M_MMAP_MAX, GLIBC_MMAP_MAX) and libc.mallopt(M_MMAP_THRESHOLD, GLIBC_MMAP_THRESHOLD)
              and libc.mallopt(M_TRIM_THRESHOLD, GLIBC_TRIM_THRESHOLD))
    if ok:
        _KEPT = bool(keep)
    return _KEPT


_KEPT = False   # whether keep_heap(True) holds in this process


@contextlib.contextmanager
def kept_heap(keep: bool = True):
    """:func:`keep_heap` (``keep``) for the with-block, then this process's setting before it."""
    before = _KEPT
    keep_heap(keep)
    try:
        yield
    finally:
        keep_heap(before)


def resolve_device(device: str) -> torch.device:
    """``auto`` -> CUDA when present, else CPU; ``cpu``/``cuda`` force it."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device.startswith("cuda") and not torch.cuda.is_available():
        from synbench.errors import UserError
        raise UserError(f"device={device} asked for, but torch sees no CUDA device; use device=auto or cpu")
    return torch.device(device)
