"""Readers by ``source=`` name. Each module defines ``read(cfg) -> Recording``."""
from __future__ import annotations

import importlib
from typing import Callable

from synbench.data.recording import Recording
from synbench.errors import UserError

#: source name -> module under synbench.data.sources
SOURCES = {"sim": "sim", "udacity": "udacity", "video": "video", "vista": "vista", "ncp_h5": "ncp_h5"}


def get_reader(name: str) -> Callable[..., Recording]:
    if name not in SOURCES:
        raise UserError(f"unknown source {name!r}; valid: {', '.join(sorted(SOURCES))}")
    return importlib.import_module(f"synbench.data.sources.{SOURCES[name]}").read
