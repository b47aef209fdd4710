"""``synbench bench cells``: forward + backward of every cell (NCP-19) at batch 32 x 32 steps x 64 features,
timed round-robin in one process with ncps's LTC (NCP-19) and torch.nn.LSTM(64, 64). Medians in ms and ratios."""
from __future__ import annotations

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


def _model_cfg(name: str, **over) -> DictConfig:
    return OmegaConf.merge(OmegaConf.load(CONF_DIR / "model" / f"{name}.yaml"), over)


def _train_step(module, u, pick=lambda out: out[0]):
    def fn():
        module.zero_grad(set_to_none=True)
        pick(module(u)).sum().backward()
    return fn


def run(cfg: DictConfig) -> dict:
    torch.manual_seed(int(cfg.seed))
    wiring = OmegaConf.load(CONF_DIR / "wiring" / "ncp.yaml")
    u = torch.randn(B, T, F)

    # first call of our ltc in this process: includes loading (or, once per install, compiling) the kernel
    t0 = time.perf_counter()
    ltc = build_network(_model_cfg("ltc"), wiring, 19, F, 1, int(cfg.seed))
    _train_step(ltc, u)()
    first_call = time.perf_counter() - t0

    fns = {"ltc": _train_step(ltc, u)}
    for name in CELLS.names():
        if name != "ltc":
            fns[name] = _train_step(build_network(_model_cfg(name), wiring, 19, F, 1, int(cfg.seed)), u)
    fns["ltc_torch"] = _train_step(build_network(_model_cfg("ltc", fast=False), wiring, 19, F, 1, int(cfg.seed)), u)
    fns["torch_lstm64"] = _train_step(torch.nn.LSTM(F, 64, batch_first=True), u)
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
    if "ncps_ltc" in ms:
        ratios["ncps_ltc_over_ltc"] = ms["ncps_ltc"] / ms["ltc"]
        ratios["ncps_ltc_over_ltc_torch"] = ms["ncps_ltc"] / ms["ltc_torch"]

    t = Table(title=f"forward+backward, batch {B} x {T} steps x {F} features, NCP-19, "
                    f"{torch.get_num_threads()} thread(s), median of {cfg.bench.repeats}",
              box=box.SIMPLE_HEAD, show_edge=False)
    for c in ("network", "median ms", "x LSTM(64)", "ncps LTC / this"):
        t.add_column(c, justify="left" if c == "network" else "right")
    for k, v in ms.items():
        t.add_row(k, f"{v:.2f}", f"{v / lstm:.2f}", f"{ms['ncps_ltc'] / v:.1f}" if "ncps_ltc" in ms else "-")
    console.out.print(t)
    console.out.print(f"first call of ltc (build + forward + backward, kernel load/compile): {first_call:.2f} s")
    fast_used = ltc._fast_sequence(ltc.input_w * u[:1, :1], ltc.initial_state(1)) is not None
    return {"median_ms": ms, "ratios": ratios, "first_call_s": first_call, "threads": torch.get_num_threads(),
            "repeats": int(cfg.bench.repeats), "batch": B, "steps": T, "features": F, "ltc_kernel": fast_used}
