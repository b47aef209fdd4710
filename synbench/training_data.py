"""Training data: frames decoded once, sequences gathered by index arithmetic.

``load_datasets`` reads each frames.parquet once into a zero-copy uint8 (N, H, W, 3) view (no
per-epoch decoding); sequences are index windows into those arrays, so a batch is one numpy
fancy-index copy per dataset (no Python work per frame).

Training windows (``train_windows(epoch)``): per train episode a random offset o in [0, T), the
non-overlapping windows o + kT and the windows at both ends (every frame at least once per epoch, new
cut points each epoch), shuffled across episodes. The stream depends only on (seed, epoch), so a resumed run sees the same batches.
Validation (``episode_groups``): whole held-out episodes side by side, cut into consecutive chunks of
T frames whose state the caller carries across chunks; frames past an episode's end are masked.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from synbench.errors import UserError
from synbench.io import read_frames, read_parquet


@dataclass
class Part:
    """One frames dataset in memory."""
    path: Path
    images: np.ndarray   # uint8 (N, H, W, 3), read-only view of the Arrow buffer
    labels: np.ndarray   # float32 (N,), curvature x label_scale
    seasons: np.ndarray  # object (N,), season per frame


@dataclass
class Episodes:
    """Episodes of all parts: ``rows`` of part ``part`` from position ``start`` for ``length`` frames."""
    part: np.ndarray     # int (E,)
    start: np.ndarray    # int (E,) offset into ``order`` of the part
    length: np.ndarray   # int (E,)
    split: np.ndarray    # object (E,)
    season: np.ndarray   # object (E,)


class SequenceData:
    """Datasets + episode table; gathers (B, T) windows as uint8 frames and scaled labels."""

    def __init__(self, parts: list[Part], orders: list[np.ndarray], episodes: Episodes):
        self.parts, self.orders, self.episodes = parts, orders, episodes
        self.input_size = tuple(parts[0].images.shape[1:3])

    # --------------------------------------------------------------------- selection
    def select(self, split: str) -> np.ndarray:
        """Indices of the episodes of ``split``."""
        return np.flatnonzero(self.episodes.split == split)

    def n_frames(self, eps: np.ndarray) -> int:
        return int(self.episodes.length[eps].sum())

    # --------------------------------------------------------------------- training windows
    def train_windows(self, eps: np.ndarray, seq_len: int, seed: int, epoch: int) -> np.ndarray:
        """int (W, 2) rows (episode index, first position) for ``epoch``, shuffled; deterministic in (seed, epoch).

        Per episode of length L >= T: the non-overlapping windows o + kT from a random offset o in
        [0, T), plus [0, T) when o > 0 and [L - T, L) when they stop short of the end, so every
        frame is used at least once per epoch and an episode's first frames (a recovery snippet's
        largest offsets) as often as its last."""
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(epoch), 0x7A1]))
        length = self.episodes.length[eps]
        ok = length >= seq_len
        eps, length = eps[ok], length[ok]
        offset = rng.integers(0, np.minimum(seq_len, length - seq_len + 1))
        count = (length - offset) // seq_len
        ep = np.repeat(eps, count)
        k = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        first = np.repeat(offset, count) + k * seq_len
        head = offset > 0
        tail = offset + count * seq_len < length
        ep = np.concatenate([ep, eps[head], eps[tail]])
        first = np.concatenate([first, np.zeros(int(head.sum()), first.dtype), (length - seq_len)[tail]])
        return np.stack([ep, first], axis=1)[rng.permutation(len(ep))]

    def gather(self, ep: np.ndarray, first: np.ndarray, seq_len: int, valid: np.ndarray | None = None):
        """Frames uint8 (B, T, H, W, 3) and labels float32 (B, T) of windows starting at ``first``
        within episodes ``ep``. Positions past an episode's end (``valid`` False) repeat its last frame."""
        b = len(ep)
        h, w = self.input_size
        frames = np.empty((b, seq_len, h, w, 3), np.uint8)
        labels = np.empty((b, seq_len), np.float32)
        pos = first[:, None] + np.arange(seq_len)[None, :]                        # (B, T)
        pos = np.minimum(pos, self.episodes.length[ep][:, None] - 1) + self.episodes.start[ep][:, None]
        part = self.episodes.part[ep]
        for p in np.unique(part):                  # one fancy-index copy per dataset, not per frame
            sel = np.flatnonzero(part == p)
            rows = self.orders[p][pos[sel]]
            frames[sel] = self.parts[p].images[rows]
            labels[sel] = self.parts[p].labels[rows]
        return frames, labels

    def labels_of(self, eps: np.ndarray) -> np.ndarray:
        """float32 (n,) every scaled label of episodes ``eps`` (no frames are copied)."""
        out = [self.parts[p].labels[self.orders[p][s:s + n]]
               for p, s, n in zip(self.episodes.part[eps], self.episodes.start[eps], self.episodes.length[eps])]
        return np.concatenate(out) if out else np.zeros(0, np.float32)

    def episode_groups(self, eps: np.ndarray, group: int):
        """Yield arrays of at most ``group`` episode indices (validated side by side)."""
        for i in range(0, len(eps), group):
            yield eps[i:i + group]


