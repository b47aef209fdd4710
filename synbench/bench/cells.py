"""``synbench bench cells``: forward + backward of every cell (NCP-19) at batch 32 x 32 steps x 64 features,
timed round-robin in one process with ncps's LTC (NCP-19) and torch.nn.LSTM(64, 64); and the closed-loop
step (inference mode, batch 125 cars, one frame, the state carried) of each. Medians in ms and ratios."""
from __future__ import annotations

import sys
import time

import torch
from omegaconf import DictConfig, OmegaConf
from rich import box
from rich.table import Table

from synbench import console
from synbench.bench.timing import interleaved_medians
from synbench.config import CONF_DIR
from synbench.neurons import CELLS, build_network

B, T, F = 32, 32, 64
STEP_B = 125          # cars in the closed-loop step (bench head's head_policy_batch)


def _model_cfg(name: str, **over) -> DictConfig:
    return OmegaConf.merge(OmegaConf.load(CONF_DIR / "model" / f"{name}.yaml"), over)


def _train_step(module, u, pick=lambda out: out[0]):
    def fn():
        module.zero_grad(set_to_none=True)
        pick(module(u)).sum().backward()
    return fn


def _closed_loop_step(net, u1):
    """One frame u1 (STEP_B, F) through ``net`` in inference mode, the state carried from call to call."""
    lstm = isinstance(net, torch.nn.LSTM)
    state = [None]

    def fn():
        with torch.inference_mode():
            if lstm:
                _, state[0] = net(u1.unsqueeze(1), state[0])
            else:
                state[0] = net.step(u1, state[0])[2]
    return fn


def run(cfg: DictConfig) -> dict:
    numba_at_start = "numba" in sys.modules    # every stage imports it in set_threads (~0.45 s with the scipy it loads)
    torch.manual_seed(int(cfg.seed))
    wiring = OmegaConf.load(CONF_DIR / "wiring" / "ncp.yaml")
    u = torch.randn(B, T, F)

    # first call of our ltc in this process: includes loading (or, once per install, compiling) the kernel
    t0 = time.perf_counter()
    ltc = build_network(_model_cfg("ltc"), wiring, 19, F, 1, int(cfg.seed))
    _train_step(ltc, u)()
    first_call = time.perf_counter() - t0

    nets, first = {"ltc": ltc}, {"ltc": first_call}
    for name in CELLS.names():
        if name != "ltc":   # first call of each other cell: its kernel loaded from numba's cache (or compiled)
            t0 = time.perf_counter()
            nets[name] = build_network(_model_cfg(name), wiring, 19, F, 1, int(cfg.seed))
            _train_step(nets[name], u)()
            first[name] = time.perf_counter() - t0
    for name in ("ltc", "lrc"):     # the torch paths the fused kernels replace
        nets[f"{name}_torch"] = build_network(_model_cfg(name, fast=False), wiring, 19, F, 1, int(cfg.seed))
    nets["torch_lstm64"] = torch.nn.LSTM(F, 64, batch_first=True)
    fns = {k: _train_step(v, u) for k, v in nets.items()}
    u1 = torch.randn(STEP_B, F)
    steps = {k: _closed_loop_step(v, u1) for k, v in nets.items()}
    try:
        from ncps.torch import LTC
        from ncps.wirings import NCP
        ref = LTC(F, NCP(12, 6, 1, 6, 4, 6, 6, seed=int(cfg.seed)), batch_first=True)
        fns["ncps_ltc"] = _train_step(ref, u)
    except ImportError:
        console.err.print("ncps not installed (pip install synbench[test]): no ncps reference")

    med = interleaved_medians(fns, repeats=int(cfg.bench.repeats), warmup=3)
    ms = {k: 1e3 * v for k, v in med.items()}
    lstm = ms["torch_lstm64"]
    ratios = {f"{k}_vs_lstm64": v / lstm for k, v in ms.items()}
    step_med = interleaved_medians(steps, repeats=int(cfg.bench.repeats), warmup=3)
    step_ms = {k: 1e3 * step_med[k] for k in steps}
    step_ratios = {f"{k}_vs_lstm64": v / step_ms["torch_lstm64"] for k, v in step_ms.items()}
    if "ncps_ltc" in ms:
        ratios["ncps_ltc_over_ltc"] = ms["ncps_ltc"] / ms["ltc"]
        ratios["ncps_ltc_over_ltc_torch"] = ms["ncps_ltc"] / ms["ltc_torch"]

    t = Table(title=f"forward+backward, batch {B} x {T} steps x {F} features, NCP-19, "
                    f"{torch.get_num_threads()} thread(s), median of {cfg.bench.repeats}",
              box=box.SIMPLE_HEAD, show_edge=False)
    for c in ("network", "median ms", "x LSTM(64)", f"step ms (B {STEP_B})", "step x LSTM(64)", "ncps LTC / this",
              "first call s"):
        t.add_column(c, justify="left" if c == "network" else "right")
    for k, v in ms.items():
        t.add_row(k, f"{v:.2f}", f"{v / lstm:.2f}", f"{step_ms[k]:.3f}" if k in step_ms else "-",
                  f"{step_ratios[f'{k}_vs_lstm64']:.2f}" if k in step_ms else "-",
                  f"{ms['ncps_ltc'] / v:.1f}" if "ncps_ltc" in ms else "-", f"{first[k]:.2f}" if k in first else "-")
    console.out.print(t)
    console.out.print(f"first call of ltc (build + forward + backward, kernel load/compile): {first_call:.2f} s"
                      f"{' (numba itself imported at start-up, as in every stage)' if numba_at_start else ''}; "
                      f"step: closed-loop inference, {STEP_B} cars x one frame")
    fast_used = ltc._fast_sequence(ltc.input_w * u[:1, :1], ltc.initial_state(1)) is not None
    return {"median_ms": ms, "ratios": ratios, "step_ms": step_ms, "step_ratios": step_ratios, "step_batch": STEP_B,
            "first_call_s": first_call, "first_call_s_by_cell": first, "numba_imported_at_start": numba_at_start, "threads": torch.get_num_threads(),
            "repeats": int(cfg.bench.repeats), "batch": B, "steps": T, "features": F, "ltc_kernel": fast_used}
