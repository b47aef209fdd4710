"""simulate stage: drive a checkpoint in closed loop over seasons x noise levels (docs/science.md §5).

Reads runs/<run>/checkpoint.pt (or checkpoint=...), writes runs/<run>/simulate/ for the run's own world
(roadsim, the replay of its recording, an in-process world of one's own), runs/<run>/simulate-<sim.name>/
for another (vista, external: the report sets it beside roadsim and never reads it as roadsim), with
steps.parquet, episodes.parquet, conditions.parquet, summary.json and the figures, all at once (atomic
folder); then, for the run's own world only, DVC's runs/<run>/conditions.json and crash.csv beside that
folder (synbench.dvc_files). A ``checkpoint=`` ending in .onnx is an exported policy (synbench export) driven by
onnxruntime (synbench.export.OnnxPolicy, its world contract read from the file): the same outputs go to
simulate-onnx/ (simulate-<sim.name>-onnx/ for another world), and no DVC files.
Returns one summary row per condition (crash rate and Wilson interval, metric means).
"""
from __future__ import annotations

import math

import pandas as pd
from omegaconf import DictConfig, OmegaConf

from synbench import console
from synbench.contract import check_world
from synbench.dvc_files import write_simulate_files
from synbench.errors import UserError
from synbench.io import atomic_path, provenance, refuse_overwrite, write_json, write_parquet
from synbench.paths import checkpoint_path, run_dir
from synbench.seeding import resolve_device, seed_everything
from synbench.sim.closedloop import simulate_policy
from synbench.sim.worlds import world_contract

OTHER_WORLDS = ("vista", "external")   # worlds beside the run's own: simulate-<name>/ (see the docstring)
SUMMARY_KEYS = ("season", "noise", "episodes", "crashes", "crash_rate", "wilson_lo", "wilson_hi",
                "lipschitz_mean", "lipschitz_warm_mean", "similarity_mean", "activity_corr_mean")


