"""A recording in memory: what every reader returns and ingest writes as frames.parquet."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd


@dataclass
class Recording:
    """images: uint8 (N, H, W, 3) RGB; columns: synbench.io.FRAME_COLUMNS -> arrays of length N;
    episodes: one row per episode (episode, split, n_frames, season, source, ...);
    meta: camera intrinsics ({fx, fy, cx, cy, height_m, pitch_rad} at the stored resolution), source info."""

    images: np.ndarray
    columns: dict[str, Any]
    episodes: pd.DataFrame
    meta: dict[str, Any] = field(default_factory=dict)
    origin: str = "<memory>"   # file or folder the data came from (for error messages)
