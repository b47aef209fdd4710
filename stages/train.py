"""train stage: frames (+ augmented frames) -> runs/<run_name>/checkpoint.pt, last.pt, history.parquet, metrics.json
(and, for DVC, dvc_metrics.json and history.csv: synbench.dvc_files).

``synbench train model=ltc wiring=ncp size=19 season=all`` trains one policy (docs/science.md §4, synbench.training);
``--resume`` continues an interrupted run; ``-m model=ltc,ctrnn wiring=ncp,fully`` sweeps (Hydra multirun):
Hydra gives each job its own folder multirun/<overrides>/ (resolved config in .hydra/), and each job
trains into runs/<run_name>; a sweep over more than model/wiring/size/seed (say train.lr=1e-3,1e-4)
appends the swept key=value pairs to run_name, so no two jobs share a run folder.
"""
from __future__ import annotations

import re
from pathlib import Path

from omegaconf import DictConfig

from synbench import console
from synbench.dvc_files import write_train_files
from synbench.locks import exclusive, lock_path
from synbench.paths import run_dir
from synbench.training import train

#: overrides already encoded in the default run_name, or that do not change what is trained
NAMED_KEYS = {"model", "wiring", "size", "seed", "run_name", "root", "overwrite", "resume", "threads", "device",
              "cli.json", "train.progress", "hydra/launcher"}


def sweep_run_name(cfg: DictConfig) -> str:
    """run_name, plus ``-key=value`` for each key the sweep varies beyond model/wiring/size/seed
    when inside a Hydra multirun (the swept keys are read from the sweep's multirun.yaml)."""
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode
        if not HydraConfig.initialized() or HydraConfig.get().mode != RunMode.MULTIRUN:
            return str(cfg.run_name)
        hc = HydraConfig.get()
        job = {o.split("=", 1)[0].lstrip("+~"): o for o in hc.overrides.task}
        swept = _swept_keys(Path(hc.sweep.dir) / "multirun.yaml")
    except Exception:  # noqa: BLE001 - no Hydra context: a plain run
        return str(cfg.run_name)
    if "run_name" in job:
        return str(cfg.run_name)
    keys = sorted(k for k in job if k not in NAMED_KEYS and not k.startswith("hydra") and (swept is None or k in swept))
    suffix = ",".join(re.sub(r"[^A-Za-z0-9_.=+-]", "_", job[k]) for k in keys)
    return f"{cfg.run_name}-{suffix}" if suffix else str(cfg.run_name)


def _swept_keys(path: Path) -> set[str] | None:
    """Keys of the sweep overrides (a,b / range / choice) in Hydra's multirun.yaml; None if unreadable."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from omegaconf import OmegaConf
    if not path.exists():
        return None
    task = list(OmegaConf.load(path).hydra.overrides.task)
    return {o.get_key_element().lstrip("+~") for o in OverridesParser.create().parse_overrides(task)
            if o.is_sweep_override()}


def run(cfg: DictConfig) -> dict:
    out = run_dir(cfg, sweep_run_name(cfg))
    with exclusive(lock_path(cfg.paths.runs, f"train-{out.name}"), f"training {out}"):
        summary = train(cfg, out)
    write_train_files(out, summary)
    console.out.print(f"[green]trained[/] {out}: best epoch {summary['best_epoch']} "
                      f"val MSE {summary['best_val_loss']:.5f} wMSE {summary['best_val_wmse']:.5f}")
    return summary
