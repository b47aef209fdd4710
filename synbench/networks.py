"""The experiment's networks: which ones (cfg.networks, cfg.seeds), their ids, run names and display
names. ``label`` is the only source of display names (report tables, figures, saliency artifacts)."""
from __future__ import annotations

from omegaconf import DictConfig

from synbench.errors import UserError

#: display spelling of each model and wiring name (the paper's: "LTC NCP-19", "CT-RNN fully-64")
MODEL_LABELS = {"ltc": "LTC", "ctrnn": "CT-RNN", "sltc": "sLTC", "sctrnn": "sCT-RNN", "lstm": "LSTM",
                "cfc": "CfC", "eec": "EEC", "mixed": "mixed", "lrc": "LRC"}
WIRING_LABELS = {"ncp": "NCP", "fully": "fully", "random": "random"}
#: the reference drivers' display names (synbench.sim.reference), as rows of Tables III and IV
REFERENCE_LABELS = {"expert": "expert (reference)", "feedforward": "feed-forward only (reference)",
                    "zero": "zero command (reference)"}


def network_id(model: str, wiring: str, size: int) -> str:
    """``ltc-ncp19``: the run name without the seed (config.yaml's run_name pattern)."""
    return f"{model}-{wiring}{int(size)}"


def run_name(model: str, wiring: str, size: int, seed: int) -> str:
    """The default run folder name, as conf/config.yaml builds it: ``<model>-<wiring><size>-s<seed>``."""
    return f"{network_id(model, wiring, size)}-s{int(seed)}"


def label(net: str) -> str:
    """Display name of a network id (``sltc-ncp19`` -> ``sLTC NCP-19``) or of a reference driver
    (``reference-expert`` -> ``expert (reference)``); unknown model/wiring names are shown as they are."""
    if net.startswith("reference-"):
        kind = net[len("reference-"):]
        return REFERENCE_LABELS.get(kind, f"{kind} (reference)")
    model, rest = net.split("-", 1)
    wiring = rest.rstrip("0123456789")
    return f"{MODEL_LABELS.get(model, model)} {WIRING_LABELS.get(wiring, wiring)}-{rest[len(wiring):]}"


def networks_of(cfg: DictConfig) -> list[dict]:
    """cfg.networks (the experiment preset) as [{"model", "wiring", "size"}, ...] with checked keys."""
    nets = cfg.get("networks")
    if not nets:
        raise UserError("config key networks is empty or missing (set it in conf/experiment/<preset>.yaml)")
    out = []
    for i, n in enumerate(nets):
        missing = [k for k in ("model", "wiring", "size") if k not in n]
        if missing:
            raise UserError(f"config key networks[{i}]: missing {', '.join(missing)}")
        out.append({"model": str(n["model"]), "wiring": str(n["wiring"]), "size": int(n["size"])})
    return out


def seeds_of(cfg: DictConfig) -> list[int]:
    """cfg.seeds as ints (the training seeds of every network)."""
    seeds = cfg.get("seeds")
    if not seeds:
        raise UserError("config key seeds is empty or missing (set it in conf/experiment/<preset>.yaml)")
    return [int(s) for s in seeds]
