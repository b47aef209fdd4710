"""The job graph of ``synbench reproduce`` (and of dvc.yaml): which stage runs with which overrides,
what it writes, and whether an existing output is complete and still valid.

An output is *valid* when every file of it exists and reads, it is newer than every input (as
make decides), and — where the stage stores the config it ran with — the config keys that shape
it equal the ones the job would run with. Valid outputs are skipped; stale or broken ones are
rebuilt with overwrite=true; an interrupted training run is resumed.
"""
from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from synbench.errors import UserError
from synbench.io import load_checkpoint, read_meta
from synbench.networks import network_id, networks_of, run_name, seeds_of

STAGE_ORDER = ("ingest", "augment", "render", "wiring", "train", "export", "evaluate", "simulate", "stress", "trace",
               "vista", "references", "saliency", "ssim", "report")
VISTA_RUN = ("auto", "true", "false")   # reproduce.vista.run
SEASONS = ("summer", "winter")
#: keys a job sets itself, or that never change what a stage writes: not passed through from reproduce
JOB_KEYS = ("model", "wiring", "size", "seed", "season", "run_name", "checkpoint", "overwrite", "resume", "cli",
            "reproduce", "noise")
#: config keys whose stored value must equal the job's for an output to count as valid
SHAPING = {
    "ingest": ("source", "season", "seed", "roadsim", "data"),
    "augment": ("source", "season", "seed", "roadsim", "data", "augment"),
    "train": ("model", "wiring", "size", "seed", "season", "source", "data", "train"),
    "simulate": ("model", "wiring", "size", "seed", "simulate", "sim", "roadsim"),
    "stress": ("model", "wiring", "size", "seed", "stress", "simulate", "sim", "roadsim"),
    "vista": ("model", "wiring", "size", "seed", "simulate", "sim", "roadsim"),
    "references": ("seeds", "simulate", "sim", "roadsim"),
    "vista-references": ("seeds", "simulate", "sim", "roadsim"),
    "saliency": ("seed", "saliency"),
    "trace": ("source", "season", "seed", "roadsim", "data"),
}
#: per stage, keys inside a shaping group that do not change its output (data.trace shapes the traces only; the
#: readers' limits refuse a file or read it whole)
_DATA_VOLATILE = ("trace", "max_read_gb", "max_frame_mpix")
VOLATILE = {"ingest": {"data": _DATA_VOLATILE}, "augment": {"data": _DATA_VOLATILE},
            "train": {"train": ("progress",), "data": _DATA_VOLATILE}, "trace": {"data": ("max_read_gb", "max_frame_mpix")}}


@dataclass
class Job:
    stage: str
    name: str                       # e.g. "train ltc-ncp19-s0"
    overrides: tuple[str, ...]      # job-specific overrides (after experiment= and the pass-through ones)
    outputs: tuple[Path, ...]       # files that must all exist
    inputs: tuple[Path, ...] = ()   # files the outputs must be newer than
    config_file: Path | None = None  # where the stage stored the config it ran with
    always: bool = False            # rerun every time (the report: cheap, depends on everything)
    extra: dict[str, Any] = field(default_factory=dict)


def format_value(v: Any) -> str:
    """A Python value as a Hydra override value (strings quoted unless plainly safe)."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(format_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ",".join(f"{k}:{format_value(x)}" for k, x in v.items()) + "}"
    s = str(v)
    plain = re.fullmatch(r"[A-Za-z_/.][A-Za-z0-9_./:+-]*", s) and s.lower() not in ("true", "false", "null", "none")
    return s if plain else "'" + s.replace("\\", "\\\\").replace("'", "\\'") + "'"


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict):
        return {prefix: d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        out.update(_flatten(v, key) if isinstance(v, dict) else {key: v})
    return out


def passthrough_overrides(cfg: DictConfig | dict, base: DictConfig | dict) -> list[str]:
    """Overrides that turn ``base`` (the plain preset) into ``cfg`` (what the user asked for), leaving
    out the keys each job sets itself (JOB_KEYS) and keys ``base`` does not have. reproduce.vista's keys pass:
    a job's config is checked whole, and its VISTA seeds must be among the seeds asked for (``seeds=[0]``)."""
    a = _flatten(cfg if isinstance(cfg, dict) else OmegaConf.to_container(cfg, resolve=True))
    b = _flatten(base if isinstance(base, dict) else OmegaConf.to_container(base, resolve=True))
    out = []
    for k, v in a.items():
        job_key = k.split(".")[0] in JOB_KEYS and not k.startswith("reproduce.vista.")
        if job_key or k not in b or b[k] == v:
            continue
        out.append(f"{k}={format_value(v)}")
    return out


