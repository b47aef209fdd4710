"""Config composition (Hydra) with one-line errors.

``compose(["model=ctrnn", "size=64"])`` returns the resolved, struct-mode DictConfig that every
stage's ``run(cfg)`` takes. Unknown groups, options or keys raise :class:`UserError` naming the
key and, for groups, listing the valid options.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Sequence

from omegaconf import DictConfig, OmegaConf

from synbench.errors import UserError

CONF_DIR = Path(__file__).resolve().parent / "conf"
if not CONF_DIR.is_dir():  # editable installs map synbench.conf onto the top-level conf/ folder
    import synbench.conf as _conf
    CONF_DIR = Path(_conf.__file__).resolve().parent

#: allowed values of top-level scalar keys (groups are validated by Hydra itself)
CHOICES = {
    "season": ("summer", "winter", "all"),
    "device": ("auto", "cpu", "cuda"),
    "precision": ("auto", "fp32", "bf16"),
    "memory_format": ("auto", "channels_last", "contiguous"),
}


def group_options(group: str) -> list[str]:
    """Names of the options of a config group (files in conf/<group>/)."""
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


def compose(overrides: Sequence[str] = (), config_name: str = "config") -> DictConfig:
    """Compose conf/config.yaml with Hydra ``overrides``; raise UserError on any bad key/value."""
    from hydra import compose as hydra_compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = hydra_compose(config_name=config_name, overrides=list(overrides))
    except Exception as e:  # hydra raises several types; all mean "bad override"
        raise UserError(_one_line_hydra_error(e)) from None
    validate(cfg)
    return cfg


def validate(cfg: DictConfig) -> None:
    """Check top-level scalar keys against CHOICES and resolve every interpolation."""
    for key, allowed in CHOICES.items():
        if key in cfg and str(cfg[key]) not in allowed and not (key == "device" and str(cfg[key]).startswith("cuda:")):
            raise UserError(f"config key {key}={cfg[key]!r} is not valid; valid: {', '.join(allowed)}")
    try:
        OmegaConf.resolve(cfg)
    except Exception as e:  # noqa: BLE001
        raise UserError(f"config: {e}") from None


def _one_line_hydra_error(e: Exception) -> str:
    msg = str(e)
    m = re.search(r"Could not find '([^']+)'", msg)
    if m:
        group = m.group(1).split("/")[0]
        opts = group_options(group)
        return f"unknown {group} {m.group(1).split('/', 1)[-1]!r}; valid: {', '.join(opts)}"
    m = re.search(r"Could not override '([^']+)'", msg) or re.search(r"Key '([^']+)' is not in struct", msg)
    if m:
        return f"unknown config key {m.group(1)!r} (see `synbench STAGE --cfg` or conf/ for valid keys)"
    return "config: " + " ".join(msg.split())


def to_yaml(cfg: DictConfig) -> str:
    return OmegaConf.to_yaml(cfg, resolve=True)
