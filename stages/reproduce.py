"""reproduce stage: every stage of the study in order, from nothing to results/report.md.

``synbench reproduce [experiment=smoke|default|replication|lineage|paper] [KEY=VALUE ...]`` runs ingest (summer and
winter), augment, render, wiring, then train / evaluate / simulate / saliency / ssim for each of the
preset's ``networks`` x ``seeds`` (trained on season=all), the cross-simulator step (trace, then vista:
every network and, as job ``vista-references``, the reference drivers in VISTA), the references, then report. Outputs that are already
complete and valid are skipped (synbench.jobs); an interrupted training run is resumed.
Extra overrides (e.g. ``threads=2 train.epochs=3``) reach every job. One progress display on
stderr for the whole run, a summary table at the end.

``reproduce.jobs`` trains several runs at once, each in a process of its own (spawned, so no OpenMP or
numba state is inherited) with ``threads // jobs`` CPU threads: ``threads`` is then the run's whole CPU
budget. A small conv head does not keep two threads busy (the default study on a 2-core AVX2 EPYC: one
run with 2 threads 36 s per epoch; two runs at once with 1 thread each 43-47 s per epoch on a quiet
machine, 1.6x the throughput). A training
run gives the same numbers in a process of its own as in this one at the same thread count. Each such
job writes what it prints to runs/logs/<job>.log; its summary line and, on failure, the log's last
lines reach this console.

For DVC: ``python -m synbench.stages.reproduce STAGE [--params params.yaml] [KEY=VALUE ...]`` runs
one job of dvc.yaml, with the overrides that params.yaml (e.g. written by ``dvc exp run -S ...``
through DVC's Hydra composition) makes to the preset it names.
"""
from __future__ import annotations

import contextlib
import copy
import importlib
import itertools
import os
import sys
import time
import traceback
from pathlib import Path

from omegaconf import DictConfig, OmegaConf
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
from rich.console import Console
from rich.table import Table

from synbench import console, eta
from synbench.config import compose, group_options
from synbench.errors import UserError, environment_problem, one_line
from synbench.executors import Engine, LocalEngine, Lost, make_engine
from synbench.jobs import Job, passthrough_overrides, plan, status, vista_step
from synbench.locks import exclusive, lock_path

#: stages whose jobs reproduce.jobs runs side by side (each writes only its own run folder; measured on 2 cores: two
#: stress jobs on one thread each drove 1.5x the episodes per second of one on two, two simulate jobs 1.51x (the same
#: tables, to the bit), two VISTA jobs 1.67x the car-steps of one whose renderer had both cores)
PARALLEL = ("train", "simulate", "stress", "vista")
#: stages whose jobs a cluster engine runs (reproduce.executor=ray | slurm): every per-run stage the study needs
REMOTE = ("train", "stress", "evaluate", "simulate", "saliency", "ssim")
#: the thread counts a local worker's pools take from its environment: OpenMP's (torch), Mesa llvmpipe's (VISTA)
POOL_THREADS = ("OMP_NUM_THREADS", "LP_NUM_THREADS")
#: stages whose failure does not sink the study (figures, the cross-simulator step): the jobs that need their
#: outputs are not run, every other job runs, and the report says what is missing and why
OPTIONAL = ("render", "wiring", "export", "trace", "vista", "vista-references")
#: the cross-simulator step's stages, skipped together where VISTA cannot run (reproduce.vista.run=auto)
VISTA_STAGES = ("trace", "vista", "vista-references")

