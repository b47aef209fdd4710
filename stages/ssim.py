"""ssim stage: SSIM between each clean saliency map and its noisy twin (same season and frame; docs/science.md §5).

Reads runs/<run>/saliency/ (from `synbench saliency`); writes runs/<run>/saliency/ssim.parquet
(season, noise, frame, ssim of the maps as saliency.abs made them; ssim_noabs and ssim_abs under both
settings when the folder has the raw masks), ssim.png (bars per season and noise level) and, for DVC, ssim.json
(mean per season and noise level: synbench.dvc_files). Returns the per
season x level mean, std over frames, standard error and 95 % frame quantiles.
"""
from __future__ import annotations

import math

from omegaconf import DictConfig

from synbench import console
from synbench.dvc_files import write_ssim_file
from synbench.io import provenance, refuse_overwrite, write_parquet
from synbench.metrics.saliency import SSIM_SETTINGS, load_saliency, ssim_table, summarize
from synbench.paths import run_dir
from synbench.perception.saliency_plot import ssim_bars


def run(cfg: DictConfig) -> dict:
    folder = run_dir(cfg)
    out = folder / "saliency" / "ssim.parquet"
    refuse_overwrite(out, bool(cfg.overwrite))
    sal = load_saliency(folder)
    table = ssim_table(sal.maps, sal.index, sal.raw)
    summary = summarize(table)
    meta = {**provenance(), "kind": "ssim", "label": sal.label, "run": str(cfg.run_name),
            "variant": sal.meta.get("variant"), "abs": sal.meta.get("abs"), "ssim_settings": SSIM_SETTINGS,
            "saliency_config_hash": sal.meta.get("config_hash")}
    png = ssim_bars([(sal.label, table)], folder / "saliency" / "ssim.png")
    conditions = [{"season": str(r.season), "noise": float(r.noise), "n": int(r.n),
                   **{k: _num(getattr(r, k)) for k in ("ssim_mean", "ssim_std", "ssim_sem", "ssim_q025", "ssim_q975")}}
                  for r in summary.itertuples(index=False)]
    write_ssim_file(folder / "saliency", conditions)
    write_parquet(table, out, meta)    # last: a finished ssim.parquet implies its figure (and ssim.json) exist
    for c in conditions:
        console.out.print(f"[green]ssim[/] {sal.label} {c['season']} noise {c['noise']:g}: "
                          f"{c['ssim_mean']:.3f} +- {c['ssim_std']:.3f} (n={c['n']})")
    return {"run": str(cfg.run_name), "label": sal.label, "variant": sal.meta.get("variant"),
            "frames": int(table["frame"].nunique()) if len(table) else 0, "conditions": conditions,
            "ssim": str(out), "figure": str(png)}


def _num(v) -> float | None:
    """JSON-safe float (NaN -> None)."""
    v = float(v)
    return None if math.isnan(v) else v
