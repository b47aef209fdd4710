"""Scale-out: the launcher presets compose onto their plugins, and a joblib multirun really runs."""
from __future__ import annotations

import pytest
from omegaconf import OmegaConf

from conftest import run_cli
from synbench.config import CONF_DIR

PRESETS = {  # preset -> (plugin module, launcher class, a key the preset sets, its value)
    "synbench_local": ("hydra_plugins.hydra_joblib_launcher", "JoblibLauncher", "n_jobs", 2),
    "synbench_slurm": ("hydra_plugins.hydra_submitit_launcher", "SlurmLauncher", "timeout_min", 240),
}


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_launcher_preset_composes(preset):
    module, cls, key, value = PRESETS[preset]
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[f"hydra/launcher={preset}", "experiment=smoke"], return_hydra_config=True)
    GlobalHydra.instance().clear()
    assert cfg.hydra.launcher._target_.endswith(cls)
    assert key in cfg.hydra.launcher and (value is None or cfg.hydra.launcher[key] == value)
    assert cfg.experiment_name == "smoke"   # the launcher leaves the study's config alone


@pytest.mark.slow
def test_joblib_multirun_runs_every_job(root):
    # two ingest jobs (a cheap real stage with distinct outputs) in two joblib worker processes
    r = run_cli("ingest", "-m", "season=summer,winter", "experiment=smoke", f"root={root}", "threads=1",
                "hydra/launcher=synbench_local", timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    for s in ("summer", "winter"):
        assert (root / "data" / f"sim-{s}" / "frames.parquet").is_file()
    jobs = sorted(p for p in (root / "multirun").iterdir() if p.is_dir())
    assert [j.name for j in jobs] == ["0", "1"]        # numbered: a name of all overrides can pass 255 bytes
    seasons = [[o for o in OmegaConf.load(j / ".hydra" / "overrides.yaml") if o.startswith("season=")] for j in jobs]
    assert seasons == [["season=summer"], ["season=winter"]]
