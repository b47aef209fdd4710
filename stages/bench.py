"""bench stage: ``synbench bench WHAT`` runs synbench.bench.<WHAT>.run(cfg) and returns its figures."""
from __future__ import annotations

import importlib

from omegaconf import DictConfig

from synbench.errors import UserError

BENCHES = ("cells", "sim", "train", "head", "simulate", "export")


def run(cfg: DictConfig) -> dict:
    what = str(cfg.bench.what)
    if what not in BENCHES:
        raise UserError(f"unknown bench {what!r}; valid: {', '.join(BENCHES)}")
    return importlib.import_module(f"synbench.bench.{what}").run(cfg)