def plan(cfg: DictConfig) -> list[Job]:
    """Every job of the experiment, in stage order, for the stages listed in cfg.reproduce.stages."""
    stages = [str(s) for s in cfg.reproduce.stages]
    bad = [s for s in stages if s not in STAGE_ORDER]
    if bad:
        raise UserError(f"config key reproduce.stages: unknown stage {bad[0]!r}; valid: {', '.join(STAGE_ORDER)}")
    data, runs, res = Path(cfg.paths.data), Path(cfg.paths.runs), Path(cfg.paths.results)
    src = str(cfg.source)
    nets = networks_of(cfg)
    seeds = seeds_of(cfg)
    aug = "augment" in stages and bool(cfg.train.use_augmented)
    frames = [data / f"{src}-{s}" / "frames.parquet" for s in SEASONS]
    train_inputs = frames + ([data / f"{src}-{s}-aug" / "frames.parquet" for s in SEASONS] if aug else [])
    jobs: list[Job] = []
    for stage in [s for s in STAGE_ORDER if s in stages]:
        if stage == "ingest":
            for s in SEASONS:
                d = data / f"{src}-{s}"
                jobs.append(Job(stage, f"ingest {src}-{s}", (f"season={s}",), (d / "frames.parquet", d / "episodes.parquet"),
                                config_file=d / "frames.parquet"))
        elif stage == "augment":
            for s in SEASONS:
                d = data / f"{src}-{s}-aug"
                jobs.append(Job(stage, f"augment {src}-{s}", (f"season={s}",), (d / "frames.parquet",),
                                (data / f"{src}-{s}" / "frames.parquet",), config_file=d / "frames.parquet"))
        elif stage == "render":
            jobs.append(Job(stage, "render roadsim", (), (res / "figures" / "roadsim_contact_sheet.png",
                                                        res / "figures" / "roadsim_birdseye.png")))
        elif stage == "wiring":
            for n in nets:
                net = network_id(**n)
                jobs.append(Job(stage, f"wiring {net}", _net(n, seeds[0]), (res / "figures" / f"wiring-{net}.png",)))
        elif stage == "export":
            if bool(cfg.reproduce.get("export", True)):
                for n in nets:
                    for seed in seeds:
                        d = runs / run_name(**n, seed=seed)
                        jobs.append(Job(stage, f"export {d.name}", _net(n, seed), (d / "policy.onnx",),
                                        (d / "checkpoint.pt",)))
        elif stage == "references":
            outs = [runs / "references" / f"{k}-s{s}" / "simulate" for k in cfg.simulate.references for s in seeds]
            jobs.append(Job(stage, "references", (), tuple(o / f for o in outs for f in ("episodes.parquet", "summary.json")),
                            config_file=outs[-1] / "summary.json" if outs else None))
        elif stage == "trace":
            for season in vista_step(cfg)[2]:
                d = trace_dir(cfg, season)
                jobs.append(Job(stage, f"trace {d.name}", (f"season={season}", "data.trace.split=val"),
                                (d / "export.json",), (data / f"{src}-{season}" / "frames.parquet",),
                                config_file=d / "export.json"))
        elif stage == "vista":
            mode, vseeds, vseasons = vista_step(cfg)
            for season in vseasons:
                for n in nets:
                    for seed in vseeds:
                        d = runs / run_name(**n, seed=seed)
                        s = d / "simulate-vista"
                        jobs.append(Job(stage, f"vista {d.name}", _net(n, seed) + vista_overrides(cfg, season, mode),
                                        (s / "episodes.parquet", s / "conditions.parquet", s / "summary.json"),
                                        (d / "checkpoint.pt", trace_dir(cfg, season) / "export.json"),
                                        config_file=s / "summary.json"))
                kinds = [str(k) for k in cfg.simulate.references]
                if kinds:   # the reference drivers on the same traces, start frames and spawns (the same seeds)
                    outs = [runs / "references-vista" / f"{k}-s{s}" / "simulate-vista" for k in kinds for s in vseeds]
                    jobs.append(Job("vista-references", "vista references", vista_references_overrides(cfg, season, mode),
                                    tuple(o / f for o in outs for f in ("episodes.parquet", "summary.json")),
                                    (trace_dir(cfg, season) / "export.json",), config_file=outs[-1] / "summary.json"))
        elif stage == "report":
            v = cfg.reproduce.get("vista")   # the report says why the cross-simulator table is empty
            ov = () if v is None else (f"reproduce.vista.run={vista_step(cfg)[0]}",
                                       f"reproduce.vista.seasons={format_value([str(x) for x in v.seasons])}")
            jobs.append(Job("report", "report", ov, (res / "report.md",), always=True))
        else:
            for n in nets:
                for seed in seeds:
                    jobs.append(_run_job(stage, n, seed, runs / run_name(**n, seed=seed), train_inputs))
            held = holdout_of(cfg)
            if held and stage in ("train", "stress"):   # the season hold-out's own runs (reproduce.holdout)
                inputs = [p for p in train_inputs if p.parent.name in (f"{src}-{held}", f"{src}-{held}-aug")]
                for n in nets:
                    for seed in seeds:
                        jobs.append(_holdout_job(stage, n, seed, held, runs, inputs))
    return jobs


