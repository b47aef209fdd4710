"""Helpers for the train-wing tests (no tests here): small synthetic frames datasets written with the
real writer (synbench.io.write_frames), whose images carry the curvature label, so a policy can learn."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from synbench.io import write_frames, write_parquet

SPLITS = ("train", "train", "train", "val", "test")


def make_dataset(root: Path, name: str = "sim-summer", season: str = "summer", episodes: int = 5,
                 length: int = 40, size: tuple[int, int] = (24, 32), splits=SPLITS, seed: int = 0,
                 curvature_scale: float = 0.01) -> Path:
    """Write data/<name>/frames.parquet + episodes.parquet; curvature (1/m) is a smooth random series
    and each image shows a bright column whose position encodes it (learnable from the pixels)."""
    rng = np.random.default_rng(seed)
    h, w = size
    images, cols = [], {k: [] for k in ("episode", "frame", "t", "curvature")}
    for e in range(episodes):
        phase, freq = rng.uniform(0, 2 * np.pi), rng.uniform(0.05, 0.2)
        kappa = curvature_scale * np.sin(phase + freq * np.arange(length))            # 1/m
        col = np.clip(((kappa / curvature_scale + 1) / 2 * (w - 1)).round().astype(int), 0, w - 1)
        img = rng.integers(0, 60, size=(length, h, w, 3), dtype=np.uint8)
        img[np.arange(length), :, col, :] = 255
        images.append(img)
        cols["episode"] += [e] * length
        cols["frame"] += list(range(length))
        cols["t"] += list(np.arange(length) * 0.1)
        cols["curvature"] += list(kappa)
    images = np.concatenate(images)
    n = len(images)
    columns = {**{k: np.asarray(v) for k, v in cols.items()}, "speed": np.full(n, 10.0),
               **{k: np.full(n, np.nan) for k in ("x", "y", "yaw", "lateral_offset", "heading_error")},
               "season": season}
    out = Path(root) / "data" / name
    write_frames(out / "frames.parquet", images, columns, {"camera": {}, "source": "test"})
    eps = pd.DataFrame({"episode": np.arange(episodes, dtype=np.int32),
                        "split": [splits[i % len(splits)] for i in range(episodes)],
                        "n_frames": length, "season": season, "source": "test", "road_id": np.arange(episodes),
                        "length_m": 100.0})
    write_parquet(eps, out / "episodes.parquet", {"kind": "episodes"})
    return out


def tiny_overrides(root: Path, *extra: str) -> list[str]:
    """Overrides for a fast CPU run on make_dataset data (a small head, few steps, no progress bar)."""
    return [f"root={root}", "model=ctrnn", "wiring=ncp", "size=19", "precision=fp32", "memory_format=contiguous",
            "device=cpu", "threads=1", "train.epochs=3", "train.max_steps_per_epoch=3", "train.batch_size=4",
            "train.seq_len=8", "train.val_batch=8", "train.progress=false", "train.warmup_steps=0",
            "train.head.layers=[[8,5,2],[8,3,2],[8,3,1]]", *extra]
