"""The one place that seeds every random generator and sets CPU threads."""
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
