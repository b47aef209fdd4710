"""references stage: the reference drivers (expert, feed-forward, zero command) in closed loop on the
same roadsim test roads and spawns as every network of the experiment, per seed and season, noise-free
(they read the world's state, not the camera).

Writes runs/references/<kind>-s<seed>/simulate/ (episodes.parquet, conditions.parquet, summary.json;
the same schema as the simulate stage) for every kind in simulate.references and seed in the
preset's seeds; the report shows them as rows of Tables III and IV.
"""
from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from synbench import console
from synbench.errors import UserError
from synbench.io import atomic_path, provenance, refuse_overwrite, write_json, write_parquet
from synbench.seeding import resolve_device
from synbench.sim.closedloop import simulate_policy
from synbench.sim.reference import REFERENCES, ReferenceDriver


def reference_dir(cfg, kind: str, seed: int) -> Path:
    """runs/references/<kind>-s<seed>/ (its simulate/ folder has the simulate stage's files)."""
    return Path(cfg.paths.runs) / "references" / f"{kind}-s{int(seed)}"


def run(cfg: DictConfig) -> dict:
    if str(cfg.sim.name) != "roadsim":
        raise UserError(f"references: the reference drivers read roadsim's state; sim={cfg.sim.name} has none")
    kinds = [str(k) for k in cfg.simulate.references]
    bad = [k for k in kinds if k not in REFERENCES]
    if bad:
        raise UserError(f"config key simulate.references: {bad[0]!r} is not valid; valid: {', '.join(REFERENCES)}")
    seeds = [int(s) for s in (cfg.get("seeds") or [cfg.seed])]
    size = (int(cfg.roadsim.camera.height), int(cfg.roadsim.camera.width))
    device = resolve_device(str(cfg.device))
    outs, rows = [], []
    for kind in kinds:
        for seed in seeds:
            out = reference_dir(cfg, kind, seed) / "simulate"
            refuse_overwrite(out, bool(cfg.overwrite))
            c = cfg.copy()
            c.seed = seed
            c.simulate.noise_levels = [0.0]      # no camera: noise cannot reach a reference driver
            steps, eps, conds, timing = simulate_policy(c, ReferenceDriver(kind, size), device)
            meta = {**provenance(c), "sim": str(cfg.sim.name), "reference": kind,
                    "noise_parameter": str(cfg.simulate.noise_parameter)}
            with atomic_path(out) as tmp:
                tmp.mkdir()
                write_parquet(eps, tmp / "episodes.parquet", {**meta, "kind": "sim_episodes"})
                write_parquet(conds, tmp / "conditions.parquet", {**meta, "kind": "sim_conditions"})
                write_json({"out": str(out), "reference": kind, "seed": seed, **timing,
                            "config": OmegaConf.to_container(cfg, resolve=True)}, tmp / "summary.json")
            clean = eps[eps["noise"] == 0.0]
            rows.append({"reference": kind, "seed": seed, "crashes": int(clean["crashed"].sum()),
                         "episodes": int(len(clean))})
            outs.append(str(out))
    for r in rows:
        console.out.print(f"reference {r['reference']:>11} seed {r['seed']}: {r['crashes']}/{r['episodes']} "
                          "noise-free episodes crashed")
    return {"outputs": outs, "references": rows}
