"""The ``synbench`` command line: one thin command per stage over ``synbench.stages.<stage>.run(cfg)``.

``synbench STAGE [KEY=VALUE ...] [-m] [--json]``: Hydra overrides after the stage name; ``-m`` runs a
Hydra multirun (launchers: joblib, submitit, ray). Exit codes: 0 done, 1 bug, 2 bad input/config.
"""
from __future__ import annotations

import importlib
import json
import sys
from typing import Any, List, Optional

import typer

from synbench.errors import UserError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="synbench: chemical vs electrical synapses, NCP vs all-to-all, on lane keeping.")

#: command name -> (stage module, one-line help)
STAGES: dict[str, tuple[str, str]] = {
    "ingest": ("ingest", "Build a frames dataset: source=sim (roadsim) or a real recording (source=..., path=...)."),
    "augment": ("augment", "Photometric augmentation and Guided Policy Learning recovery snippets."),
    "train": ("train", "Train a conv head + cell policy by imitation (docs/science.md §4)."),
    "evaluate": ("evaluate", "Open-loop MSE / weighted MSE of a checkpoint on held-out roads."),
    "simulate": ("simulate", "Closed-loop driving: crashes, smoothness, similarity, neural activity."),
    "stress": ("stress", "Severity ladders driven to failure: camera noise, corruptions, unseen looks."),
    "references": ("references", "Reference drivers (expert, feed-forward, zero) on the networks' test roads."),
    "saliency": ("saliency", "VisualBackprop maps, clean and noisy, with PNG grids."),
    "ssim": ("ssim", "SSIM between clean and noisy saliency maps."),
    "report": ("report", "Tables I-V beside the paper's, figures and claims: results/report.md."),
    "reproduce": ("reproduce", "Every stage in order (experiment=smoke|default|replication|lineage|paper)."),
    "wiring": ("wiring", "Build a network, print its synapse/parameter counts, draw its wiring."),
    "render": ("render", "Preview roadsim: contact sheet of summer/winter frames, bird's-eye road plot."),
    "export-trace": ("export_trace", "Write a roadsim recording as a VISTA trace folder."),
    "export": ("export", "Write a trained policy as runs/<run>/policy.onnx (onnxruntime, no synbench needed)."),
    "bench": ("bench", "Benchmarks: bench WHAT (cells sim train head simulate), medians and ratios."),
}

JSON_OPT = typer.Option(False, "--json", help="Print one JSON object with the figures as the last line.")
MULTI_OPT = typer.Option(False, "-m", "--multirun", help="Hydra multirun over comma-separated overrides.")
OVERWRITE_OPT = typer.Option(False, "--overwrite", help="Replace finished outputs.")
RESUME_OPT = typer.Option(False, "--resume", help="train: continue from the last checkpoint.")
CFG_OPT = typer.Option(False, "--cfg", help="Print the composed config and exit.")


def _flags(json_: bool, overwrite: bool, resume: bool, extra: dict[str, Any] | None = None) -> list[str]:
    f = []
    if json_:
        f.append("cli.json=true")
    if overwrite:
        f.append("overwrite=true")
    if resume:
        f.append("resume=true")
    for k, v in (extra or {}).items():
        f.append(f"{k}={str(v).lower() if isinstance(v, bool) else v}")
    return f


def run_stage(stage: str, overrides: list[str], multirun: bool = False, show_cfg: bool = False) -> Any:
    """Compose the config and call the stage's run(cfg); print the JSON summary if asked."""
    from synbench.config import compose, to_yaml

    module = importlib.import_module(f"synbench.stages.{STAGES[stage][0]}")
    if multirun:
        return _multirun(module, overrides)
    cfg = compose(overrides)
    if show_cfg:
        print(to_yaml(cfg))
        return None
    from synbench.seeding import set_threads
    set_threads(int(cfg.threads))
    summary = module.run(cfg)
    if cfg.cli.json:
        print(json.dumps(summary if summary is not None else {}, default=str, sort_keys=True))
    return summary


