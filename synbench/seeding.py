"""The one place that seeds every random generator and sets CPU threads, and the per-episode spawn offsets."""
from __future__ import annotations

import os
import random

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


def resolve_device(device: str) -> torch.device:
    """``auto`` -> CUDA when present, else CPU; ``cpu``/``cuda`` force it."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device.startswith("cuda") and not torch.cuda.is_available():
        from synbench.errors import UserError
        raise UserError(f"device={device} asked for, but torch sees no CUDA device; use device=auto or cpu")
    return torch.device(device)
