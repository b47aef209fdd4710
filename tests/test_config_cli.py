"""The CLI contract: config composition, one-line errors with valid names, exit code 2."""
import pytest

from synbench.config import compose
from synbench.errors import UserError
from tests.conftest import run_cli


def test_compose_defaults_and_overrides():
    cfg = compose(["model=ctrnn", "size=64", "seed=3"])
    assert cfg.model.name == "ctrnn" and cfg.size == 64
    assert cfg.run_name == "ctrnn-ncp64-s3"


@pytest.mark.parametrize("override, needle", [
    ("model=nope", "valid: cfc, ctrnn, eec, lstm, ltc, mixed, sctrnn, sltc"),
    ("wiring=star", "valid: fully, ncp, random"),
    ("experiment=huge", "valid: default, paper, smoke"),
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
