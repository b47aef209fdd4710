"""``synbench bench export``: one closed-loop step of the network of model / wiring / size at the preset's roadsim
camera, torch eager (Policy.step, fp32) against onnxruntime (the exported policy.onnx through OnnxPolicy.step,
uint8 frames in, the state fed back), at B = 1 and B = bench.head_policy_batch (125) cars. Medians in ms and the
ratio eager / onnxruntime, timed round-robin; the policy is untrained (a step's cost does not depend on its weights).
The compiled head (perf.compile) is not timed here: ``synbench bench head`` times it."""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from synbench import console
from synbench.bench.timing import interleaved_medians
from synbench.errors import UserError


def _stepper(policy, frames):
    def fn():
        policy.step(frames)
    return fn


def run(cfg: DictConfig) -> dict:
    from synbench.contract import contract_of_roadsim
    from synbench.export import export_policy, load_onnx_policy, missing_extra
    from synbench.policy import build_policy, load_policy, wiring_lists

    why = missing_extra()
    if why:
        raise UserError(f"bench export: {why}")
    size = (int(cfg.roadsim.camera.height), int(cfg.roadsim.camera.width))
    batches = sorted({1, int(cfg.bench.head_policy_batch) or 125})
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = Path(tmp) / "checkpoint.pt"
        built = build_policy(cfg, size)
        torch.save({"model": built.state_dict(), "config": OmegaConf.to_container(cfg, resolve=True),
                    "input_size": list(size), "wiring": wiring_lists(built.net),
                    "world": contract_of_roadsim(cfg)}, ckpt)
        summary = export_policy(ckpt, Path(tmp) / "policy.onnx")
        eager = load_policy(ckpt, precision="fp32")
        ort_policy = load_onnx_policy(Path(tmp) / "policy.onnx", threads=torch.get_num_threads())
    rng = np.random.default_rng(int(cfg.seed))
    fns = {}
    for b in batches:
        frames = rng.integers(0, 256, (b, *size, 3), dtype=np.uint8)
        e, o = eager.for_group(None, 0, b), ort_policy.for_group(None, 0, b)   # own state per batch size
        e.reset(b)
        o.reset(b)
        fns[f"eager_b{b}"], fns[f"onnxruntime_b{b}"] = _stepper(e, frames), _stepper(o, frames)
    med = interleaved_medians(fns, repeats=int(cfg.bench.repeats), warmup=3)
    out = {"network": f"{cfg.model.name}-{cfg.wiring.name}{int(cfg.size)}", "input_size": list(size),
           "threads": torch.get_num_threads(), "export_s": summary["export_s"], "bytes": summary["bytes"]}
    for b in batches:
        ms_e, ms_o = 1e3 * med[f"eager_b{b}"], 1e3 * med[f"onnxruntime_b{b}"]
        out[f"eager_ms_b{b}"], out[f"onnxruntime_ms_b{b}"] = ms_e, ms_o
        out[f"eager_over_onnxruntime_b{b}"] = ms_e / ms_o if ms_o > 0 else float("nan")
        console.out.print(f"step at B = {b:>3}: torch eager {ms_e:.3f} ms, onnxruntime {ms_o:.3f} ms "
                          f"(eager / onnxruntime {out[f'eager_over_onnxruntime_b{b}']:.2f}x)", soft_wrap=True)
    console.out.print(f"{out['network']} at {size[0]}x{size[1]}, {out['threads']} threads; export "
                      f"{summary['export_s']:.1f} s, {summary['bytes'] / 1024:.0f} KiB", soft_wrap=True)
    return out