def to_float_frames(frames: np.ndarray, device: torch.device) -> torch.Tensor:
    """uint8 (B, T, H, W, 3) -> float (B, T, 3, H, W) in [0, 1]. The permuted view of NHWC memory is
    already channels_last for the head, so no layout copy is made here."""
    t = torch.from_numpy(frames).to(device, non_blocking=True)
    return t.permute(0, 1, 4, 2, 3).float().div_(255.0)


# ------------------------------------------------------------------------- loading
def load_datasets(dirs: list[Path], label_scale: float, train_only: list[bool] | None = None) -> SequenceData:
    """Read data/<name>/frames.parquet + episodes.parquet for each dir. ``train_only[i]`` marks an
    augmented dataset: its episodes count as training data whatever their split says."""
    parts, orders, tables = [], [], []
    for i, d in enumerate(dirs):
        fpath, epath = Path(d) / "frames.parquet", Path(d) / "episodes.parquet"
        if not fpath.exists():
            raise UserError(f"{fpath}: no such file (run `synbench ingest` first)")
        images, df, _ = read_frames(fpath)
        if images is None or len(images) == 0:
            raise UserError(f"{fpath}: no frames")
        if parts and images.shape[1:] != parts[0].images.shape[1:]:
            raise UserError(f"{fpath}: frames are {images.shape[1]}x{images.shape[2]} but "
                            f"{parts[0].path} has {parts[0].images.shape[1]}x{parts[0].images.shape[2]}")
        kappa = df["curvature"].to_numpy(np.float64)
        bad = np.flatnonzero(~np.isfinite(kappa))
        if len(bad):
            raise UserError(f"{fpath}: row {bad[0]}: column 'curvature' is {kappa[bad[0]]}")
        order, ep_table = _episode_order(fpath, df)
        splits = _splits(epath, ep_table["episode"].to_numpy(), fpath, all_train=bool(train_only and train_only[i]))
        ep_table["split"] = splits
        ep_table["part"] = i
        parts.append(Part(fpath, images, (kappa * label_scale).astype(np.float32), df["season"].to_numpy(object)))
        orders.append(order)
        tables.append(ep_table)
    t = pd.concat(tables, ignore_index=True)
    episodes = Episodes(t["part"].to_numpy(int), t["start"].to_numpy(int), t["length"].to_numpy(int),
                        t["split"].to_numpy(object), t["season"].to_numpy(object))
    return SequenceData(parts, orders, episodes)


def _episode_order(fpath: Path, df: pd.DataFrame) -> tuple[np.ndarray, pd.DataFrame]:
    """Rows sorted by (episode, frame) and one row per episode (episode, start, length, season).
    Frame numbers must run 0..n-1 within each episode (a gap would splice unrelated frames)."""
    order = np.lexsort((df["frame"].to_numpy(), df["episode"].to_numpy()))
    ep = df["episode"].to_numpy()[order]
    fr = df["frame"].to_numpy()[order]
    starts = np.flatnonzero(np.r_[True, ep[1:] != ep[:-1]])
    lengths = np.diff(np.r_[starts, len(ep)])
    expected = np.arange(len(ep)) - np.repeat(starts, lengths)
    bad = np.flatnonzero(fr != expected)
    if len(bad):
        r = int(order[bad[0]])
        raise UserError(f"{fpath}: row {r}: episode {ep[bad[0]]} frame {fr[bad[0]]} breaks the sequence "
                        f"0..n-1 (expected frame {expected[bad[0]]})")
    season = df["season"].to_numpy(object)[order][starts]
    return order, pd.DataFrame({"episode": ep[starts], "start": starts, "length": lengths, "season": season})


def _splits(epath: Path, episodes: np.ndarray, fpath: Path, all_train: bool) -> np.ndarray:
    """The split of each episode from episodes.parquet (all 'train' for augmented data)."""
    if all_train:
        if not epath.exists():
            return np.full(len(episodes), "train", dtype=object)
        t = read_parquet(epath).set_index("episode")
        split = t["split"] if "split" in t.columns else pd.Series("train", index=t.index)
        kind = t["kind"] if "kind" in t.columns else pd.Series("", index=t.index)
        # derivatives of held-out episodes never reach training or validation, and the recorded
        # originals an augment run keeps are already read from the base dataset (no double counting)
        return np.array(["train" if split.get(e, "train") == "train" and kind.get(e, "") != "recorded"
                         else "excluded" for e in episodes], dtype=object)
    if not epath.exists():
        raise UserError(f"{epath}: no such file (ingest writes it beside {fpath.name})")
    t = read_parquet(epath)
    for col in ("episode", "split"):
        if col not in t.columns:
            raise UserError(f"{epath}: lacks column {col!r}")
    m = t.set_index("episode")["split"]
    missing = [int(e) for e in episodes if e not in m.index]
    if missing:
        raise UserError(f"{epath}: episode {missing[0]} of {fpath.name} is not listed")
    return m.loc[episodes].to_numpy(object)
