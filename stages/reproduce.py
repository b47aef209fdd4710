"""reproduce stage: every stage of the study in order, from nothing to results/report.md.

``synbench reproduce [experiment=smoke|default|paper] [KEY=VALUE ...]`` runs ingest (summer and
winter), augment, render, wiring, then train / evaluate / simulate / saliency / ssim for each of the
preset's ``networks`` x ``seeds`` (trained on season=all), the cross-simulator step (trace, then vista:
every network and, as job ``vista-references``, the reference drivers in VISTA), the references, then report. Outputs that are already
complete and valid are skipped (synbench.jobs); an interrupted training run is resumed.
Extra overrides (e.g. ``threads=2 train.epochs=3``) reach every job. One progress display on
stderr for the whole run, a summary table at the end.

For DVC: ``python -m synbench.stages.reproduce STAGE [--params params.yaml] [KEY=VALUE ...]`` runs
one job of dvc.yaml, with the overrides that params.yaml (e.g. written by ``dvc exp run -S ...``
through DVC's Hydra composition) makes to the preset it names.
"""
from __future__ import annotations

import copy
import importlib
import sys
import time
from pathlib import Path

from omegaconf import DictConfig, OmegaConf
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from synbench import console
from synbench.config import compose, group_options
from synbench.errors import UserError
from synbench.jobs import Job, passthrough_overrides, plan, status

MODULES = {"ingest": "ingest", "augment": "augment", "render": "render", "wiring": "wiring", "train": "train",
           "evaluate": "evaluate", "simulate": "simulate", "trace": "export_trace",
           "vista": "vista", "vista-references": "references", "references": "references", "saliency": "saliency", "ssim": "ssim", "report": "report"}


def experiment_of(cfg: DictConfig) -> str:
    exp = str(cfg.get("experiment_name", "default"))
    if exp not in group_options("experiment"):
        raise UserError(f"config key experiment_name={exp!r} names no preset; valid: {', '.join(group_options('experiment'))}")
    return exp


class Composer:
    """compose() per distinct override set (a compose costs ~1 s), copied per job."""

    def __init__(self, exp: str, passthrough: list[str]):
        self.head = [f"experiment={exp}", *passthrough]
        self.cache: dict[tuple[str, ...], DictConfig] = {}

    def __call__(self, job: Job) -> DictConfig:
        key = tuple(job.overrides)
        if key not in self.cache:
            self.cache[key] = compose([*self.head, *key])
        cfg = copy.deepcopy(self.cache[key])
        cfg.train.progress = False   # one live display at a time: ours (a plain leaf, no interpolation)
        return cfg


def run(cfg: DictConfig) -> dict:
    exp = experiment_of(cfg)
    passthrough = passthrough_overrides(cfg, compose([f"experiment={exp}"]))
    jobs = plan(cfg)
    make = Composer(exp, passthrough)
    if bool(cfg.reproduce.dry_run):
        return _dry_run(jobs, make)
    rows: list[dict] = []
    t_all = time.perf_counter()
    columns = (SpinnerColumn(), TextColumn("[bold]reproduce[/] {task.description}"), BarColumn(),
               MofNCompleteColumn(), TimeElapsedColumn())
    error: BaseException | None = None
    with Progress(*columns, console=console.err, disable=not bool(cfg.reproduce.progress)) as bar:
        task = bar.add_task("", total=len(jobs))
        for i, job in enumerate(jobs):
            bar.update(task, description=job.name)
            if error is not None:
                rows.append({"job": job.name, "status": "not run", "seconds": 0.0, "why": "an earlier job failed"})
                continue
            t0 = time.perf_counter()
            try:
                c = make(job)
                mode, why = status(job, c)
                if mode != "skip":
                    c.overwrite = mode == "rerun"
                    c.resume = mode == "resume"
                    out = importlib.import_module(f"synbench.stages.{MODULES[job.stage]}").run(c)
                    if isinstance(out, dict) and out.get("skipped"):   # e.g. vista with VISTA not importable
                        mode, why = "skip", str(out.get("reason", "skipped by the stage"))
            except BaseException as e:  # noqa: BLE001 - summarised, then re-raised below
                error = e
                mode, why = "failed", f"{type(e).__name__}: {e}"
            rows.append({"job": job.name, "status": {"skip": "skipped"}.get(mode, mode if mode == "failed" else "ran"),
                         "seconds": time.perf_counter() - t0, "why": why})
            bar.advance(task)
    wall = time.perf_counter() - t_all
    _print_summary(rows, wall, exp)
    if error is not None:
        raise error
    res = Path(cfg.paths.results)
    return {"experiment": exp, "wall_s": wall, "jobs": rows, "ran": sum(r["status"] == "ran" for r in rows),
            "skipped": sum(r["status"] == "skipped" for r in rows), "report": str(res / "report.md"),
            "passthrough": passthrough}


