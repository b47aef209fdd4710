"""SSIM between clean and noisy saliency maps of the same frame (docs/science.md §5), its summaries, and the
reader of the saliency stage's artifacts (runs/<run>/saliency/saliency.parquet + maps.npz)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from skimage.metrics import structural_similarity

from synbench.errors import UserError
from synbench.io import read_meta, read_parquet

#: columns of saliency.parquet that every reader relies on (the stage adds provenance columns)
INDEX_COLUMNS = ("season", "noise", "frame", "map_file", "map_index")

#: the docs/science.md §5 settings (Wang et al. 2004: Gaussian window sigma 1.5, population covariances)
SSIM_SETTINGS = {"data_range": 1.0, "gaussian_weights": True, "sigma": 1.5, "use_sample_covariance": False}
#: side of the Gaussian window skimage uses for sigma 1.5 (truncate 3.5): maps must be at least this big
MIN_SIDE = 2 * int(3.5 * SSIM_SETTINGS["sigma"] + 0.5) + 1


def map_ssim(clean: np.ndarray, noisy: np.ndarray) -> float:
    """Mean SSIM of two saliency maps (H, W) with values in [0, 1]; 1 means identical."""
    clean, noisy = np.asarray(clean, dtype=np.float64), np.asarray(noisy, dtype=np.float64)
    if clean.shape != noisy.shape or clean.ndim != 2:
        raise ValueError(f"SSIM needs two maps of the same (H, W) shape, got {clean.shape} and {noisy.shape}")
    if min(clean.shape) < MIN_SIDE:
        raise UserError(f"saliency maps of {clean.shape} are smaller than the {MIN_SIDE}x{MIN_SIDE} SSIM window")
    return float(structural_similarity(clean, noisy, **SSIM_SETTINGS))


def minmax_np(raw: np.ndarray) -> np.ndarray:
    """One map (H, W) min-max scaled to [0, 1] (float64); a constant map becomes zeros (as visualbackprop)."""
    raw = np.asarray(raw, dtype=np.float64)
    span = raw.max() - raw.min()
    return (raw - raw.min()) / span if span > 0 else np.zeros_like(raw)


def ssim_table(maps: np.ndarray, index: pd.DataFrame, raw: np.ndarray | None = None) -> pd.DataFrame:
    """SSIM of every noisy map against its clean twin (same season and frame, noise == 0).

    maps: float (K, H, W); index: one row per map with ``season``, ``noise``, ``frame``, ``map_index``.
    Returns one row per noisy map: season, noise, frame, ssim (of ``maps``; sorted). With ``raw``
    (K, H, W), the unscaled masks, also ssim_noabs and ssim_abs: SSIM of min-max(raw) (lineage code)
    and of min-max(|raw|) (paper text), whichever ``saliency.abs`` the maps were made with.
    A noisy map without a clean twin is a UserError naming it.
    """
    clean = index[index["noise"] == 0].set_index(["season", "frame"])["map_index"]
    if clean.index.has_duplicates:
        raise UserError("saliency.parquet: more than one clean map for a (season, frame)")
    rows = []
    for r in index[index["noise"] > 0].itertuples(index=False):
        key = (r.season, r.frame)
        if key not in clean.index:
            raise UserError(f"saliency.parquet: no clean (noise 0) map for season {r.season!r} frame {r.frame}")
        a, b = int(clean.loc[key]), int(r.map_index)
        row = (r.season, float(r.noise), int(r.frame), map_ssim(maps[a], maps[b]))
        if raw is not None:
            row += (map_ssim(minmax_np(raw[a]), minmax_np(raw[b])),
                    map_ssim(minmax_np(np.abs(raw[a])), minmax_np(np.abs(raw[b]))))
        rows.append(row)
    cols = ["season", "noise", "frame", "ssim"] + (["ssim_noabs", "ssim_abs"] if raw is not None else [])
    out = pd.DataFrame(rows, columns=cols)
    return out.sort_values(["season", "noise", "frame"], kind="stable").reset_index(drop=True)


def summarize(table: pd.DataFrame) -> pd.DataFrame:
    """Per season and noise level: n frames, mean SSIM, its standard deviation over frames (ddof 1)
    and the standard error of the mean; also the 2.5 / 97.5 % quantiles of the per-frame SSIM."""
    g = table.groupby(["season", "noise"], sort=True)["ssim"]
    out = g.agg(n="count", ssim_mean="mean", ssim_std="std",
                ssim_q025=lambda s: s.quantile(0.025), ssim_q975=lambda s: s.quantile(0.975)).reset_index()
    out["ssim_std"] = out["ssim_std"].fillna(0.0)           # one frame: no spread to report
    out["ssim_sem"] = out["ssim_std"] / np.sqrt(out["n"])
    return out


# ---------------------------------------------------------------------- artifacts
@dataclass
class SaliencyRun:
    """One run's saliency artifacts: ``maps`` float32 (K, H, W) in [0, 1], ``inputs`` uint8 (K, H, W, 3)
    (each map's input frame as the network saw it, noise included), ``index`` one row per map
    (INDEX_COLUMNS, ``map_index`` = row of ``maps``), ``label`` e.g. "LTC NCP-19", ``meta`` the
    saliency.parquet metadata, ``raw`` float32 (K, H, W) the unscaled masks (None in folders written
    before they were saved)."""
    label: str
    index: pd.DataFrame
    maps: np.ndarray
    inputs: np.ndarray
    meta: dict = field(default_factory=dict)
    path: Path | None = None
    raw: np.ndarray | None = None


def load_saliency(run_dir: str | Path) -> SaliencyRun:
    """Read runs/<run>/saliency/ (saliency.parquet + the npz it names); UserError if absent or broken."""
    folder = Path(run_dir) / "saliency"
    table = folder / "saliency.parquet"
    if not table.exists():
        raise UserError(f"{table}: no such file (run `synbench saliency` for this run first)")
    index, meta = read_parquet(table), read_meta(table)
    missing = [c for c in INDEX_COLUMNS if c not in index.columns]
    if missing:
        raise UserError(f"{table}: lacks column(s) {', '.join(missing)}")
    files = index["map_file"].unique()
    if len(files) != 1:
        raise UserError(f"{table}: column 'map_file' names {len(files)} files; expected one")
    npz = folder / str(files[0])
    try:
        with np.load(npz, allow_pickle=False) as z:  # arrays only, never pickled objects
            maps, inputs = z["maps"], z["inputs"]
            raw = z["raw"] if "raw" in z.files else None
    except (OSError, KeyError, ValueError) as e:
        raise UserError(f"{npz}: not a readable saliency npz with 'maps' and 'inputs' ({e})") from None
    bad = index.index[(index["map_index"] < 0) | (index["map_index"] >= len(maps))]
    if len(bad):
        raise UserError(f"{table}: row {int(bad[0])}: column 'map_index' outside the {len(maps)} maps of {npz.name}")
    label = str(meta.get("label") or Path(run_dir).name)
    return SaliencyRun(label, index, maps, inputs, meta, Path(run_dir), raw)
