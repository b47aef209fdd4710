"""The report's own figures (training curves, crash likelihood of all networks beside the paper's)
and the gathering of the other stages' figures into results/figures/."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from synbench import console
from synbench.errors import UserError
from synbench.io import atomic_path
from synbench.networks import label
from synbench.perception.saliency_plot import saliency_grid, ssim_bars
from synbench.report.collect import RunData


def _plt():
    import matplotlib
    matplotlib.use("Agg")  # no display: files only
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png", bbox_inches="tight")
    _plt().close(fig)
    return path


def training_curves(data: dict[str, list[RunData]], path: Path) -> Path | None:
    """Validation (solid) and training (dashed) MSE per epoch, one colour per network, every seed."""
    runs = [r for rs in data.values() for r in rs if r.history is not None and len(r.history)]
    if not runs:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    colours = dict(zip(data, plt.rcParams["axes.prop_cycle"].by_key()["color"] * 4))
    seen = set()
    for r in runs:
        h = r.history
        c = colours[r.net]
        ax.plot(h["epoch"], h["val_loss"], "-", color=c, label=None if r.net in seen else label(r.net))
        if "train_loss" in h:
            ax.plot(h["epoch"], h["train_loss"], "--", color=c, alpha=0.6)
        seen.add(r.net)
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (scaled curvature, (1/km)²)")
    ax.set_yscale("log")
    ax.set_title("training (dashed) and validation (solid) loss")
    ax.legend(fontsize=8)
    return _save(fig, path)


def crash_figure(t3: pd.DataFrame, path: Path) -> Path | None:
    """Grouped bars of crash likelihood per condition with 95 % Wilson intervals; paper values as x."""
    if t3.empty or "episodes" not in t3:
        return None
    t3 = t3[t3["episodes"] > 0]
    if t3.empty:
        return None
    plt = _plt()
    conds = list(dict.fromkeys(zip(t3["season"], t3["noise"])))
    nets = list(dict.fromkeys(t3["network"]))
    fig, ax = plt.subplots(figsize=(max(6, 1.4 * len(conds)) + 2.5, 4))
    width = 0.8 / len(nets)
    for j, net in enumerate(nets):
        sub = t3[t3.network == net].set_index(["season", "noise"])
        xs = np.arange(len(conds)) + (j - (len(nets) - 1) / 2) * width
        rate = np.array([sub.loc[c, "rate"] if c in sub.index else np.nan for c in conds])
        lo = np.array([sub.loc[c, "wilson_lo"] if c in sub.index else np.nan for c in conds])
        hi = np.array([sub.loc[c, "wilson_hi"] if c in sub.index else np.nan for c in conds])
        bars = ax.bar(xs, rate, width, label=label(net))
        ax.errorbar(xs, rate, yerr=[np.clip(rate - lo, 0, None), np.clip(hi - rate, 0, None)], fmt="none", ecolor="k", lw=0.8, capsize=2)
        pap = np.array([sub.loc[c, "paper_rate"] if c in sub.index else np.nan for c in conds])
        ax.plot(xs, pap, "x", color=bars.patches[0].get_facecolor(), mec="k", ms=6)
    ax.set_xticks(np.arange(len(conds)), [f"{s}\nnoise {n:g}" for s, n in conds])
    ax.set_ylabel("crash likelihood")
    ax.set_ylim(0, 1)
    ax.set_title("crash likelihood, 95 % Wilson intervals (x: the paper's value)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))   # outside: bars reach 1
    return _save(fig, path)


def prediction_figure(data: dict[str, list[RunData]], path: Path, bins: int = 15) -> Path | None:
    """One panel per network: predicted against true curvature (1/km) on the held-out frames of every
    seed (evaluate's predictions.parquet), as the mean and 5-95 % band of the prediction per bin of
    the true curvature, with the identity line. Labels are curvature x label_scale (1/km by default)."""
    nets = {n: [r.predictions for r in rs if r.predictions is not None and len(r.predictions)] for n, rs in data.items()}
    nets = {n: pd.concat(v, ignore_index=True) for n, v in nets.items() if v}
    if not nets:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(nets), figsize=(2.7 * len(nets), 2.9), squeeze=False, sharey=True)
    allx = np.concatenate([d["label"].to_numpy() for d in nets.values()])
    edges = np.linspace(np.quantile(allx, 0.002), np.quantile(allx, 0.998), bins + 1)
    mid = 0.5 * (edges[1:] + edges[:-1])
    for ax, (net, d) in zip(axes[0], nets.items()):
        x, y = d["label"].to_numpy(), d["pred"].to_numpy()
        k = np.clip(np.digitize(x, edges) - 1, 0, bins - 1)
        stats = np.array([[np.mean(y[k == i]), *np.quantile(y[k == i], [0.05, 0.95])] if np.any(k == i)
                          else [np.nan] * 3 for i in range(bins)])
        ax.fill_between(mid, stats[:, 1], stats[:, 2], alpha=0.25, lw=0)
        ax.plot(mid, stats[:, 0], "o-", ms=3)
        ax.plot(edges[[0, -1]], edges[[0, -1]], "k--", lw=0.8)
        ax.set_title(label(net), fontsize=8)
        ax.set_xlabel("true curvature (1/km)", fontsize=7)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("predicted curvature (1/km)", fontsize=7)
    fig.suptitle("held-out frames: mean and 5-95 % of the prediction per bin of true curvature (dashed: identity)", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def copy_figure(src: Path, dst: Path) -> Path | None:
    """Copy another stage's PNG into results/figures/ (atomically); None if it does not exist."""
    if not Path(src).is_file():
        return None
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)
    return dst


def stage_figures(data: dict[str, list[RunData]], fig_dir: Path) -> list[tuple[Path, str]]:
    """Figures of the other stages, as (path under fig_dir, caption): simulate's activity figure per
    network (first seed), saliency grid and SSIM bars across networks (synbench.perception.saliency_plot)."""
    out: list[tuple[Path, str]] = []
    for net, runs in data.items():
        for r in runs[:1]:
            p = copy_figure(r.dir / "simulate" / "activity.png", fig_dir / f"activity-{net}.png")
            if p:
                out.append((p, f"{label(net)}: one neuron's activity along a clean trajectory (simulate)"))
    run_dirs = [rs[0].dir for rs in data.values() if rs and (rs[0].dir / "saliency" / "saliency.parquet").is_file()]
    if run_dirs:
        for f, name, cap in ((saliency_grid, "saliency.png", "VisualBackprop saliency, summer above winter"),
                             (ssim_bars, "ssim.png", "SSIM of clean vs noisy saliency")):
            try:
                f(run_dirs, fig_dir / name)
            except UserError as e:  # a broken saliency artifact costs the figure, not the report
                console.err.print(f"[yellow]warning[/] {name}: {e}")
                continue
            if (fig_dir / name).exists():
                out.append((fig_dir / name, cap))
    return out
