"""The CLI contract: config composition, one-line errors with valid names, exit code 2."""
import pytest
import torch
from omegaconf import OmegaConf

from synbench.config import CONF_DIR, compose
from synbench.errors import UserError
from synbench.neurons import build_network
from tests.conftest import run_cli


def test_compose_defaults_and_overrides():
    cfg = compose(["model=ctrnn", "size=64", "seed=3"])
    assert cfg.model.name == "ctrnn" and cfg.size == 64
    assert cfg.run_name == "ctrnn-ncp64-s3"


@pytest.mark.parametrize("override, needle", [
    ("model=nope", "valid: cfc, ctrnn, eec, lrc, lstm, ltc, mixed, sctrnn, sltc"),
    ("wiring=star", "valid: fully, ncp, random"),
    ("experiment=huge", "valid: default, lineage, paper, replication, smoke"),
    ("season=spring", "valid: summer, winter, all"),
    ("nosuchkey=1", "nosuchkey"),
])
def test_bad_config_is_one_line_user_error(override, needle):
    with pytest.raises(UserError) as e:
        compose([override])
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_cli_bad_value_exit_2_one_line(root):
    r = run_cli("ingest", "model=nope", f"root={root}")
    assert r.returncode == 2
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and "valid:" in lines[0]
    assert not any(root.iterdir())   # nothing written


def test_cli_help_lists_every_stage():
    r = run_cli("--help")
    assert r.returncode == 0
    for cmd in ["ingest", "augment", "train", "evaluate", "simulate", "saliency", "ssim", "report",
                "reproduce", "wiring", "render", "export-trace", "bench"]:
        assert cmd in r.stdout


def test_no_dead_top_level_noise_key():
    """Camera noise is simulate.noise_levels / saliency.noise_levels; a top-level `noise` read by nothing is gone."""
    assert "noise" not in compose([])


WITH_CONSTRAINT = sorted(p.stem for p in (CONF_DIR / "model").glob("*.yaml") if "constraint" in OmegaConf.load(p))


@pytest.mark.parametrize("model", [m for m in WITH_CONSTRAINT if m not in ("sltc", "sctrnn", "lrc")])  # their effective init is the same in both modes
def test_a_model_group_with_constraint_is_changed_by_it(model):
    """A model group lists `constraint` only if its cell reads it: softplus and clamp give other outputs
    from the same raw parameters (softplus(p) != p)."""
    cfg = OmegaConf.load(CONF_DIR / "model" / f"{model}.yaml")
    u = torch.rand(2, 3, 64, generator=torch.Generator().manual_seed(0))
    ys = []
    for mode in ("softplus", "clamp"):
        cfg.constraint = mode
        net = build_network(cfg, OmegaConf.load(CONF_DIR / "wiring" / "ncp.yaml"), 19, 64, 1, 0)
        with torch.no_grad():
            ys.append(net(u)[0])
    assert not torch.allclose(ys[0], ys[1]), f"{model}: model.constraint changes nothing"


def test_a_sweep_is_checked_point_by_point_before_the_first_runs(root):
    from synbench.cli.main import sweep_points
    assert sweep_points(["model=ltc,ctrnn", "size=19", "train.epochs=1,2"]) == [
        ["model=ltc", "size=19", "train.epochs=1"], ["model=ltc", "size=19", "train.epochs=2"],
        ["model=ctrnn", "size=19", "train.epochs=1"], ["model=ctrnn", "size=19", "train.epochs=2"]]
    r = run_cli("train", "-m", "model=ltc,ctrnn", "train.epochs=1,0", f"root={root}")
    assert r.returncode == 2 and r.stderr.strip() == "error: config key train.epochs=0: must be an int >= 1"
    assert not any(root.iterdir())      # no point ran, no multirun folder
