"""Config composition (Hydra) with one-line errors.

``compose(["model=ctrnn", "size=64"])`` returns the resolved, struct-mode DictConfig that every
stage's ``run(cfg)`` takes. Unknown groups, options or keys raise :class:`UserError` naming the
key and, for groups, listing the valid options; a bad value (type, range, name, or a rule across
keys: synbench.schema) raises one naming the key, the value and what is allowed.
"""
from __future__ import annotations

import re
from typing import Sequence

from omegaconf import DictConfig, OmegaConf

from synbench.confdir import CONF_DIR, group_options  # noqa: F401 - re-exported: callers import them from here
from synbench.errors import UserError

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
    """Resolve every interpolation, then check every key against synbench.schema (types, ranges, names
    and the rules across keys) before any work; the first bad key raises a one-line UserError.
    The hydra: block is not checked."""
    try:
        OmegaConf.resolve(cfg)
    except Exception as e:  # noqa: BLE001
        key = getattr(e, "full_key", None) or _unresolvable_key(cfg)
        msg = " ".join(str(e).split("\n")[0].split())
        raise UserError(f"config key {key}: cannot resolve {_raw(cfg, key)}: {msg}" if key else f"config: {msg}") from None
    from synbench.schema import check, warnings_of

    container = OmegaConf.to_container(cfg, resolve=True)
    container.pop("hydra", None)
    check(container)
    for w in warnings_of(container):
        from synbench import console
        console.err.print(f"[yellow]warning[/] {w}", soft_wrap=True)


def _unresolvable_key(node, prefix: str = "") -> str | None:
    """The first key whose interpolation does not resolve (for the error line), or None."""
    for k in node.keys():
        key = f"{prefix}{k}"
        try:
            v = node[k]
        except Exception:  # noqa: BLE001
            return key
        if isinstance(v, DictConfig):
            found = _unresolvable_key(v, key + ".")
            if found:
                return found
        else:
            try:
                OmegaConf.to_container(OmegaConf.create({"v": v}), resolve=True)
            except Exception:  # noqa: BLE001
                return key
    return None


def _raw(cfg: DictConfig, key: str) -> str:
    """The un-resolved text of ``key`` (its interpolation), for the error line."""
    try:
        node = cfg
        parts = key.split(".")
        for p in parts[:-1]:
            node = node._get_node(p)
        return str(node._get_node(parts[-1])._value())
    except Exception:  # noqa: BLE001
        return "its value"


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
