"""references stage: the reference drivers (expert, feed-forward, zero command) in closed loop on the
same test roads and spawns as every network of the experiment, per seed and season, noise-free
(they read the world's state, not the camera).

sim=roadsim (default): writes runs/references/<kind>-s<seed>/simulate/ (episodes.parquet, conditions.parquet,
summary.json, and steps.parquet where simulate.write_steps; the same schema as the simulate stage) for every kind in simulate.references and seed in the
preset's seeds; the report shows them as rows of Tables III and IV.

sim=vista (reproduce's VISTA step plans it as job ``vista-references``): the same kinds on the VISTA traces, start
frames and spawns the networks drive there (the same seeds give the same ones), with no camera spawned and nothing
rendered; writes runs/references-vista/<kind>-s<seed>/simulate-vista/ (a folder of its own: DVC's references stage
owns runs/references), which the report sets as rows of its roadsim-beside-VISTA table. Where VISTA cannot be
imported it skips with the reason (reproduce.vista.run=true: an error), as the vista stage does.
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

WORLDS = ("roadsim", "vista")     # worlds whose state the reference drivers can read


def reference_dir(cfg, kind: str, seed: int) -> Path:
    """runs/references/<kind>-s<seed>/ (its simulate/ folder has the simulate stage's files)."""
    return Path(cfg.paths.runs) / "references" / f"{kind}-s{int(seed)}"


def vista_reference_dir(cfg, kind: str, seed: int) -> Path:
    """runs/references-vista/<kind>-s<seed>/ (its simulate-vista/ folder has sim=vista's simulate files)."""
    return Path(cfg.paths.runs) / "references-vista" / f"{kind}-s{int(seed)}"


def out_dir(cfg, kind: str, seed: int) -> Path:
    """Where one kind and seed's files go for cfg.sim.name (roadsim: .../simulate, vista: .../simulate-vista)."""
    if str(cfg.sim.name) == "vista":
        return vista_reference_dir(cfg, kind, seed) / "simulate-vista"
    return reference_dir(cfg, kind, seed) / "simulate"


def run(cfg: DictConfig) -> dict:
    sim = str(cfg.sim.name)
    if sim not in WORLDS:
        raise UserError(f"references: the reference drivers read the world's state (sim=roadsim or vista); "
                        f"sim={sim} has none they can read")
    if sim == "vista":
        from synbench.sim.vista_adapter import vista_missing
        why = vista_missing()
        if why:
            if str((cfg.get("reproduce") or {}).get("vista", {}).get("run", "auto")).lower() == "true":
                raise UserError(f"reproduce.vista.run=true but VISTA cannot run: {why}")
            console.out.print(f"[yellow]skipped[/] references in sim=vista: {why}", soft_wrap=True)
            return {"skipped": True, "reason": why, "sim": "vista"}
    kinds = [str(k) for k in cfg.simulate.references]
    bad = [k for k in kinds if k not in REFERENCES]
    if bad:
        raise UserError(f"config key simulate.references: {bad[0]!r} is not valid; valid: {', '.join(REFERENCES)}")
    seeds = [int(s) for s in (cfg.get("seeds") or [cfg.seed])]
    size = (int(cfg.roadsim.camera.height), int(cfg.roadsim.camera.width))   # no frames: the size is never used
    device = resolve_device(str(cfg.device))
    outs, rows = [], []
    for kind in kinds:
        for seed in seeds:
            out = out_dir(cfg, kind, seed)
            refuse_overwrite(out, bool(cfg.overwrite))
            c = cfg.copy()
            c.seed = seed
            c.simulate.noise_levels = [0.0]      # no camera: noise cannot reach a reference driver
            steps, eps, conds, timing = simulate_policy(c, ReferenceDriver(kind, size), device)
            meta = {**provenance(c), "sim": sim, "reference": kind,
                    "noise_parameter": str(cfg.simulate.noise_parameter)}
            with atomic_path(out) as tmp:
                tmp.mkdir()
                if bool(cfg.simulate.write_steps):
                    write_parquet(steps, tmp / "steps.parquet", {**meta, "kind": "sim_steps"})
                write_parquet(eps, tmp / "episodes.parquet", {**meta, "kind": "sim_episodes"})
                write_parquet(conds, tmp / "conditions.parquet", {**meta, "kind": "sim_conditions"})
                write_json({"out": str(out), "reference": kind, "seed": seed, "sim": sim, **timing,
                            "config": OmegaConf.to_container(cfg, resolve=True)}, tmp / "summary.json")
            clean = eps[eps["noise"] == 0.0]
            cut = clean["cut_short"].to_numpy(bool) if "cut_short" in clean else None
            full = clean if cut is None else clean[~cut]
            row = {"reference": kind, "seed": seed, "sim": sim, "crashes": int(full["crashed"].sum()),
                   "episodes": int(len(full))}
            if cut is not None:
                row["cut_short"] = int(cut.sum())
            if "crashed_vista" in full:
                row["crashes_vista"] = int(full["crashed_vista"].sum())
            rows.append(row)
            outs.append(str(out))
    for r in rows:
        extra = (f" (VISTA's rule: {r['crashes_vista']}; cut short, not counted: {r['cut_short']})"
                 if "crashes_vista" in r else "")
        console.out.print(f"reference {r['reference']:>11} seed {r['seed']} in {r['sim']}: {r['crashes']}/"
                          f"{r['episodes']} noise-free episodes crashed{extra}", soft_wrap=True)
    return {"outputs": outs, "references": rows}
