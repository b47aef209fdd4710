"""stress stage: drive a checkpoint up severity ladders until it breaks (docs/science.md §5, "Stress ladders").

Per season of stress.seasons, one batched closed loop holds every condition of the ladders as a group of
stress.episodes cars: the clean run, camera noise at each std of stress.noise_ladder, and each camera corruption
of stress.families (synbench.perception.corruptions) at each severity of its ladder. Episode e is the same road,
spawn and per-episode draw in every group (and the same road and spawn as the simulate stage's episode e), so the
clean and corrupted runs of an episode differ by the corruption alone. Each look of stress.looks (roadsim
scenes training never saw: synbench.roadsim.looks.UNSEEN_LOOKS) is driven clean on the same roads, and the fog
ladder (summer's scene at each visibility of stress.fog_visibility_m) one drive per density.

Reads runs/<run>/checkpoint.pt; writes runs/<run>/stress/ (episodes.parquet: one row per season x family x level
x episode with crashed, time_s (s driven until the crash or the episode's end: censored when not crashed),
distance_m and the simulate stage's episode metrics; conditions.parquet: crash likelihood per season x family x
level with its Wilson interval; summary.json), all at once. The report turns them into breaking points
(synbench.metrics.breaking).
"""
from __future__ import annotations

import math
import time

import numpy as np
import pandas as pd
from omegaconf import DictConfig, OmegaConf

from synbench import console
from synbench.contract import check_world
from synbench.errors import UserError
from synbench.io import atomic_path, provenance, refuse_overwrite, write_json, write_parquet
from synbench.metrics.driving import crash_likelihood
from synbench.paths import checkpoint_path, run_dir
from synbench.seeding import resolve_device, seed_everything

NOISE, FOG, CLEAN, LOOK = "noise", "fog", "clean", "look"   # families besides the corruptions (camera noise, fog), the
#                                                              clean run and an unseen look


def ladders(cfg: DictConfig) -> dict[str, list[float]]:
    """{family: severities} of cfg.stress in display order: noise (stress.noise_ladder), fog (fog density 1000 /
    visibility in m, from stress.fog_visibility_m) and each corruption of stress.families (its default ladder, or
    stress.ladders[family]). Severity 0 (the clean run) is not listed."""
    from synbench.perception.corruptions import FAMILIES

    sc = cfg.stress
    override = {str(k): [float(x) for x in v] for k, v in (sc.get("ladders") or {}).items()}
    out = {}
    for f in [str(x) for x in sc.families]:
        if f == NOISE:
            out[f] = override.get(f, [float(x) for x in sc.noise_ladder])
        elif f == FOG:
            out[f] = override.get(f, sorted(1000.0 / float(v) for v in sc.fog_visibility_m))
        elif f in FAMILIES:
            out[f] = override.get(f, list(FAMILIES[f].ladder))
        else:
            raise UserError(f"config key stress.families: unknown family {f!r}; valid: {NOISE}, {FOG}, "
                            f"{', '.join(FAMILIES)}")
    bad = [k for k in override if k not in out]
    if bad:
        raise UserError(f"config key stress.ladders: {bad[0]!r} is not among stress.families={list(out)}")
    for f, lv in out.items():
        if not lv or any(not (v > 0 and math.isfinite(v)) for v in lv) or sorted(set(lv)) != lv:
            raise UserError(f"config key stress.ladders.{f}={lv}: give distinct increasing severities > 0")
    return out


def conditions(cfg: DictConfig) -> list[tuple[str, float]]:
    """The groups of one season's closed loop: (clean, 0), then (family, level) along every ladder but fog's
    (a fog is a look of the renderer: each density is a drive of its own, :func:`fog_drives`)."""
    return [(CLEAN, 0.0)] + [(f, v) for f, lv in ladders(cfg).items() if f != FOG for v in lv]


def fog_drives(cfg: DictConfig) -> list[tuple[str, float]]:
    """(look name, fog density) of each fog drive: summer's scene at each visibility of stress.fog_visibility_m."""
    from synbench.roadsim.looks import fog_look
    return [(fog_look(1000.0 / d), d) for d in ladders(cfg).get(FOG, [])]


def stress_frames(cfg: DictConfig) -> int:
    """Frames the head sees at most: (seasons x conditions + looks) x episodes x steps."""
    dt = float(cfg.roadsim.dt)
    steps = max(1, int(round(float(cfg.stress.seconds) / dt)))
    groups = len(cfg.stress.seasons) * len(conditions(cfg)) + len(cfg.stress.looks) + len(fog_drives(cfg))
    return groups * int(cfg.stress.episodes) * steps


def _world_cfg(cfg: DictConfig, season: str) -> DictConfig:
    """cfg with simulate's world keys set for one stress drive (its seasons, episodes and length)."""
    c = OmegaConf.to_container(cfg, resolve=True)
    c["simulate"].update(seasons=[season], episodes=int(cfg.stress.episodes), seconds=float(cfg.stress.seconds),
                         steps=None)
    return OmegaConf.create(c)


