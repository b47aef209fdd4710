"""Validation of a Recording before ingest writes it: one UserError line naming where it is wrong.

Readers check their source files row by row (and name the CSV row); this is the last line of
defence on the assembled recording, so it names the origin, episode and frame.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from synbench.data.recording import Recording
from synbench.errors import UserError
from synbench.io import FRAME_COLUMNS

LABELS = ("t", "curvature", "speed")            # must be finite on every frame
EPISODE_COLUMNS = ("episode", "split", "n_frames", "season", "source")
SPLITS = ("train", "val", "test", "guard")   # guard: frames kept between train and val blocks, used by neither
SEASONS = ("summer", "winter", "other")


def validate_recording(rec: Recording) -> None:
    """Raise UserError for: empty recording, wrong image array, missing column, wrong length,
    NaN/inf labels, timestamps not increasing within an episode (equal = duplicate frame),
    frame numbers not 0..n-1, duplicate (episode, frame), bad season, episodes table mismatch."""
    where = rec.origin
    img = rec.images
    if not isinstance(img, np.ndarray) or img.ndim != 4 or img.shape[-1] != 3 or img.dtype != np.uint8:
        shape = getattr(img, "shape", None)
        raise UserError(f"{where}: images must be uint8 (N, H, W, 3) RGB, got {getattr(img, 'dtype', type(img))} {shape}")
    n = img.shape[0]
    if n == 0:
        raise UserError(f"{where}: empty recording (no frames)")
    if img.shape[1] == 0 or img.shape[2] == 0:
        raise UserError(f"{where}: images have zero size {img.shape[1]}x{img.shape[2]}")
    for col in FRAME_COLUMNS:
        if col not in rec.columns:
            raise UserError(f"{where}: missing column {col!r}")
        if col != "season" and np.shape(rec.columns[col]) != (n,):
            raise UserError(f"{where}: column {col!r} has shape {np.shape(rec.columns[col])}, expected ({n},)")
    for col in LABELS:
        v = np.asarray(rec.columns[col], dtype=np.float64)
        bad = ~np.isfinite(v)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise UserError(f"{where}: {_frame(rec, i)}: column {col!r} is {v[i]} (NaN or infinite)")
    season = np.broadcast_to(np.asarray(rec.columns["season"], dtype=object), (n,))
    odd = [i for i, s in enumerate(season) if str(s) not in SEASONS]
    if odd:
        raise UserError(f"{where}: {_frame(rec, odd[0])}: season {season[odd[0]]!r} is not one of {', '.join(SEASONS)}")
    _check_order(rec, n)
    _check_episodes(rec)


def _frame(rec: Recording, i: int) -> str:
    return f"episode {int(rec.columns['episode'][i])} frame {int(rec.columns['frame'][i])} (row {i})"


def _check_order(rec: Recording, n: int) -> None:
    ep = np.asarray(rec.columns["episode"], dtype=np.int64)
    fr = np.asarray(rec.columns["frame"], dtype=np.int64)
    t = np.asarray(rec.columns["t"], dtype=np.float64)
    dup = pd.DataFrame({"episode": ep, "frame": fr}).duplicated()     # vectorised: no Python tuple per frame
    if dup.any():
        i = int(np.flatnonzero(dup.to_numpy())[0])
        raise UserError(f"{rec.origin}: {_frame(rec, i)}: duplicate frame (episode, frame) already present")
    for e in np.unique(ep):
        idx = np.flatnonzero(ep == e)
        if (np.diff(idx) != 1).any():
            raise UserError(f"{rec.origin}: episode {e}: its frames are not contiguous rows")
        if not np.array_equal(fr[idx], np.arange(len(idx))):
            j = idx[int(np.flatnonzero(fr[idx] != np.arange(len(idx)))[0])]
            raise UserError(f"{rec.origin}: {_frame(rec, j)}: frame numbers of an episode must run 0..n-1")
        d = np.diff(t[idx])
        if (d <= 0).any():
            j = idx[int(np.flatnonzero(d <= 0)[0]) + 1]
            what = "duplicate frame (same timestamp as the previous frame)" if t[j] == t[j - 1] else \
                "timestamps out of order"
            raise UserError(f"{rec.origin}: {_frame(rec, j)}: {what}: t={t[j]} after {t[j - 1]}")


def _check_episodes(rec: Recording) -> None:
    eps = rec.episodes
    missing = [c for c in EPISODE_COLUMNS if c not in eps.columns]
    if missing:
        raise UserError(f"{rec.origin}: episodes table lacks column {missing[0]!r}")
    ep = np.asarray(rec.columns["episode"], dtype=np.int64)
    ids, counts = np.unique(ep, return_counts=True)
    table = dict(zip(eps["episode"].astype(int), eps["n_frames"].astype(int)))
    for e, c in zip(ids, counts):
        if table.get(int(e)) != int(c):
            raise UserError(f"{rec.origin}: episode {e}: {c} frames but the episodes table says {table.get(int(e))}")
    bad = eps[~eps["split"].isin(SPLITS)]
    if len(bad):
        raise UserError(f"{rec.origin}: episode {bad['episode'].iloc[0]}: split {bad['split'].iloc[0]!r} "
                        f"is not one of {', '.join(SPLITS)}")
