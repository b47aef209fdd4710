"""Find and read the artifacts of every (network, seed) run of an experiment, for the report.

Nothing here computes a statistic: it only gathers what train, evaluate, simulate and ssim wrote
(see CONTRIBUTING.md, "Artifacts"), so that a missing or unreadable artifact shows as a gap in a
table ("—") and a "cannot tell" claim, never as a number.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
from omegaconf import DictConfig

from synbench.errors import UserError
from synbench.io import load_checkpoint, read_meta, read_parquet
from synbench.networks import network_id, networks_of, run_name, seeds_of


@dataclass
class RunData:
    """What one training run left behind; None where an artifact is missing."""
    net: str
    seed: int
    dir: Path
    counts: dict | None = None
    history: pd.DataFrame | None = None
    evaluate: pd.DataFrame | None = None
    predictions: pd.DataFrame | None = None   # predictions.parquet (evaluate): true and predicted label per frame
    episodes: pd.DataFrame | None = None      # simulate/episodes.parquet
    conditions: pd.DataFrame | None = None    # simulate/conditions.parquet
    vista_episodes: pd.DataFrame | None = None  # simulate-vista/episodes.parquet (sim=vista on exported traces)
    ssim: pd.DataFrame | None = None          # saliency/ssim.parquet
    stress: pd.DataFrame | None = None        # stress/episodes.parquet (severity ladders, unseen looks)
    problems: list[str] = field(default_factory=list)
    #: per stage (train, simulate), the provenance its outputs recorded (synbench.io.provenance, plus the head's
    #: precision path ``head_path`` where the stage records it); a stage without outputs is absent
    provenance: dict[str, dict] = field(default_factory=dict)


def _maybe(path: Path, problems: list[str]) -> pd.DataFrame | None:
    if not path.exists():
        return None
    try:
        return read_parquet(path)
    except UserError as e:  # unreadable: reported in the report's notes, not fatal
        problems.append(str(e))
        return None


def _counts(run_dir: Path, prov: dict | None = None) -> dict | None:
    """Table I counts from the run's checkpoint.pt; None without one. A checkpoint that is not plain
    data is a UserError (the report refuses rather than quietly leaving a gap). ``prov``: gets the
    training's provenance (the checkpoint's versions, metrics.json's head path) as prov["train"]."""
    ckpt = run_dir / "checkpoint.pt"
    if not ckpt.exists():
        return None
    obj = load_checkpoint(ckpt)
    if prov is not None:
        metrics = run_dir / "metrics.json"
        try:
            head = json.loads(metrics.read_text()).get("head_path") if metrics.exists() else None
        except (OSError, ValueError):
            head = None
        prov["train"] = {**dict(obj.get("versions") or {}), "head_path": head}
    return dict(obj["counts"]) if "counts" in obj else None


def _sim_provenance(path: Path, prov: dict, stage: str) -> None:
    """prov[stage] = the provenance simulate stored with ``path`` (episodes.parquet), where it exists."""
    if path.exists():
        try:
            meta = read_meta(path)
        except UserError:
            return    # unreadable: _maybe has named it among the run's problems
        prov[stage] = {k: v for k, v in meta.items() if k != "config"}


def load_run(runs_root: Path, model: str, wiring: str, size: int, seed: int) -> RunData:
    d = Path(runs_root) / run_name(model, wiring, size, seed)
    r = RunData(network_id(model, wiring, size), seed, d)
    r.counts = _counts(d, r.provenance)
    r.history = _maybe(d / "history.parquet", r.problems)
    r.evaluate = _maybe(d / "evaluate.parquet", r.problems)
    r.predictions = _maybe(d / "predictions.parquet", r.problems)
    r.episodes = _maybe(d / "simulate" / "episodes.parquet", r.problems)
    r.conditions = _maybe(d / "simulate" / "conditions.parquet", r.problems)
    r.vista_episodes = _maybe(d / "simulate-vista" / "episodes.parquet", r.problems)
    r.ssim = _maybe(d / "saliency" / "ssim.parquet", r.problems)
    r.stress = _maybe(d / "stress" / "episodes.parquet", r.problems)
    _sim_provenance(d / "simulate" / "episodes.parquet", r.provenance, "simulate")
    _sim_provenance(d / "simulate-vista" / "episodes.parquet", r.provenance, "vista")
    _sim_provenance(d / "stress" / "episodes.parquet", r.provenance, "stress")
    return r