def run(cfg: DictConfig) -> dict:
    own = str(cfg.sim.name) not in OTHER_WORLDS
    ckpt = checkpoint_path(cfg)
    onnx = ckpt.suffix == ".onnx"        # an exported policy.onnx, driven by onnxruntime: simulate[-<sim>]-onnx/
    out = run_dir(cfg) / (("simulate" if own else f"simulate-{cfg.sim.name}") + ("-onnx" if onnx else ""))
    refuse_overwrite(out, bool(cfg.overwrite))
    if str(cfg.sim.name) == "vista":
        from synbench.sim.vista_adapter import vista_missing
        why = vista_missing()
        if why:
            console.out.print(f"[yellow]skipped[/] sim=vista: {why}", soft_wrap=True)
            return {"skipped": True, "reason": why, "sim": "vista"}
    seed_everything(int(cfg.seed))
    if onnx:      # onnxruntime on the CPU; the camera noise is drawn there too, as for a CPU torch policy
        import torch

        from synbench.export import load_onnx_policy
        device = torch.device("cpu")
        policy = load_onnx_policy(ckpt, threads=torch.get_num_threads())
    else:
        from synbench.policy import load_policy
        device = resolve_device(str(cfg.device))
        policy = load_policy(ckpt, device=device)
    note = check_world(getattr(policy, "world", None), world_contract(cfg), str(ckpt), f"sim={cfg.sim.name}")
    if note:
        console.err.print(f"[yellow]warning[/] {note}", soft_wrap=True)
    fn, n_neurons = cfg.simulate.figure_neuron, len(policy.neurons)
    if fn is not None and not 0 <= int(fn) < n_neurons:   # checked before the expensive drive
        raise UserError(f"config key simulate.figure_neuron={fn}: the policy has neurons 0..{n_neurons - 1}")
    steps, eps, conds, timing = simulate_policy(cfg, policy, device)
    meta = {**provenance(cfg), "checkpoint": str(ckpt), "sim": str(cfg.sim.name),
            "noise_parameter": str(cfg.simulate.noise_parameter), "neurons": policy.neurons,
            "head_path": policy.describe() if onnx else policy.perf.describe() if hasattr(policy, "perf") else None}
    with atomic_path(out) as tmp:   # every output appears together or not at all
        tmp.mkdir()
        write_parquet(steps, tmp / "steps.parquet", {**meta, "kind": "sim_steps"})
        write_parquet(eps, tmp / "episodes.parquet", {**meta, "kind": "sim_episodes"})
        write_parquet(conds, tmp / "conditions.parquet", {**meta, "kind": "sim_conditions"})
        figures = _figures(cfg, steps, conds, tmp) if bool(cfg.simulate.figures) else []
        summary = {"out": str(out), "checkpoint": str(ckpt), "sim": str(cfg.sim.name), **timing,
                   "figures": [str(out / f) for f in figures],
                   "conditions": [{k: _plain(r[k]) for k in SUMMARY_KEYS} for r in conds.to_dict("records")]}
        write_json({**summary, "config": OmegaConf.to_container(cfg, resolve=True)}, tmp / "summary.json")
    if own and not onnx:      # DVC's metrics are the run's own world's, driven by its checkpoint
        write_simulate_files(out.parent, conds)
    for c in summary["conditions"]:
        console.out.print(f"{c['season']:>7} noise {c['noise']:<4g} crashes {c['crashes']}/{c['episodes']} "
                          f"({_f(c['crash_rate'])}, 95% {_f(c['wilson_lo'])}-{_f(c['wilson_hi'])}) "
                          f"lipschitz {_f(c['lipschitz_mean'], '.4g')} "
                          f"(after warm-up {_f(c['lipschitz_warm_mean'], '.4g')}) "
                          f"similarity {_f(c['similarity_mean'])} "
                          f"activity {_f(c['activity_corr_mean'])}", soft_wrap=True)
    for r in conds.to_dict("records"):
        if "crashes_vista" in r:
            console.out.print(f"{r['season']:>7} noise {r['noise']:<4g} VISTA's rule: crashes {r['crashes_vista']}/"
                              f"{r['episodes']} ({_f(_plain(r['crash_rate_vista']))}); {r['crashes_per_km']:.3g} vs "
                              f"{r['crashes_per_km_vista']:.3g} crashes/km; cut short (not counted): "
                              f"{r.get('cut_short', 0)}", soft_wrap=True)
    console.out.print(f"[green]simulated[/] {timing['episodes']} episodes in {timing['wall_s']:.1f} s "
                      f"({timing['episodes_per_s']:.1f} episodes/s) -> {out}", soft_wrap=True)
    return summary


def _figures(cfg, steps: pd.DataFrame, conds: pd.DataFrame, folder) -> list[str]:
    from synbench.sim.figures import activity_figure, crash_bars

    names = []
    crash_bars(conds, folder / "crash_likelihood.png", title=f"{cfg.run_name}: crash likelihood")
    names.append("crash_likelihood.png")
    sc = cfg.simulate
    season = str(sc.figure_season) if (steps["season"] == str(sc.figure_season)).any() else None
    season = season or (str(steps["season"].iloc[0]) if len(steps) else None)
    have = (steps["season"] == season) & (steps["noise"] == 0.0) & (steps["episode"] == int(sc.figure_episode))
    if season is not None and not have.any():
        console.out.print(f"[yellow]warning[/] no clean steps for simulate.figure_episode={int(sc.figure_episode)} "
                          f"in {season}: activity figure skipped", soft_wrap=True)
    elif season is not None:
        activity_figure(steps, folder / "activity.png", season, int(sc.figure_episode), 0.0,
                        None if sc.figure_neuron is None else int(sc.figure_neuron),
                        title=f"{cfg.run_name}: {season}, episode {int(sc.figure_episode)}")
        names.append("activity.png")
    return names


def _f(v, spec: str = ".3f") -> str:
    return "n/a" if v is None else format(v, spec)


def _plain(v):
    if hasattr(v, "item"):
        v = v.item()
    return None if isinstance(v, float) and math.isnan(v) else v