def drive_conditions(cfg: DictConfig, policy, device, season: str, conds: list[tuple[str, float]],
                     parts: dict | None = None) -> pd.DataFrame:
    """Drive ``conds`` (one group each) in ``season`` (a season or look) -> one row per group x episode."""
    from synbench.perception.corruptions import make_corruption
    from synbench.sim.closedloop import drive, episode_rows
    from synbench.sim.worlds import WORLDS

    e, seed = int(cfg.stress.episodes), int(cfg.seed)
    stds = [v if f == NOISE else 0.0 for f, v in conds]
    perturbs = [make_corruption(f, v, seed, e) if f not in (NOISE, FOG, CLEAN, LOOK) else None for f, v in conds]
    wc = _world_cfg(cfg, season)
    layers = {k: list(v) for k, v in getattr(getattr(policy, "net", None), "layers", {}).items()}
    rows = []
    for spec in WORLDS.get(str(cfg.sim.name))(wc, policy.input_size, list(range(len(conds)))):
        ro = drive(spec.world, policy, stds, spec.episodes, spec.steps, spec.dt, seed, device, parts, perturbs,
                   batched=bool(cfg.stress.batched))
        # episode_rows keys groups by a level; the group index stands in (0: the clean run, the similarity's twin)
        _, eps = episode_rows(ro, spec.season, [float(g) for g in range(len(conds))], spec.episodes, seed, layers,
                              str(cfg.simulate.constant_neuron), int(cfg.simulate.lipschitz_warmup_steps))
        g = eps.pop("noise").astype(int).to_numpy()
        eps.insert(1, "family", [conds[i][0] for i in g])
        eps.insert(2, "level", [conds[i][1] for i in g])
        eps["horizon_s"] = spec.steps * spec.dt
        rows.append(eps)
    return pd.concat(rows, ignore_index=True)


def conditions_table(eps: pd.DataFrame) -> pd.DataFrame:
    """One row per (season, family, level): crashes / episodes, rate and Wilson interval, mean time driven."""
    out = []
    for (season, fam, lvl), d in eps.groupby(["season", "family", "level"], sort=False):
        out.append({"season": season, "family": fam, "level": float(lvl), **crash_likelihood(d["crashed"].to_numpy()),
                    "time_s_mean": float(d["time_s"].mean())})
    return pd.DataFrame(out)


def run(cfg: DictConfig) -> dict:
    from synbench.perception.compiled import compile_mode, decide
    from synbench.policy import load_policy
    from synbench.roadsim.looks import UNSEEN_LOOKS
    from synbench.sim.worlds import world_contract

    ckpt = checkpoint_path(cfg)
    if ckpt.suffix == ".onnx":
        raise UserError(f"checkpoint={ckpt}: the stress stage drives a training checkpoint (.pt); an exported "
                        "policy.onnx drives in `synbench simulate`")
    out = run_dir(cfg) / "stress"
    refuse_overwrite(out, bool(cfg.overwrite))
    sc = cfg.stress
    conds = conditions(cfg)                       # checks the ladders before any work
    looks = [str(x) for x in sc.looks]
    bad = [x for x in looks if x not in UNSEEN_LOOKS]
    if bad:
        raise UserError(f"config key stress.looks: unknown look {bad[0]!r}; valid: {', '.join(UNSEEN_LOOKS)}")
    if (looks or fog_drives(cfg)) and str(cfg.sim.name) != "roadsim":
        raise UserError(f"config key stress.looks={looks}, stress.families: looks and fog are roadsim scenes "
                        f"(sim=roadsim), not sim={cfg.sim.name}; give stress.looks=[] and no fog family")
    seed_everything(int(cfg.seed))
    device = resolve_device(str(cfg.device))
    policy = load_policy(ckpt, device=device)
    note = check_world(getattr(policy, "world", None), world_contract(cfg), str(ckpt), f"sim={cfg.sim.name}")
    if note:
        console.err.print(f"[yellow]warning[/] {note}", soft_wrap=True)
    yes, why = decide(cfg, stress_frames(cfg))
    if yes:
        policy.compile_head("inference", strict=compile_mode(cfg) == "true", cfg=cfg)
    t0 = time.perf_counter()
    parts: dict = {}
    eps = [drive_conditions(cfg, policy, device, str(s), conds, parts) for s in sc.seasons]
    eps += [drive_conditions(cfg, policy, device, look, [(LOOK, 0.0)], parts) for look in looks]
    for look, density in fog_drives(cfg):      # summer in fog: its rows join summer's ladders (no clean twin inside)
        e = drive_conditions(cfg, policy, device, look, [(FOG, density)], parts)
        eps.append(e.assign(season="summer", similarity=np.nan, position_gap_m=np.nan))
    eps = pd.concat(eps, ignore_index=True)
    wall = time.perf_counter() - t0
    conds_t = conditions_table(eps)
    timing = {"wall_s": wall, "episodes": len(eps), "car_steps": int(eps["steps"].sum()), "compile": why,
              **{f"{k}_s": parts.get(k, 0.0) for k in ("render", "input", "head", "cell", "vehicle")}}
    meta = {**provenance(cfg), "checkpoint": str(ckpt), "sim": str(cfg.sim.name), "ladders": ladders(cfg),
            "head_path": policy.perf.describe()}
    with atomic_path(out) as tmp:
        tmp.mkdir()
        write_parquet(eps, tmp / "episodes.parquet", {**meta, "kind": "stress_episodes"})
        write_parquet(conds_t, tmp / "conditions.parquet", {**meta, "kind": "stress_conditions"})
        write_json({"out": str(out), "checkpoint": str(ckpt), **timing, "ladders": ladders(cfg), "looks": looks,
                    "config": OmegaConf.to_container(cfg, resolve=True)}, tmp / "summary.json")
    for season, d in conds_t.groupby("season", sort=False):
        line = "; ".join(f"{f} " + " ".join(f"{r.level:g}:{r.crashes}" for r in g.itertuples())
                         for f, g in d.groupby("family", sort=False))
        console.out.print(f"{season:>7} crashes/{int(sc.episodes)} by severity: {line}", soft_wrap=True)
    console.out.print(f"[green]stressed[/] {len(eps)} episodes in {wall:.1f} s -> {out}", soft_wrap=True)
    return {"out": str(out), "wall_s": wall, "episodes": len(eps),
            "crash_rates": {f"{r['season']}/{r['family']}/{r['level']:g}": r["crash_rate"] for r in conds_t.to_dict("records")}}
