"""Where the config groups live (conf/, packaged as synbench.conf) and which options each group has: what both
composition (synbench.config) and the schema of its values (synbench.schema) read."""
from __future__ import annotations

from pathlib import Path

CONF_DIR = Path(__file__).resolve().parent / "conf"
if not CONF_DIR.is_dir():  # editable installs map synbench.conf onto the top-level conf/ folder
    import synbench.conf as _conf
    CONF_DIR = Path(_conf.__file__).resolve().parent


def group_options(group: str) -> list[str]:
    """Names of the options of a config group (files in conf/<group>/)."""
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))