def holdout_of(cfg: DictConfig | dict) -> str | None:
    """reproduce.holdout: the season the hold-out runs train on alone (the other one is driven), or None."""
    v = (cfg.get("reproduce") or {}).get("holdout")
    return None if v is None else str(v)


def holdout_run(n: dict, seed: int, season: str) -> str:
    """Run folder name of a network trained on ``season`` alone: <run>-<season>only."""
    return f"{run_name(**n, seed=seed)}-{season}only"


def _holdout_job(stage: str, n: dict, seed: int, season: str, runs: Path, inputs: list[Path]) -> Job:
    """train: the network on ``season`` alone; stress: its ladders in the other season."""
    name = holdout_run(n, seed, season)
    d = runs / name
    other = next(s for s in SEASONS if s != season)
    if stage == "train":
        return Job(stage, f"train {name}", _net(n, seed) + (f"season={season}", f"run_name={name}"),
                   (d / "checkpoint.pt", d / "history.parquet", d / "metrics.json"), tuple(inputs),
                   config_file=d / "checkpoint.pt", extra={"last": d / "last.pt"})
    s = d / "stress"
    return Job(stage, f"stress {name}", _net(n, seed) + (f"season={season}", f"run_name={name}",
                                                         f"stress.seasons=[{other}]"),
               (s / "episodes.parquet", s / "conditions.parquet", s / "summary.json"), (d / "checkpoint.pt",),
               config_file=s / "summary.json")


def vista_step(cfg: DictConfig | dict) -> tuple[str, list[int], list[str]]:
    """(run mode, training seeds, seasons) of the cross-simulator step (reproduce.vista); no seeds and no
    seasons when it is off (run=false, or an empty list) or the config has no reproduce.vista block."""
    v = (cfg.get("reproduce") or {}).get("vista")
    if v is None:
        return "false", [], []
    mode = str(v["run"]).lower()
    if mode not in VISTA_RUN:
        raise UserError(f"config key reproduce.vista.run={v['run']!r}; valid: {', '.join(VISTA_RUN)}")
    seeds, seasons = [int(x) for x in v["seeds"]], [str(x) for x in v["seasons"]]
    if mode == "false" or not seeds or not seasons:
        return mode, [], []
    if len(seasons) > 1 or seasons[0] not in SEASONS:
        raise UserError(f"config key reproduce.vista.seasons={seasons}: give one of {', '.join(SEASONS)} "
                        "(one VISTA run per network and seed holds one season), or [] for none")
    bad = sorted(set(seeds) - set(int(x) for x in cfg["seeds"]))
    if bad:
        raise UserError(f"config key reproduce.vista.seeds: seed {bad[0]} is not among seeds={list(cfg['seeds'])} "
                        "(VISTA drives trained networks)")
    return mode, seeds, seasons


def trace_dir(cfg: DictConfig | dict, season: str) -> Path:
    """Folder of the VISTA traces exported from the ``season`` recording (export-trace's default out)."""
    return Path(cfg["paths"]["data"]) / f"{cfg['source']}-{season}-vista"


def vista_overrides(cfg: DictConfig | dict, season: str, mode: str) -> tuple[str, ...]:
    """The overrides that make ``simulate`` the cross-simulator run: sim=vista on the exported traces, with
    reproduce.vista's episode count, length and noise levels (a run writes runs/<run>/simulate-vista/)."""
    v = cfg["reproduce"]["vista"]
    return ("sim=vista", f"sim.traces={format_value([str(trace_dir(cfg, season))])}", f"sim.season={season}",
            f"simulate.episodes={int(v['episodes'])}", f"simulate.seconds={float(v['seconds'])!r}", "simulate.steps=null",
            f"simulate.noise_levels={format_value([float(x) for x in v['noise_levels']])}",
            f"reproduce.vista.run={mode}")


def vista_references_overrides(cfg: DictConfig | dict, season: str, mode: str) -> tuple[str, ...]:
    """The overrides that make the references stage drive VISTA: :func:`vista_overrides` at reproduce.vista's seeds
    (the seeds the networks drove there: the same start frames and spawns) -> runs/references-vista/."""
    return (*vista_overrides(cfg, season, mode), f"seeds={format_value(vista_step(cfg)[1])}")