def load_experiment(cfg: DictConfig) -> dict[str, list[RunData]]:
    """{network id: [RunData per seed]} in the preset's network order."""
    out: dict[str, list[RunData]] = {}
    for n in networks_of(cfg):
        net = network_id(**n)
        out[net] = [load_run(Path(cfg.paths.runs), n["model"], n["wiring"], n["size"], s) for s in seeds_of(cfg)]
    return out


def load_holdout(cfg: DictConfig) -> tuple[str | None, dict[str, list[RunData]]]:
    """(reproduce.holdout's season, {network id: [RunData per seed]}) of the season hold-out runs
    (runs/<run>-<season>only/: trained on that season alone; their stress ladders in the other); ({}) without."""
    from synbench.jobs import holdout_of, holdout_run
    season = holdout_of(cfg)
    out: dict[str, list[RunData]] = {}
    if season is None:
        return None, out
    for n in networks_of(cfg):
        runs = []
        for s in seeds_of(cfg):
            d = Path(cfg.paths.runs) / holdout_run(n, s, season)
            r = RunData(network_id(**n), int(s), d)
            r.stress = _maybe(d / "stress" / "episodes.parquet", r.problems)
            runs.append(r)
        out[network_id(**n)] = runs
    return season, out


def load_references(cfg: DictConfig) -> dict[str, list[RunData]]:
    """{"reference-<kind>": [RunData per seed]} of the references stage's outputs that exist: roadsim's
    (runs/references/<kind>-s<seed>/simulate/) as episodes and conditions, VISTA's
    (runs/references-vista/<kind>-s<seed>/simulate-vista/) as vista_episodes."""
    out: dict[str, list[RunData]] = {}
    for kind in cfg.simulate.get("references") or []:
        runs = []
        for s in seeds_of(cfg):
            d = Path(cfg.paths.runs) / "references" / f"{kind}-s{int(s)}"
            r = RunData(f"reference-{kind}", int(s), d)
            r.episodes = _maybe(d / "simulate" / "episodes.parquet", r.problems)
            r.conditions = _maybe(d / "simulate" / "conditions.parquet", r.problems)
            v = Path(cfg.paths.runs) / "references-vista" / f"{kind}-s{int(s)}" / "simulate-vista" / "episodes.parquet"
            r.vista_episodes = _maybe(v, r.problems)
            runs.append(r)
        if any(r.episodes is not None or r.vista_episodes is not None for r in runs):
            out[f"reference-{kind}"] = runs
    return out


def built_counts(model: str, wiring: str, size: int) -> dict | None:
    """Table I counts from the neurons wing's build_network (no training needed); None if unavailable.

    Reads conf/model/<model>.yaml and conf/wiring/<wiring>.yaml directly (a full compose per network
    costs seconds); falls back to compose when a group file has its own defaults list.
    """
    try:
        from omegaconf import OmegaConf

        from synbench.config import CONF_DIR, compose
        from synbench.neurons import build_network
        mc, wc = OmegaConf.load(CONF_DIR / "model" / f"{model}.yaml"), OmegaConf.load(CONF_DIR / "wiring" / f"{wiring}.yaml")
        if "defaults" in mc or "defaults" in wc:
            c = compose([f"model={model}", f"wiring={wiring}", f"size={size}"])
            mc, wc = c.model, c.wiring
        return dict(build_network(mc, wc, size=int(size), seed=0).counts())
    except Exception:  # noqa: BLE001 - Table I then shows the gap
        return None
