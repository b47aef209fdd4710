"""Small JSON and CSV files beside the stages' Parquet, in the formats DVC's own commands read.

``dvc metrics show`` / ``dvc exp show`` read flat numeric JSON; ``dvc plots show`` reads CSV. The
Parquet files stay the project's record; these are views of them for DVC users (dvc.yaml declares them
as ``metrics:`` and ``plots:`` with ``cache: false``; .gitignore lets git track them, so each
experiment commit carries its numbers). Keys are ``metric/season/noise`` so that ``dvc exp show``
names a column by run file and condition, e.g. ``runs/ltc-ncp19-s0/conditions.json:crash_likelihood/summer/0.1``.

- train:    runs/<run>/dvc_metrics.json (best_val_mse, best_val_wmse, best_epoch, epochs) and
            runs/<run>/history.csv (history.parquet as CSV: the training curves)
- simulate: runs/<run>/conditions.json (crash likelihood, Lipschitz, similarity, activity per season
            and noise level) and runs/<run>/crash.csv (crash likelihood per condition, for a bar plot)
- ssim:     runs/<run>/saliency/ssim.json (mean SSIM per season and noise level)

They sit beside their stage's folder outputs, not inside (DVC refuses outputs that overlap).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable, Mapping

import pandas as pd

from synbench.io import atomic_path, write_json

#: metrics of simulate's conditions.parquet written to conditions.json: (name in the file, column)
CONDITION_METRICS = (("crash_likelihood", "crash_rate"), ("lipschitz", "lipschitz_mean"),
                     ("similarity", "similarity_mean"), ("activity", "activity_corr_mean"))


def _num(v: Any) -> float | int | None:
    if hasattr(v, "item"):
        v = v.item()
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, int):
        return v
    v = float(v)
    return None if math.isnan(v) or math.isinf(v) else v


def condition_key(metric: str, season: str, noise: float) -> str:
    return f"{metric}/{season}/{float(noise):g}"


def _flat(pairs: Iterable[tuple[str, Any]]) -> dict[str, float | int]:
    """Numbers only: a metric that is NaN (e.g. similarity of a run that never drove noise-free) is left out."""
    return {k: n for k, v in pairs if (n := _num(v)) is not None}


def _write_csv(df: pd.DataFrame, path: Path) -> Path:
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False)
    return path


def write_train_files(out: Path, summary: Mapping[str, Any]) -> list[Path]:
    """runs/<run>/dvc_metrics.json from metrics.json's figures, runs/<run>/history.csv from history.parquet."""
    from synbench.io import read_parquet

    out = Path(out)
    m = write_json(_flat((k, summary.get(s)) for k, s in (("best_val_mse", "best_val_loss"),
                                                          ("best_val_wmse", "best_val_wmse"),
                                                          ("best_epoch", "best_epoch"), ("epochs", "epochs"))),
                   out / "dvc_metrics.json")
    hist = read_parquet(out / "history.parquet")
    return [m, _write_csv(hist, out / "history.csv")]


def write_simulate_files(run: Path, conds: pd.DataFrame) -> list[Path]:
    """runs/<run>/conditions.json and runs/<run>/crash.csv from simulate's per-condition rows."""
    run = Path(run)
    rows = conds.sort_values(["season", "noise"]).to_dict("records")
    m = write_json(_flat((condition_key(name, r["season"], r["noise"]), r.get(col))
                         for name, col in CONDITION_METRICS for r in rows), run / "conditions.json")
    crash = pd.DataFrame({"condition": [f"{r['season']} noise {float(r['noise']):g}" for r in rows],
                          "season": [r["season"] for r in rows], "noise": [float(r["noise"]) for r in rows],
                          "crash_likelihood": [r["crash_rate"] for r in rows],
                          "crashes": [int(r["crashes"]) for r in rows], "episodes": [int(r["episodes"]) for r in rows]})
    return [m, _write_csv(crash, run / "crash.csv")]


def write_ssim_file(folder: Path, conditions: Iterable[Mapping[str, Any]]) -> Path:
    """runs/<run>/saliency/ssim.json: mean SSIM (clean vs noisy maps) per season and noise level."""
    return write_json(_flat((condition_key("ssim", c["season"], c["noise"]), c.get("ssim_mean")) for c in conditions),
                      Path(folder) / "ssim.json")
