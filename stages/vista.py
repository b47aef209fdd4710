"""vista stage (reproduce's cross-simulator step): ``simulate`` with sim=vista on the traces the trace stage
exported from roadsim's held-out recording, for one network and seed -> runs/<run>/simulate-vista/.

The job's overrides (synbench.jobs.vista_overrides) set sim=vista, sim.traces and reproduce.vista's episode
count, length and noise levels. reproduce.vista.run=auto skips with the reason when VISTA cannot be
imported (the report then says why its cross-simulator table is empty); run=true makes that an error.
"""
from __future__ import annotations

from omegaconf import DictConfig

from synbench.errors import UserError
from synbench.stages import simulate


def run(cfg: DictConfig) -> dict:
    from synbench.sim.vista_adapter import vista_missing

    if str(cfg.sim.name) != "vista":
        raise UserError(f"vista stage: config key sim={cfg.sim.name}; this stage drives sim=vista (reproduce sets it)")
    why = vista_missing()
    if why and str(cfg.reproduce.vista.run).lower() == "true":
        raise UserError(f"reproduce.vista.run=true but VISTA cannot run: {why}")
    return simulate.run(cfg)     # auto and VISTA missing: simulate skips with the reason
