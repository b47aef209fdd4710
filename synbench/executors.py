"""Where ``synbench reproduce`` runs the jobs of its per-run stages (``reproduce.executor``): an existing engine
that schedules them, behind one small interface; synbench only submits the ready jobs of a stage and waits.

- ``local``: a process pool on this machine (spawned processes, ``reproduce.jobs`` at a time).
- ``ray``: Ray core tasks with ``reproduce.ray.cpus`` CPUs, ``memory_gb`` and one GPU each where ``device`` is a
  CUDA device, on the cluster at ``reproduce.ray.address`` or ``RAY_ADDRESS`` (else a Ray started here for the run).
- ``slurm``: submitit's ``AutoExecutor`` (``reproduce.slurm``: partition, time, CPUs, memory); its ``cluster=local``
  runs each job as a subprocess of this machine and ``debug`` in this process (tests, or a laptop).

Every job's outputs go to the shared ``root`` and are written atomically by its stage; a worker recomputes the job's
status itself when it starts (synbench.jobs.status), so a job submitted again after its worker was lost (node lost,
pre-empted, killed: up to ``reproduce.retries`` times) skips what is done and resumes a training from its last.pt.
"""
from __future__ import annotations

import multiprocessing
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, Callable

from synbench.errors import UserError

EXECUTORS = ("local", "ray", "slurm")
SLURM_CLUSTERS = ("slurm", "local", "debug")      # submitit's executors


class Lost(ConnectionError):
    """The job's worker went away before the job ended (its node, a pre-emption, a kill): submit it again. An
    OSError (ConnectionError), so past its retries the study ends on its one line (synbench.errors.environment_problem)."""


class Engine:
    """submit(fn, *args) -> handle; finished(handles) -> the handles done (waits for at least one); result(h) -> the
    return value (raises the job's error, or :class:`Lost`); close(). ``cpus``: CPU threads each job gets."""

    cpus: int = 1

    def submit(self, fn: Callable, *args) -> Any:
        raise NotImplementedError

    def finished(self, handles: list) -> list:
        raise NotImplementedError

    def result(self, handle) -> Any:
        raise NotImplementedError

    def close(self) -> None:
        pass


class LocalEngine(Engine):
    """``n`` spawned processes of ``cpus`` threads each (no OpenMP or numba state inherited)."""

    def __init__(self, n: int, cpus: int):
        self.n, self.cpus = n, cpus
        self.pool = self._pool()

    def _pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(self.n, mp_context=multiprocessing.get_context("spawn"))

    def submit(self, fn, *args):
        try:
            return self.pool.submit(fn, *args)
        except BrokenProcessPool:       # a worker died (killed, out of memory): the jobs that were on it are Lost
            self.pool.shutdown(wait=False)
            self.pool = self._pool()
            return self.pool.submit(fn, *args)

    def finished(self, handles):
        return list(wait(handles, return_when=FIRST_COMPLETED)[0])

    def result(self, handle):
        try:
            return handle.result()
        except BrokenProcessPool as e:  # its worker process ended without a result: submit it again
            raise Lost(f"a worker process ended abruptly ({e})") from None

    def close(self):
        self.pool.shutdown()


class RayEngine(Engine):
    """Ray tasks; Ray retries a task whose worker died (``max_retries``), never one that raised."""

    def __init__(self, cfg, retries: int, budget: int):
        try:
            import ray
        except ImportError:
            raise UserError("reproduce.executor=ray needs Ray: pip install 'synbench[ray]'") from None
        rc = cfg.reproduce.ray
        self.ray, self.cpus, self.started = ray, int(rc.cpus), False
        if not ray.is_initialized():
            address = rc.address or os.environ.get("RAY_ADDRESS")
            kw = {"address": str(address)} if address else {"num_cpus": budget}   # here: this run's CPU budget
            ray.init(include_dashboard=False, log_to_driver=False, **kw)
            self.started = True
        gpu = str(cfg.device).startswith("cuda")
        self.options = dict(num_cpus=self.cpus, num_gpus=1 if gpu else 0, max_retries=retries,
                            runtime_env={"env_vars": {"OMP_NUM_THREADS": str(self.cpus)}})
        if float(rc.memory_gb) > 0:
            self.options["memory"] = int(float(rc.memory_gb) * 2 ** 30)
        self._remote: dict = {}

    def submit(self, fn, *args):
        task = self._remote.get(fn)
        if task is None:
            task = self._remote[fn] = self.ray.remote(fn).options(**self.options)
        return task.remote(*args)

    def finished(self, handles):
        return self.ray.wait(list(handles), num_returns=1)[0]

    def result(self, handle):
        from ray import exceptions as rx
        try:
            return self.ray.get(handle)
        except rx.RayTaskError as e:          # the job raised: its own error
            raise e.as_instanceof_cause() from None
        except (rx.WorkerCrashedError, rx.NodeDiedError, rx.OwnerDiedError) as e:
            raise Lost(str(e).splitlines()[0]) from None

    def close(self):
        if self.started:
            self.ray.shutdown()


class SubmititEngine(Engine):
    """submitit jobs (SLURM, or its local and debug executors); polled every ``reproduce.slurm.poll_s`` seconds."""

    def __init__(self, cfg, folder: Path):
        try:
            import submitit
        except ImportError:
            raise UserError("reproduce.executor=slurm needs submitit: pip install 'synbench[slurm]'") from None

        sc = cfg.reproduce.slurm
        self.cpus, self.poll = int(sc.cpus), float(sc.poll_s)
        self.ex = submitit.AutoExecutor(folder=str(folder), cluster=str(sc.cluster))
        params = dict(timeout_min=int(sc.timeout_min), cpus_per_task=self.cpus, mem_gb=float(sc.mem_gb),
                      name="synbench")
        if str(cfg.device).startswith("cuda"):
            params["gpus_per_node"] = 1
        if sc.partition:
            params["slurm_partition"] = str(sc.partition)
        self.ex.update_parameters(**params)

    def submit(self, fn, *args):
        env = os.environ.get("OMP_NUM_THREADS")
        os.environ["OMP_NUM_THREADS"] = str(self.cpus)     # a local job's subprocess inherits it
        try:
            return self.ex.submit(fn, *args)
        finally:
            if env is None:
                del os.environ["OMP_NUM_THREADS"]
            else:
                os.environ["OMP_NUM_THREADS"] = env

    def finished(self, handles):
        while True:
            done = [h for h in handles if h.done()]
            if done:
                return done
            time.sleep(self.poll)

    def result(self, handle):
        from submitit.core.utils import FailedJobError, UncompletedJobError
        try:
            return handle.result()
        except FailedJobError as e:           # the job raised: the first line of the remote error
            lines = [x for x in str(e).splitlines() if x.strip()]
            raise RuntimeError(lines[-1] if lines else "the job failed") from None
        except UncompletedJobError:           # killed, pre-empted, timed out, node lost
            raise Lost(f"submitit job {handle.job_id} ended without a result") from None


def make_engine(cfg, budget: int, folder: Path) -> Engine:
    """The cluster engine of ``reproduce.executor`` (ray | slurm); ``budget``: the CPUs of a Ray started here."""
    kind = str(cfg.reproduce.get("executor", "local"))
    if kind == "ray":
        return RayEngine(cfg, int(cfg.reproduce.retries), budget)
    if kind == "slurm":
        return SubmititEngine(cfg, folder)
    raise UserError(f"config key reproduce.executor={kind!r} is not valid; valid: {', '.join(EXECUTORS)}")