MODULES = {"ingest": "ingest", "augment": "augment", "render": "render", "wiring": "wiring", "train": "train",
           "export": "export",
           "evaluate": "evaluate", "simulate": "simulate", "stress": "stress", "trace": "export_trace",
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
    if bool(cfg.reproduce.dry_run):
        return _run(cfg)
    with exclusive(lock_path(cfg.paths.runs, "reproduce"), f"synbench reproduce on {cfg.paths.runs}"):
        return _run(cfg)


def _run(cfg: DictConfig) -> dict:
    exp = experiment_of(cfg)
    passthrough = passthrough_overrides(cfg, compose([f"experiment={exp}"]))
    jobs = plan(cfg)
    make = Composer(exp, passthrough)
    no_vista = vista_unavailable(cfg, jobs)
    if no_vista:
        console.err.print(f"[yellow]reproduce[/]: the VISTA step is skipped: {no_vista}", soft_wrap=True)
    no_export = export_unavailable(jobs)
    if no_export:
        console.err.print(f"[yellow]reproduce[/]: the ONNX exports are skipped: {no_export}", soft_wrap=True)
    if bool(cfg.reproduce.dry_run):
        return _dry_run(jobs, make, no_vista, no_export, cfg)
    n_jobs = jobs_of(cfg, jobs, make, measure=True)
    logs = Path(cfg.paths.runs) / "logs"
    rows: list[dict] = []
    lost: dict[Path, str] = {}      # an output of a job that failed or did not run -> which job, and why
    # what the report lacks and why (report.notes): the steps skipped here, then the optional jobs that failed
    notes = ([f"the cross-simulator step (trace, vista): VISTA cannot run here: {no_vista}"] if no_vista else []) + \
        ([f"the ONNX exports (runs/<run>/policy.onnx): {no_export}"] if no_export else [])
    t_all = time.perf_counter()
    tick = _clock(cfg, jobs, make, no_vista, no_export, logs, n_jobs)
    columns = (SpinnerColumn(), TextColumn("[bold]reproduce[/] {task.description}"), BarColumn(),
               MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("{task.fields[left]}"))
    error: tuple[Job, BaseException, str] | None = None     # the first failed job that the study needs
    remote = str(cfg.reproduce.executor) != "local"
    engine: list[Engine] = []      # the cluster engine, started for the first batch that needs it
    with Progress(*columns, console=console.err, disable=not bool(cfg.reproduce.progress)) as bar, \
            contextlib.ExitStack() as stack:
        stack.callback(lambda: [e.close() for e in engine])
        task = bar.add_task("", total=len(jobs), left=tick(None))
        i = 0
        while i < len(jobs):
            job = jobs[i]
            need = [p for p in job.inputs if p in lost]
            skip = (("not run", "an earlier job failed") if error is not None else
                    ("skipped", f"VISTA cannot run here: {no_vista}") if no_vista and job.stage in VISTA_STAGES else
                    ("skipped", no_export) if no_export and job.stage == "export" else
                    ("not run", f"needs {need[0].name} from {lost[need[0]]}") if need else None)
            if skip is not None:
                rows.append({"job": job.name, "status": skip[0], "seconds": 0.0, "why": skip[1]})
                lost.update({p: lost[need[0]] if need else f"{job.name}, which did not run" for p in job.outputs})
                bar.update(task, advance=1, left=tick(job.name))
                i += 1
                continue
            cluster = remote and job.stage in REMOTE     # VISTA's jobs stay on this machine, which has VISTA
            if cluster or (job.stage in PARALLEL and n_jobs > 1):
                batch = list(itertools.takewhile(lambda j: j.stage == job.stage and not set(j.inputs) & set(lost),
                                                 jobs[i:]))
                if cluster and not engine:
                    engine.append(make_engine(cfg, cpu_budget(int(cfg.threads)), logs / "submitit"))
                optional = job.stage in OPTIONAL
                failed = _run_parallel(batch, make, n_jobs, int(cfg.threads), logs, rows,
                                       lambda name: bar.update(task, advance=1, left=tick(name)),
                                       lambda text: bar.update(task, description=text),
                                       engine[0] if cluster else None, int(cfg.reproduce.retries), keep_going=optional)
                for fjob, _, why in failed if optional else ():   # as the serial path: noted, the study goes on
                    lost.update({p: f"{fjob.name}, which failed" for p in fjob.outputs})
                    notes.append(f"{fjob.name} failed: {why}")
                error = (failed[0] if failed and not optional else None) or error
                i += len(batch)
                continue
            bar.update(task, description=job.name)
            t0 = time.perf_counter()
            try:
                c = make(job)
                if job.stage == "report":
                    c.report.notes = [*c.report.notes, *notes]
                mode, why = status(job, c)
                if mode != "skip":
                    mode, why = _execute(job, c, mode, why)
            except BaseException as e:  # noqa: BLE001 - summarised, then re-raised below unless optional
                if isinstance(e, KeyboardInterrupt):
                    raise
                mode, why = "failed", _failure(job, e, logs)
                lost.update({p: f"{job.name}, which failed" for p in job.outputs})
                if job.stage in OPTIONAL:
                    notes.append(f"{job.name} failed: {why}")
                    console.err.print(f"[red]{job.name} failed[/] (optional: the study goes on without it): {why}",
                                      soft_wrap=True, highlight=False)
                else:
                    error = (job, e, why)
            rows.append(_row(job, mode, why, time.perf_counter() - t0))
            eta.record(logs, rows[-1:])
            bar.update(task, advance=1, left=tick(job.name))
            i += 1
    wall = time.perf_counter() - t_all
    _print_summary(rows, wall, exp)
    if error is not None:
        job, e, why = error
        if isinstance(e, UserError) or environment_problem(e):
            raise UserError(f"{job.name} failed: {why}") from None
        raise e
    res = Path(cfg.paths.results)
    return {"experiment": exp, "wall_s": wall, "jobs": rows, "ran": sum(r["status"] == "ran" for r in rows),
            "skipped": sum(r["status"] == "skipped" for r in rows), "report": str(res / "report.md"),
            "passthrough": passthrough, "failed_optional": notes}


def vista_unavailable(cfg: DictConfig, jobs: list[Job]) -> str | None:
    """Why the VISTA jobs of ``jobs`` cannot run on this machine (synbench.sim.vista_adapter.vista_missing), or
    None when they can or there are none; found out before any job runs. reproduce.vista.run=true makes it an
    error (exit 2, before any training)."""
    if not any(j.stage in ("vista", "vista-references") for j in jobs):
        return None
    from synbench.sim.vista_adapter import vista_missing

    why = vista_missing()
    if why and vista_step(cfg)[0] == "true":
        raise UserError(f"reproduce.vista.run=true but VISTA cannot run here: {why}")
    return why


def export_unavailable(jobs: list[Job]) -> str | None:
    """Why the export jobs of ``jobs`` cannot run here (the export extra is not installed), or None."""
    if not any(j.stage == "export" for j in jobs):
        return None
    from synbench.export import missing_extra

    return missing_extra()


def _failure(job: Job, e: BaseException, logs: Path) -> str:
    """One line for the summary: the error, and the log file that holds its traceback (not for a UserError,
    whose line is the whole story)."""
    why = one_line(e)
    if isinstance(e, UserError):
        return why
    try:
        logs.mkdir(parents=True, exist_ok=True)
        log = logs / f"{job.name.replace(' ', '-')}.log"
        log.write_text("".join(traceback.format_exception(e)), encoding="utf-8")
        return f"{why} (traceback: {log})"
    except OSError:   # e.g. the disk that is full: the line alone
        return why


def cpu_budget(threads: int) -> int:
    """CPU threads the run may use: ``threads``, or every core this process may run on when it is 0."""
    if threads > 0:
        return threads
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def jobs_of(cfg: DictConfig, jobs: list[Job] | None = None, make: Composer | None = None,
            measure: bool = False) -> int:
    """reproduce.jobs as a count. auto, on this machine: the count synbench.schedule measured (or, with ``measure``,
    measures now) for the plan's first training and the CPU budget (``threads``; 0: every core); without a
    measurement (a dry run on a new machine, or no training in ``jobs``), one job per thread of the budget."""
    value = str(cfg.reproduce.get("jobs", 1))
    if value != "auto":
        if not value.isdigit() or int(value) < 1:
            raise UserError(f"config key reproduce.jobs={value!r}: auto or a whole number >= 1")
        return int(value)
    budget = cpu_budget(int(cfg.threads))
    train = next((j for j in jobs or [] if j.stage == "train"), None)
    if budget <= 1 or train is None or make is None or str(cfg.reproduce.executor) != "local":
        return budget
    from synbench.bench.train import input_size
    from synbench.schedule import jobs_auto
    c = make(train)
    will_train = any(status(j, make(j))[0] != "skip" for j in jobs if j.stage == "train")
    k, why = jobs_auto(OmegaConf.to_container(c, resolve=True), input_size(c)[0], budget,
                       Path(cfg.paths.runs) / "logs", may_measure=measure and will_train,
                       log=lambda text: console.err.print(f"[bold]reproduce[/]: {text}", soft_wrap=True))
    console.err.print(f"[bold]reproduce[/]: {why}", soft_wrap=True)
    return budget if k is None else k


def _execute(job: Job, c: DictConfig, mode: str, why: str) -> tuple[str, str]:
    """Run one job's stage with overwrite / resume set from its status; (mode, why) for the summary."""
    c.overwrite = mode == "rerun"
    c.resume = mode == "resume"
    out = importlib.import_module(f"synbench.stages.{MODULES[job.stage]}").run(c)
    if isinstance(out, dict) and out.get("skipped"):   # e.g. vista with VISTA not importable
        return "skip", str(out.get("reason", "skipped by the stage"))
    return mode, why


def _row(job: Job, mode: str, why: str, seconds: float) -> dict:
    return {"job": job.name, "status": {"skip": "skipped"}.get(mode, mode if mode == "failed" else "ran"),
            "seconds": seconds, "why": why}


def _child(job: Job, cfg: dict, threads: int, log: str) -> tuple[str, str, float]:
    """One job on a worker: ``threads`` CPU threads, everything it prints into ``log``. It finds the job's status
    itself (synbench.jobs.status), so a job submitted again after its worker was lost resumes or skips."""
    from synbench.seeding import set_threads

    c = OmegaConf.create(cfg)
    c.threads = threads
    set_threads(threads)
    t0 = time.perf_counter()
    saved = console.out, console.err
    with open(log, "a", encoding="utf-8") as f, contextlib.redirect_stdout(f), contextlib.redirect_stderr(f):
        console.out, console.err = (Console(file=f, width=120, soft_wrap=True) for _ in range(2))
        try:
            mode, why = status(job, c)
            if mode != "skip":
                mode, why = _execute(job, c, mode, why)
        except UserError as e:     # what the CLI would print, so the log ends with it
            print(f"error: {e}", flush=True)
            raise
        except BaseException:
            traceback.print_exc()
            raise
        finally:
            console.out, console.err = saved      # a job run in this process (submitit's debug executor)
    return mode, why, time.perf_counter() - t0


def _run_parallel(batch: list[Job], make: Composer, n_jobs: int, threads: int, logs: Path, rows: list[dict],
                  advance, describe, engine: Engine | None = None, retries: int = 0,
                  keep_going: bool = False) -> list[tuple[Job, BaseException, str]]:
    """The jobs of one stage on ``engine`` (a cluster's: every ready job submitted at once, its scheduler runs
    them), or without one up to n_jobs at a time in spawned processes of max(1, threads // n_jobs) threads (OpenMP's
    and Mesa's llvmpipe renderer's); rows appended in the batch's order; advance(job name) when a job is done,
    describe(text) for the progress line. A job whose worker was lost is submitted again, up to ``retries`` times.
    Returns the failures as (job, error, one line naming its log): after the first, the jobs not yet started are not
    run (those running finish, their outputs are atomic or resumable), unless ``keep_going`` (an optional stage)."""
    todo, done, failures = [], {}, []
    for job in batch:
        c = make(job)
        mode, why = status(job, c)
        if mode == "skip":
            done[job.name] = _row(job, mode, why, 0.0)
            advance(job.name)
        else:
            todo.append((job, OmegaConf.to_container(c, resolve=True)))
    if not todo:
        rows.extend(done[j.name] for j in batch)
        return failures
    logs.mkdir(parents=True, exist_ok=True)
    env = {k: os.environ.get(k) for k in POOL_THREADS}
    if engine is None:
        n = min(n_jobs, len(todo))
        each = max(1, cpu_budget(threads) // n)
        os.environ.update({k: str(each) for k in POOL_THREADS})   # the workers' pools are sized when they start
        eng = LocalEngine(n, each)
    else:
        n, each, eng = len(todo), engine.cpus, engine
    where = "" if engine is None else f" on {type(engine).__name__.removesuffix('Engine').lower()}"
    describe(f"{batch[0].stage}: {len(todo)} jobs{where}, {n} at a time, {each} thread(s) each")
    tries = {job.name: 0 for job, _ in todo}
    try:
        pending = {}
        queue = list(todo)
        while queue or pending:
            stop = bool(failures) and not keep_going
            while queue and len(pending) < n and not stop:
                job, c = queue.pop(0)
                log = logs / f"{job.name.replace(' ', '-')}.log"
                if tries[job.name] == 0:
                    log.write_text("", encoding="utf-8")
                pending[eng.submit(_child, job, c, each, str(log))] = (job, c, log)
            if stop:
                for job, _ in queue:
                    done[job.name] = {"job": job.name, "status": "not run", "seconds": 0.0,
                                      "why": "an earlier job failed"}
                queue = []
            if not pending:
                break
            for fut in eng.finished(list(pending)):
                job, c, log = pending.pop(fut)
                try:
                    mode, why, seconds = eng.result(fut)
                    if tries[job.name]:
                        why = f"{why}; submitted {tries[job.name] + 1} times (worker lost)"
                    done[job.name] = _row(job, mode, why, seconds)
                    console.err.print(f"{job.name}: {done[job.name]['status']} in {seconds:.0f} s (log {log})",
                                      soft_wrap=True)
                except Lost as e:
                    if tries[job.name] < retries:
                        tries[job.name] += 1
                        console.err.print(f"[yellow]{job.name}[/]: its worker was lost ({e}); submitted again "
                                          f"({tries[job.name]} of {retries})", soft_wrap=True, highlight=False)
                        queue.insert(0, (job, c))
                        continue
                    failures.append((job, e, f"worker lost {retries + 1} times: {e} (log {log})"))
                    done[job.name] = _row(job, "failed", failures[-1][2], 0.0)
                except BaseException as e:  # noqa: BLE001 - summarised, then re-raised by run()
                    why = f"{one_line(e)} (log {log})"
                    failures.append((job, e, why))
                    done[job.name] = _row(job, "failed", why, 0.0)
                    console.err.print(f"[red]{job.name} failed[/]: {why}", soft_wrap=True, highlight=False)
                    if not (isinstance(e, UserError) or environment_problem(e)):   # a bug: its traceback
                        tail = log.read_text(errors="replace").splitlines()[-15:] if log.exists() else []
                        console.err.print("\n".join(tail), soft_wrap=True, markup=False, highlight=False)
                advance(job.name)
    finally:
        eta.record(logs, list(done.values()), n)
        if engine is None:
            eng.close()
            for k, v in env.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
    rows.extend(done[j.name] for j in batch)
    return failures


def _forecast(jobs: list[Job], make: Composer, no_vista: str | None, no_export: str | None,
              times: dict) -> tuple[list[dict], dict[str, list[float]], list[str], set[str]]:
    """What would run: a job runs if its own outputs are not valid or if a job it reads from runs; the VISTA
    step's jobs are skipped where VISTA cannot run (``no_vista``: why), the exports without their extra. Returns
    the rows (a job that would run with its expected seconds from ``times``, synbench.eta), the expected seconds
    per stage, the jobs that would run without a record, and the names of the jobs that would run."""
    producers = {p: j.name for j in jobs for p in j.outputs}
    will: set[str] = set()
    rows, per_stage, unknown = [], {}, []
    for job in jobs:
        if (no_vista and job.stage in VISTA_STAGES) or (no_export and job.stage == "export"):
            why = f"VISTA cannot run here: {no_vista}" if job.stage in VISTA_STAGES else no_export
            rows.append({"job": job.name, "status": "would skip", "seconds": 0.0, "why": why})
            continue
        mode, why = status(job, make(job))
        up = sorted({producers[p] for p in job.inputs if producers.get(p) in will})
        if mode == "skip" and up:
            mode, why = "rerun", f"after {up[0]}"
        seconds = 0.0
        if mode != "skip":
            will.add(job.name)
            s, source = eta.expected(job.name, job.stage, times)
            if s is None:
                unknown.append(job.name)
            else:
                seconds, why = s, f"{why}; expected from {source}"
                per_stage.setdefault(job.stage, []).append(s)
        rows.append({"job": job.name, "status": "would skip" if mode == "skip" else f"would {mode}", "seconds": seconds,
                     "why": why})
    return rows, per_stage, unknown, will


def _at_once(cfg: DictConfig, n_jobs: int) -> dict[str, int]:
    """Jobs run at once per stage, as far as this machine decides it (on a cluster its engine does: none)."""
    local = str(cfg.reproduce.executor) == "local"
    return {st: n_jobs for st in PARALLEL if local or st not in REMOTE}


def _dry_run(jobs: list[Job], make: Composer, no_vista: str | None, no_export: str | None, cfg: DictConfig) -> dict:
    """The dry run: :func:`_forecast`'s table, and the study's expected wall time on this machine."""
    rows, per_stage, unknown, will = _forecast(jobs, make, no_vista, no_export,
                                               eta.load(Path(cfg.paths.runs) / "logs"))
    at_once = _at_once(cfg, jobs_of(cfg, jobs, make))
    total = eta.wall(per_stage, at_once)
    _print_summary(rows, total, "dry run: expected")
    known = len(will) - len(unknown)
    console.out.print(f"expected: {_hms(total)} for the {known} of {len(will)} jobs that would run with a record on "
                      f"this CPU (runs/logs/{eta.TIMES})" + (f"; {len(unknown)} without one (a job kind never run "
                                                              f"here: {unknown[0]}, ...)" if unknown else "")
                      + ("" if at_once else "; on a cluster: the jobs' sum, before the engine runs them side by side"),
                      soft_wrap=True)
    return {"dry_run": True, "jobs": rows, "would_run": len(will), "expected_s": total, "unknown": unknown}


def _clock(cfg: DictConfig, jobs: list[Job], make: Composer, no_vista: str | None, no_export: str | None,
           logs: Path, n_jobs: int):
    """tick(job name or None) -> the progress line's "time left" after that job is done: the forecast's expected
    seconds (synbench.eta) of the jobs not yet done, a stage run n at a time counting 1/n of each; "" without
    records, "at least" where some jobs that will run have none."""
    times = eta.load(logs) if bool(cfg.reproduce.progress) else {}
    if not times:
        return lambda name: ""
    rows, _, unknown, _ = _forecast(jobs, make, no_vista, no_export, times)
    at_once, stage = _at_once(cfg, n_jobs), {j.name: j.stage for j in jobs}
    share = {r["job"]: r["seconds"] / max(1, at_once.get(stage[r["job"]], 1)) for r in rows}
    left = [sum(share.values())]

    def tick(name: str | None) -> str:
        if name is not None:
            left[0] = max(0.0, left[0] - share.pop(name, 0.0))
        return f"{'>= ' if unknown else '~'}{_hms(left[0])} left"
    return tick


def _hms(seconds: float) -> str:
    h, m = divmod(int(round(seconds)) // 60, 60)
    return f"{h} h {m:02d} min" if h else f"{m} min {int(round(seconds)) % 60:02d} s"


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
        from synbench.jobs import vista_overrides, vista_references_overrides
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
