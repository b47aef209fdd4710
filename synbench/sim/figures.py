"""Closed-loop figures from the simulate artifacts (the report stage reuses them).

- :func:`activity_figure`: the paper's neural-activity figure — the bird's-eye trajectory of one
  episode coloured by one neuron's state, beside the road curvature along it.
- :func:`crash_bars`: crash likelihood per condition (season x noise) with 95 % Wilson intervals.
Both take the DataFrames of steps.parquet / conditions.parquet and write a PNG atomically.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from synbench.errors import UserError
from synbench.io import atomic_path
from synbench.metrics.activity import neuron_correlations


def pick_neuron(episode_steps: pd.DataFrame) -> int:
    """Index of the neuron whose state is most |correlated| with the road curvature in this episode
    (constant neurons count as 0; ties and an undefined road go to the lowest index)."""
    cols = neuron_columns(episode_steps)
    if not cols:
        raise UserError("steps: no neuron state columns x_0 .. x_{N-1}")
    r = neuron_correlations(episode_steps[cols].to_numpy(), episode_steps["kappa_road"].to_numpy())
    return int(np.argmax(np.nan_to_num(r, nan=-1.0)))


def neuron_columns(steps: pd.DataFrame) -> list[str]:
    return sorted((c for c in steps.columns if c.startswith("x_") and c[2:].isdigit()), key=lambda c: int(c[2:]))


def activity_figure(steps: pd.DataFrame, path: str | Path, season: str, episode: int = 0, noise: float = 0.0,
                    neuron: int | None = None, title: str = "") -> Path:
    """Trajectory (x, y in m) coloured by neuron ``neuron``'s state, and kappa_road (1/m) with the
    neuron's state over time, for one (season, noise, episode) of ``steps``. Returns the PNG path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = steps[(steps["season"] == season) & (np.isclose(steps["noise"], noise)) & (steps["episode"] == episode)]
    if d.empty:
        raise UserError(f"steps: no rows for season={season} noise={noise} episode={episode}")
    d = d.sort_values("t")
    neuron = pick_neuron(d) if neuron is None else int(neuron)
    col = f"x_{neuron}"
    if col not in d:
        raise UserError(f"steps: no neuron {neuron} (columns x_0 .. x_{len(neuron_columns(d)) - 1})")
    act = d[col].to_numpy()
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4.2), gridspec_kw={"width_ratios": [1.1, 1]})
    sc = ax0.scatter(d["x"], d["y"], c=act, cmap="coolwarm", s=6)
    ax0.plot(d["x"].iloc[:1], d["y"].iloc[:1], "k^", ms=8, label="start")
    ax0.set_aspect("equal", adjustable="datalim")
    ax0.set_xlabel("x (m)")
    ax0.set_ylabel("y (m)")
    ax0.legend(loc="best", fontsize=8)
    fig.colorbar(sc, ax=ax0, label=f"neuron {neuron} state")
    ax1.plot(d["t"], d["kappa_road"], "k-", label="road curvature (1/m)")
    ax1.set_xlabel("t (s)")
    ax1.set_ylabel("road curvature (1/m)")
    ax2 = ax1.twinx()
    ax2.plot(d["t"], act, "C3-", lw=1, label=f"neuron {neuron}")
    ax2.set_ylabel(f"neuron {neuron} state", color="C3")
    r = neuron_correlations(act[:, None], d["kappa_road"].to_numpy())[0]
    ax1.set_title(f"|corr| = {r:.3f}" if np.isfinite(r) else "|corr| undefined (constant curvature)")
    fig.suptitle(title or f"{season}, noise {noise:g}, episode {episode}")
    fig.tight_layout()
    return _save(fig, path)


def crash_bars(conditions: pd.DataFrame, path: str | Path, title: str = "crash likelihood") -> Path:
    """Bars of crash_rate per noise level, one colour per season, Wilson 95 % whiskers."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    need = {"season", "noise", "crash_rate", "wilson_lo", "wilson_hi"}
    if not need <= set(conditions.columns):
        raise UserError(f"conditions: lacks columns {sorted(need - set(conditions.columns))}")
    seasons = list(dict.fromkeys(conditions["season"]))
    levels = sorted(set(float(v) for v in conditions["noise"]))
    width = 0.8 / max(1, len(seasons))
    fig, ax = plt.subplots(figsize=(1.6 + 1.4 * len(levels), 3.6))
    for j, s in enumerate(seasons):
        d = conditions[conditions["season"] == s].set_index("noise").reindex(levels)
        pos = np.arange(len(levels)) + (j - (len(seasons) - 1) / 2) * width
        rate = d["crash_rate"].to_numpy(dtype=float)
        # clip: the interval's ends can sit ~1e-18 on the wrong side of the rate by rounding
        err = np.clip(np.stack([rate - d["wilson_lo"].to_numpy(float), d["wilson_hi"].to_numpy(float) - rate]), 0, None)
        ax.bar(pos, rate, width, yerr=err, capsize=3, label=s)
    ax.set_xticks(np.arange(len(levels)), [f"{v:g}" for v in levels])
    ax.set_xlabel("noise level")
    ax.set_ylabel("crash likelihood (95 % Wilson)")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path) -> Path:
    import matplotlib.pyplot as plt
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path
