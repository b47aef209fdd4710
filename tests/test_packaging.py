"""The package as pip builds it: every config group folder is declared, so its YAML is installed and setuptools
has nothing to warn about (an undeclared data folder is one "Package ... is absent from the `packages`
configuration" warning each in `make install`)."""
from __future__ import annotations

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_every_config_folder_is_a_declared_package_with_its_yaml():
    tool = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    declared = set(tool["packages"])
    folders = {"synbench." + ".".join(d.relative_to(REPO).parts) for d in (REPO / "conf").rglob("*")
               if d.is_dir() and d.name != "__pycache__" and any(d.glob("*.yaml"))}
    assert folders and folders <= declared, sorted(folders - declared)
    assert tool["package-data"]["*"] == ["*.yaml"]
    assert tool["package-dir"]["synbench.conf"] == "conf"
