"""Figures of the saliency wing: the paper's saliency grid (input frame and each model's map overlaid,
summer row above winter row) and its SSIM bars (clean vs noisy attention, per model and level).

Both take run folders (runs/<run>/) or already loaded :class:`SaliencyRun` objects, so the report can
call them with five runs and the saliency stage with its own, not yet renamed, artifacts.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from synbench.errors import UserError  # noqa: E402
from synbench.io import atomic_path, read_meta, read_parquet  # noqa: E402
from synbench.metrics.saliency import SaliencyRun, load_saliency, summarize  # noqa: E402

CMAP = "inferno"       # dark = ignored, bright yellow = where the network looks
SEASON_ORDER = ("summer", "winter")


def overlay(frame: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """frame uint8 (H, W, 3), mask (H, W) in [0, 1] -> float RGB (H, W, 3) in [0, 1].

    The frame is dimmed to grey so the colours belong to the mask alone; the mask's colour is blended
    in with an opacity that grows with the mask, so salient pixels glow and the rest shows the road.
    """
    grey = frame.astype(np.float64).mean(axis=-1, keepdims=True) / 255.0
    heat = plt.get_cmap(CMAP)(np.clip(mask, 0, 1))[..., :3]
    alpha = (0.25 + 0.75 * np.clip(mask, 0, 1))[..., None]
    return (1 - alpha) * 0.8 * grey + alpha * heat


def _runs(run_dirs: Sequence[Path | SaliencyRun]) -> list[SaliencyRun]:
    runs = [r if isinstance(r, SaliencyRun) else load_saliency(r) for r in run_dirs]
    if not runs:
        raise UserError("saliency grid: no runs given")
    return runs


def _pick(run: SaliencyRun, season: str, noise: float, frame: int) -> int | None:
    ix = run.index
    hit = ix[(ix["season"] == season) & np.isclose(ix["noise"], noise) & (ix["frame"] == frame)]
    return None if hit.empty else int(hit["map_index"].iloc[0])


def saliency_grid(run_dirs: list[Path], out_png: Path, noise: float = 0.0, frames: Sequence[int] = (0,)) -> Path:
    """Write the saliency figure: one row per season (summer above winter) and sample frame, the first
    column the input frame as the networks saw it (noise included), then one column per run with its
    VisualBackprop mask overlaid. Runs without that season/frame/noise get an empty cell."""
    runs = _runs(run_dirs)
    seasons = [s for s in SEASON_ORDER if any((r.index["season"] == s).any() for r in runs)]
    seasons += sorted({s for r in runs for s in r.index["season"].unique()} - set(seasons))
    cells = [(s, f) for s in seasons for f in frames if any(_pick(r, s, noise, f) is not None for r in runs)]
    if not cells:
        raise UserError(f"saliency grid: no maps at noise {noise:g} for frames {list(frames)} in any run")
    h, w = runs[0].maps.shape[1:]
    cols = 1 + len(runs)
    cw = 2.6                                   # inches per column
    fig, axes = plt.subplots(len(cells), cols, squeeze=False, figsize=(cw * cols + 0.9, cw * h / w * len(cells) + 1.0))
    for row, (season, f) in enumerate(cells):
        first = next(r for r in runs if _pick(r, season, noise, f) is not None)
        axes[row, 0].imshow(first.inputs[_pick(first, season, noise, f)])
        axes[row, 0].set_ylabel(f"{season}\nframe {f}", fontsize=9)
        for col, run in enumerate(runs, start=1):
            i = _pick(run, season, noise, f)
            if i is not None:
                axes[row, col].imshow(overlay(run.inputs[i], run.maps[i]))
    for col, title in enumerate(["input" + (f" (noise {noise:g})" if noise else "")] + [r.label for r in runs]):
        axes[0, col].set_title(title, fontsize=9)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    variant = runs[0].meta.get("variant", "?")
    fig.suptitle(f"VisualBackprop ({variant}): where each network looks (bright = salient)", fontsize=10)
    sm = plt.cm.ScalarMappable(cmap=CMAP, norm=plt.Normalize(0, 1))
    fig.colorbar(sm, ax=axes, fraction=0.02, pad=0.01).set_label("saliency (min-max per map)", fontsize=8)
    return _save(fig, out_png)


def _ssim_tables(run_dirs: Sequence[Path | tuple[str, pd.DataFrame]]) -> list[tuple[str, pd.DataFrame]]:
    out = []
    for r in run_dirs:
        if isinstance(r, tuple):
            out.append(r)
            continue
        path = Path(r) / "saliency" / "ssim.parquet"
        table = read_parquet(path)          # UserError naming the file if absent
        out.append((str(read_meta(path).get("label") or Path(r).name), table))
    return out


def ssim_bars(run_dirs: list[Path], out_png: Path) -> Path:
    """Write the SSIM figure: one panel per season (summer left of winter), one group of bars per noise
    level, one bar per run: mean SSIM over the sample frames, whiskers +-1 std over frames.
    ``run_dirs`` may also hold (label, ssim table) pairs."""
    tables = _ssim_tables(run_dirs)
    if not tables:
        raise UserError("ssim bars: no runs given")
    sums = [(label, summarize(t)) for label, t in tables]
    seasons = [s for s in SEASON_ORDER if any((s == x["season"]).any() for _, x in sums)]
    levels = sorted({float(v) for _, x in sums for v in x["noise"]})
    if not seasons or not levels:
        raise UserError("ssim bars: the ssim tables hold no noisy maps")
    fig, axes = plt.subplots(1, len(seasons), squeeze=False, sharey=True, figsize=(1.2 + 2.2 * len(levels) * len(seasons)
                                                                                  + 0.25 * len(sums) * len(levels), 3.6))
    width = 0.8 / len(sums)
    colors = plt.get_cmap("tab10").colors
    for ax, season in zip(axes[0], seasons):
        for k, (label, s) in enumerate(sums):
            s = s[s["season"] == season].set_index("noise")
            x = np.arange(len(levels)) + (k - (len(sums) - 1) / 2) * width
            mean = [s["ssim_mean"].get(v, np.nan) for v in levels]
            std = [s["ssim_std"].get(v, np.nan) for v in levels]
            ax.bar(x, mean, width * 0.95, yerr=std, capsize=2, color=colors[k % 10], label=label)
        ax.set_xticks(np.arange(len(levels)), [f"noise {v:g}" for v in levels])
        ax.set_title(season, fontsize=10)
        ax.set_ylim(0, 1.05)
        ax.grid(axis="y", alpha=0.3)
    axes[0, 0].set_ylabel("SSIM, clean vs noisy map\n(1 = attention unchanged)")
    n = int(max(x["n"].max() for _, x in sums))
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="lower center", ncol=min(len(labels), 5), frameon=False)
    fig.suptitle(f"Saliency stability under camera noise (mean +- std over up to {n} frames)", fontsize=10)
    fig.tight_layout(rect=(0, 0.06 + 0.05 * ((len(labels) - 1) // 5), 1, 1))
    return _save(fig, out_png)


def _save(fig, path) -> Path:
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=130, format="png", bbox_inches="tight")
    finally:
        plt.close(fig)
    return path
