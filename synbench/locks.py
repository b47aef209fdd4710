"""One process at a time per root (``synbench reproduce``) and per training run (``synbench train``).

A lock is an advisory ``flock`` on a file in the system's temp folder, named after the runs folder it guards (so
the root itself holds no lock file), held for the life of the stage. The
kernel drops it when its holder exits however it exits (killed, crashed, out of memory), so a lock never
outlives its process and never needs clearing by hand. A second holder is refused in one line, naming the lock
file and the holder's pid, before it does any work. (flock is per host: on a shared filesystem two machines'
processes are kept apart only where the filesystem implements it, as NFSv4 and Lustre do.)
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import tempfile
from pathlib import Path
from typing import Iterator

from synbench.errors import UserError


def lock_path(runs: str | Path, name: str) -> Path:
    """The lock file of ``name`` (e.g. ``reproduce``, ``train-ltc-ncp19-s0``) for the runs folder ``runs``."""
    key = hashlib.sha1(str(Path(runs).resolve()).encode()).hexdigest()[:16]
    return Path(tempfile.gettempdir()) / "synbench-locks" / f"{key}-{name}.lock"


@contextlib.contextmanager
def exclusive(path: Path, what: str) -> Iterator[None]:
    """Hold the lock at ``path`` while the block runs; UserError at once if another process holds it."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        raise UserError(f"{path}: cannot create the lock file of {what} ({e.strerror})") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            raise UserError(f"{what} is already running (pid {holder}, lock {path}): wait for it to end") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        os.close(fd)