def _net(n: dict, seed: int) -> tuple[str, ...]:
    return (f"model={n['model']}", f"wiring={n['wiring']}", f"size={n['size']}", f"seed={seed}")


def _run_job(stage: str, n: dict, seed: int, d: Path, train_inputs: list[Path]) -> Job:
    ov = _net(n, seed) + ("season=all",)
    name = f"{stage} {d.name}"
    ckpt = d / "checkpoint.pt"
    if stage == "train":
        return Job(stage, name, ov, (ckpt, d / "history.parquet", d / "metrics.json"), tuple(train_inputs),
                   config_file=ckpt, extra={"last": d / "last.pt"})
    if stage == "evaluate":
        return Job(stage, name, ov, (d / "evaluate.parquet", d / "predictions.parquet"), (ckpt,))
    if stage == "simulate":
        s = d / "simulate"
        return Job(stage, name, ov, (s / "episodes.parquet", s / "conditions.parquet", s / "summary.json"), (ckpt,),
                   config_file=s / "summary.json")
    if stage == "stress":
        s = d / "stress"
        return Job(stage, name, ov, (s / "episodes.parquet", s / "conditions.parquet", s / "summary.json"), (ckpt,),
                   config_file=s / "summary.json")
    if stage == "saliency":
        return Job(stage, name, ov, (d / "saliency" / "saliency.parquet",), (ckpt,), config_file=d / "saliency" / "saliency.parquet")
    if stage == "ssim":
        return Job(stage, name, ov, (d / "saliency" / "ssim.parquet",), (d / "saliency" / "saliency.parquet",))
    raise ValueError(stage)


def stored_config(path: Path) -> dict | None:
    """The resolved config a stage stored with its output (Parquet metadata, summary.json, checkpoint)."""
    if path.suffix == ".parquet":
        return read_meta(path).get("config")
    if path.suffix == ".json":
        return json.loads(path.read_text()).get("config")
    if path.suffix == ".pt":
        return load_checkpoint(path).get("config")
    return None


def _shaping(stage: str, c: dict) -> dict:
    out = {k: c.get(k) for k in SHAPING[stage]}
    for group, keys in VOLATILE.get(stage, {}).items():
        if isinstance(out.get(group), dict):
            out[group] = {k: v for k, v in out[group].items() if k not in keys}
    sim = out.get("sim")
    if isinstance(sim, dict) and isinstance(sim.get("traces"), list):
        out["sim"] = {**sim, "traces": [_in_data(t, c) for t in sim["traces"]]}
    return out


def _in_data(path: Any, c: dict) -> Any:
    """A trace folder inside the study's data folder, named relative to it (``data:<rel>``), so that the same study
    run from another working directory (root=/abs/path rather than cd there) does not read as a changed config."""
    data = (c.get("paths") or {}).get("data")
    if not (isinstance(path, str) and data):
        return path
    try:
        return f"data:{Path(os.path.normpath(path)).relative_to(os.path.normpath(str(data))).as_posix()}"
    except ValueError:
        return path


def status(job: Job, cfg: DictConfig) -> tuple[str, str]:
    """("skip" | "run" | "rerun" | "resume", why) for ``job`` run with the composed ``cfg``."""
    if job.always:
        return "rerun" if job.outputs[0].exists() else "run", "always rebuilt"
    missing = [p for p in job.outputs if not p.exists()]
    if missing:
        if job.stage == "train" and job.extra["last"].exists():
            return "resume", "interrupted run (last.pt without metrics.json)"
        return ("rerun" if len(missing) < len(job.outputs) else "run"), f"no {missing[0].name}"
    for p in job.outputs:
        if p.suffix == ".parquet":
            try:
                read_meta(p)
            except UserError:
                return "rerun", f"{p.name} unreadable"
    newest_in = max((p.stat().st_mtime for p in job.inputs if p.exists()), default=0.0)
    oldest_out = min(p.stat().st_mtime for p in job.outputs)
    if newest_in > oldest_out:
        return "rerun", "older than its inputs"
    if job.config_file is not None and job.stage in SHAPING:
        try:
            stored = stored_config(job.config_file)
        except UserError:
            raise  # a checkpoint that is not plain data: refused, never silently retrained over
        except Exception:  # noqa: BLE001
            return "rerun", f"{job.config_file.name} unreadable"
        if stored is not None:
            want = _shaping(job.stage, OmegaConf.to_container(cfg, resolve=True))
            have = _shaping(job.stage, stored)
            diff = [k for k in want if json.dumps(want[k], sort_keys=True, default=str) !=
                    json.dumps(have.get(k), sort_keys=True, default=str)]
            if diff:
                return "rerun", f"config changed ({', '.join(diff)})"
    return "skip", "complete and valid"