def sweep_points(overrides: list[str]) -> list[list[str]]:
    """Every point of a Hydra sweep (``model=ltc,ctrnn size=19,64`` -> 4 override lists); a sweep Hydra's parser
    cannot list (an interval for an optimising sweeper) stays as written, to be checked per point by the launcher."""
    import itertools

    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        parsed = OverridesParser.create().parse_overrides(overrides)
    except Exception as e:  # noqa: BLE001 - hydra's parse errors: one line
        raise UserError(f"config: {' '.join(str(e).split())}") from None
    choices = []
    for o, text in zip(parsed, overrides):
        try:
            values = list(o.sweep_string_iterator()) if o.is_sweep_override() else None
        except Exception:  # noqa: BLE001
            values = None
        choices.append([f"{o.get_key_element()}={v}" for v in values] if values else [text])
    return [list(p) for p in itertools.product(*choices)]


def _multirun(module: Any, overrides: list[str]) -> list:
    """Run ``module.run`` once per sweep point through Hydra's launcher machinery, after composing and checking
    every point (a bad value anywhere in the sweep is one line, exit 2, before the first point runs)."""
    import hydra
    from hydra.core.global_hydra import GlobalHydra

    from synbench.config import CONF_DIR, compose, validate

    for point in sweep_points(overrides):
        compose(point)
    results: list = []

    @hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")
    def task(cfg):  # runs in the launcher's process for each job
        from omegaconf import OmegaConf
        from synbench.seeding import set_threads
        cfg = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
        OmegaConf.set_struct(cfg, True)
        validate(cfg)
        set_threads(int(cfg.threads))
        out = module.run(cfg)
        results.append(out)
        return out

    GlobalHydra.instance().clear()
    argv = sys.argv
    sys.argv = ["synbench", *overrides, "--multirun"]
    try:
        task()
    finally:
        sys.argv = argv
    return results


def _make_command(name: str, help_text: str):
    def command(
        overrides: Optional[List[str]] = typer.Argument(None, help="Hydra overrides KEY=VALUE."),
        json_: bool = JSON_OPT,
        multirun: bool = MULTI_OPT,
        overwrite: bool = OVERWRITE_OPT,
        resume: bool = RESUME_OPT,
        show_cfg: bool = CFG_OPT,
    ) -> None:
        run_stage(name, list(overrides or []) + _flags(json_, overwrite, resume), multirun, show_cfg)

    command.__doc__ = help_text
    return command


for _name, (_mod, _help) in STAGES.items():
    if _name not in ("wiring", "bench"):
        app.command(_name, help=_help)(_make_command(_name, _help))


@app.command("wiring", help=STAGES["wiring"][1])
def wiring_cmd(
    overrides: Optional[List[str]] = typer.Argument(None, help="Hydra overrides KEY=VALUE."),
    table: bool = typer.Option(False, "--table", help="Print Table I for the paper's five networks."),
    json_: bool = JSON_OPT,
    overwrite: bool = OVERWRITE_OPT,
    show_cfg: bool = CFG_OPT,
) -> None:
    run_stage("wiring", list(overrides or []) + _flags(json_, overwrite, False, {"cli.table": table} if table else None),
              show_cfg=show_cfg)


@app.command("bench", help=STAGES["bench"][1])
def bench_cmd(
    what: str = typer.Argument(..., help="cells | sim | train | head | simulate | export"),
    overrides: Optional[List[str]] = typer.Argument(None, help="Hydra overrides KEY=VALUE."),
    json_: bool = JSON_OPT,
    show_cfg: bool = CFG_OPT,
) -> None:
    run_stage("bench", [f"bench.what={what}", *(overrides or []), *_flags(json_, False, False)], show_cfg=show_cfg)


def main() -> None:
    """Entry point: maps UserError to one line on stderr and exit code 2."""
    try:
        app()
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
