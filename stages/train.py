"""train stage: frames (+ augmented frames) -> runs/<run_name>/checkpoint.pt, last.pt, history.parquet, metrics.json.

``synbench train model=ltc wiring=ncp size=19 season=all`` trains one policy (SPEC §4, synbench.training);
``--resume`` continues an interrupted run; ``-m model=ltc,ctrnn wiring=ncp,fully`` sweeps (Hydra multirun):
each job trains into runs/<run_name>, and a job whose overrides change more than model/wiring/size/seed
gets those overrides appended to its run name so that no two jobs share a folder.
"""
from __future__ import annotations

import re

from omegaconf import DictConfig

from synbench import console
from synbench.paths import run_dir
from synbench.training import train

#: overrides already encoded in the default run_name, or that do not change what is trained
NAMED_KEYS = {"model", "wiring", "size", "seed", "run_name", "root", "overwrite", "resume", "threads", "device",
              "cli.json", "train.progress", "hydra/launcher"}


def sweep_run_name(cfg: DictConfig) -> str:
    """run_name, plus the job's other overrides when inside a Hydra multirun (else run_name as is)."""
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode
        if not HydraConfig.initialized() or HydraConfig.get().mode != RunMode.MULTIRUN:
            return str(cfg.run_name)
        overrides = list(HydraConfig.get().overrides.task)
    except Exception:  # noqa: BLE001 - no Hydra context: a plain run
        return str(cfg.run_name)
    keys = [o.split("=", 1)[0].lstrip("+~") for o in overrides]
    if "run_name" in keys:
        return str(cfg.run_name)
    extra = sorted(o for o, k in zip(overrides, keys) if k not in NAMED_KEYS and not k.startswith("hydra."))
    suffix = ",".join(re.sub(r"[^A-Za-z0-9_.=+-]", "_", o) for o in extra)
    return f"{cfg.run_name}-{suffix}" if suffix else str(cfg.run_name)


def run(cfg: DictConfig) -> dict:
    out = run_dir(cfg, sweep_run_name(cfg))
    summary = train(cfg, out)
    console.out.print(f"[green]trained[/] {out}: best epoch {summary['best_epoch']} "
                      f"val MSE {summary['best_val_loss']:.5f} wMSE {summary['best_val_wmse']:.5f}")
    return summary
