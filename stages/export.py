"""export stage: a trained run's policy as ONNX, to run without synbench (synbench.export, docs/onnx.md).

Reads runs/<run>/checkpoint.pt (or checkpoint=...), the run chosen as simulate chooses it (model, wiring, size,
seed), and writes runs/<run>/policy.onnx: the noise-free fp32 step (frame uint8 (B, H, W, 3), state (B, S)) ->
(curvature (B,) 1/m, new_state (B, S)) with the world contract and the network in its metadata, written only
after onnxruntime agreed with Policy.step. ``synbench simulate checkpoint=runs/<run>/policy.onnx`` drives it.
Returns the export's figures (bytes, nodes, opset, export_s, the check's relative errors).
"""
from __future__ import annotations

from omegaconf import DictConfig

from synbench import console
from synbench.errors import UserError
from synbench.io import refuse_overwrite
from synbench.paths import checkpoint_path, run_dir


def run(cfg: DictConfig) -> dict:
    from synbench.export import export_policy, missing_extra

    ckpt = checkpoint_path(cfg)
    if ckpt.suffix == ".onnx":
        raise UserError(f"config key checkpoint={ckpt}: export reads a train checkpoint (.pt), not an ONNX file")
    out = run_dir(cfg) / "policy.onnx"
    refuse_overwrite(out, bool(cfg.overwrite))
    why = missing_extra()
    if why:
        raise UserError(f"export: {why}")
    summary = export_policy(ckpt, out)
    console.out.print(f"[green]exported[/] {ckpt} -> {out} ({summary['bytes'] / 1024:.0f} KiB, {summary['nodes']} "
                      f"nodes, opset {summary['opset']}, {summary['export_s']:.1f} s; onnxruntime vs torch over "
                      f"{summary['check_steps']} steps: curvature {summary['check_rel_err_curvature']:.1e}, "
                      f"state {summary['check_rel_err_state']:.1e})", soft_wrap=True)
    return summary
