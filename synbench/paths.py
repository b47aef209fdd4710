"""Where artifacts live, from the config alone (so stages find each other's outputs by files)."""
from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig


def dataset_dir(cfg: DictConfig, name: str | None = None) -> Path:
    """data/<name>/ holding frames.parquet and episodes.parquet."""
    return Path(cfg.paths.data) / (name or dataset_name(cfg))


def dataset_name(cfg: DictConfig) -> str:
    """data.name if set, else <source>-<season> for roadsim (sim-summer) and <source>-<recording name>
    for real recordings (udacity-track1), whose season is not a choice of ours."""
    if cfg.data.get("name"):
        return str(cfg.data.name)
    if str(cfg.source) != "sim" and cfg.get("path"):
        return f"{cfg.source}-{Path(str(cfg.path)).stem}"
    return f"{cfg.source}-{cfg.season}"


def run_dir(cfg: DictConfig, run_name: str | None = None) -> Path:
    """runs/<run_name>/ of a training run (checkpoint.pt, history.parquet, simulate/, saliency/)."""
    return Path(cfg.paths.runs) / (run_name or str(cfg.run_name))


def checkpoint_path(cfg: DictConfig) -> Path:
    """cfg.checkpoint if given, else runs/<run_name>/checkpoint.pt."""
    return Path(cfg.checkpoint) if cfg.get("checkpoint") else run_dir(cfg) / "checkpoint.pt"