def _dry_run(jobs: list[Job], make: Composer) -> dict:
    """What would run: a job runs if its own outputs are not valid or if a job it reads from runs."""
    producers = {p: j.name for j in jobs for p in j.outputs}
    will: set[str] = set()
    rows = []
    for job in jobs:
        mode, why = status(job, make(job))
        up = sorted({producers[p] for p in job.inputs if producers.get(p) in will})
        if mode == "skip" and up:
            mode, why = "rerun", f"after {up[0]}"
        if mode != "skip":
            will.add(job.name)
        rows.append({"job": job.name, "status": "would skip" if mode == "skip" else f"would {mode}", "seconds": 0.0, "why": why})
    _print_summary(rows, 0.0, "dry run")
    return {"dry_run": True, "jobs": rows, "would_run": len(will)}


def _print_summary(rows: list[dict], wall: float, exp: str) -> None:
    t = Table(title=f"synbench reproduce ({exp}): {len(rows)} jobs in {wall:.1f} s")
    for col in ("job", "status", "s", "why"):
        t.add_column(col, justify="right" if col == "s" else "left")
    for r in rows:
        colour = {"ran": "green", "skipped": "dim", "failed": "red"}.get(r["status"], "")
        t.add_row(r["job"], f"[{colour}]{r['status']}[/]" if colour else r["status"], f"{r['seconds']:.1f}", r["why"])
    console.out.print(t)


# ------------------------------------------------------------------------------ dvc.yaml jobs
def write_params(overrides: list[str], path: Path = Path("params.yaml")) -> Path:
    """Write the composed config of ``overrides`` (e.g. experiment=default) as dvc.yaml's params file."""
    from synbench.io import atomic_path

    cfg = compose(overrides)
    with atomic_path(path) as tmp:
        tmp.write_text("# generated by `python -m synbench.stages.reproduce params " + " ".join(overrides)
                       + "`: the composed config (conf/) that dvc.yaml reads\n" + OmegaConf.to_yaml(cfg, resolve=True))
    console.err.print(f"[green]wrote[/] {path}")
    return path


def dvc_job(argv: list[str]) -> int:
    """``STAGE [--params FILE] [KEY=VALUE ...]``: run one stage as dvc.yaml lists it (always fresh:
    DVC has removed the outputs it will rebuild). ``params [KEY=VALUE ...]`` writes params.yaml."""
    from synbench.seeding import set_threads

    if argv and argv[0] == "params":
        write_params(argv[1:])
        return 0
    if not argv or argv[0] not in MODULES:
        raise UserError(f"usage: python -m synbench.stages.reproduce STAGE [--params FILE] [KEY=VALUE ...]; "
                        f"STAGE one of params, {', '.join(MODULES)}")
    stage, rest = argv[0], argv[1:]
    params = None
    if "--params" in rest:
        i = rest.index("--params")
        params = Path(rest[i + 1]) if i + 1 < len(rest) else None
        rest = rest[:i] + rest[i + 2:]
    head: list[str] = []
    if params is not None and params.exists():
        given = OmegaConf.load(params)
        exp = str(given.get("experiment_name", "default"))
        head = [f"experiment={exp}", *passthrough_overrides(OmegaConf.to_container(given, resolve=True),
                                                             compose([f"experiment={exp}"]))]
    if stage in ("trace", "vista", "vista-references"):   # the job's own overrides, from params.yaml's reproduce.vista
        from synbench.jobs import vista_overrides, vista_references_overrides, vista_step
        full = OmegaConf.to_container(given if params is not None and params.exists() else compose(head), resolve=True)
        mode, _, seasons = vista_step(full)
        if not seasons:
            raise UserError("reproduce.vista is off (run=false or seasons=[]): no trace / vista job to run")
        head += ([f"season={seasons[0]}", "data.trace.split=val"] if stage == "trace"
                 else list(vista_overrides(full, seasons[0], mode)) if stage == "vista"
                 else list(vista_references_overrides(full, seasons[0], mode)))
    cfg = compose([*head, *rest, "overwrite=true"])
    set_threads(int(cfg.threads))
    importlib.import_module(f"synbench.stages.{MODULES[stage]}").run(cfg)
    return 0


if __name__ == "__main__":
    try:
        sys.exit(dvc_job(sys.argv[1:]))
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
