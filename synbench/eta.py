"""What the jobs of ``synbench reproduce`` cost on this machine: the seconds each job took, kept per CPU model in
runs/logs/times.json, and the dry run's expectation of a study from them.

A job's expectation is its own last time on this CPU; else the median of its family's (the same stage and network,
any seed: ``train ltc-ncp19``); else the median of its stage's; else unknown (a job kind never run here). The wall
time of a stage run ``n`` jobs at a time is its jobs' sum over ``n``.
"""
from __future__ import annotations

import re
from pathlib import Path
from statistics import median

from synbench.io import machine, read_json_dict, write_json

TIMES = "times.json"


def family(job: str) -> str:
    """``train ltc-ncp19-s3`` -> ``train ltc-ncp19``: the job with its seed dropped."""
    return re.sub(r"-s\d+(?=$|-)", "", job)


def load(logs: Path) -> dict[str, dict]:
    """{job: {"seconds", "jobs_at_once"}} recorded on this CPU model ({} when none, or the file is unreadable)."""
    mine = read_json_dict(Path(logs) / TIMES).get(str(machine()["cpu"]))
    return mine if isinstance(mine, dict) else {}


def record(logs: Path, rows: list[dict], jobs_at_once: int = 1) -> None:
    """Add the rows (reproduce's summary rows) of jobs that ran to this CPU's records."""
    ran = {r["job"]: {"seconds": round(float(r["seconds"]), 2), "jobs_at_once": int(jobs_at_once)}
           for r in rows if r["status"] == "ran"}
    if not ran:
        return
    path = Path(logs) / TIMES
    data = read_json_dict(path)
    data.setdefault(str(machine()["cpu"]), {}).update(ran)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(data, path)


def expected(job: str, stage: str, times: dict[str, dict]) -> tuple[float | None, str]:
    """(seconds, where from) for ``job`` of ``stage``: its own record, its family's or its stage's median, or None."""
    if job in times:
        return float(times[job]["seconds"]), "this job"
    for kind, keep in (("family", lambda k: family(k) == family(job)), ("stage", lambda k: k.split(" ")[0] == stage)):
        s = [float(v["seconds"]) for k, v in times.items() if keep(k)]
        if s:
            return median(s), f"its {kind}"
    return None, "no record"


def wall(stage_seconds: dict[str, list[float]], at_once: dict[str, int]) -> float:
    """Expected wall seconds: per stage the sum of its jobs' seconds over the jobs it runs at once."""
    return sum(sum(s) / max(1, min(at_once.get(st, 1), len(s))) for st, s in stage_seconds.items() if s)
