"""``synbench bench head``: the conv head's frames/s per precision/layout path, against the hardware peak.

Paths, timed round-robin in one run (medians over bench.head_repeats, default bench.repeats):
  plain          fp32, NCHW-contiguous input and weights (what plain PyTorch does)
  channels_last  fp32, NHWC input (as decoded from uint8 frames) and weights
  auto           resolve_perf("auto", "auto"): what training and closed loop use by default
  bf16           forced bf16 autocast + channels_last (only with bench.head_bf16=true)
  compiled       auto's precision/layout through torch.compile (synbench.perception.compiled):
                 forward = the frozen inference graph, forward+backward = the compiled training
                 graph (unless perf.compile=false); its first call (trace + compile, or the load
                 from inductor's cache) is reported as compile_s, outside the medians
Forward runs under no_grad; forward+backward is head -> sum -> backward (weight gradients of every
layer, no input gradient, as in training). Batch bench.head_batch at bench.head_height x head_width.

Peak estimate (CPU): cores x clock x FLOP/cycle/core, where FLOP/cycle = 2 (an FMA) x fp32 lanes
x FMA pipes, from /proc/cpuinfo: AVX-512 2 x 16 x 2 = 64 (Intel, 2 FMA ports; Zen 5's server cores, family 26
model < 0x20, have 512-bit pipes; Zen 4 and Zen 5's client cores run 512-bit as 2 x 256, 32); AVX2+FMA 2 x 8 x 2 = 32 (Zen 1/Zen+, family 23 model < 0x30, pairs 128-bit pipes: 16);
no FMA 8. bf16: 2 x the fp32 rate with avx512_bf16 (VDPBF16PS does two bf16 products per fp32
lane), 1024 FLOP/cycle/core with AMX; none (emulated) otherwise. Clock: cpufreq's max where
exposed, else /proc/cpuinfo "cpu MHz". Cores: torch's thread count, capped at the online CPUs.
FLOP per frame from the layer shapes: 2 x MACs forward; forward+backward adds the weight gradient
of every layer and the input gradient of every layer but the first (3 x MACs - MACs of conv 1).

Also the closed-loop policy step (Policy.step: uint8 frames -> head -> one cell step) for
bench.head_policy_batch cars with a 19-neuron cfg.model on cfg.wiring, plain vs auto (vs compiled),
each split per step into its parts: input (uint8 -> float frames), head (-> features) and cell
(one cell step + outputs).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from synbench import console
from synbench.bench.timing import interleaved_medians
from synbench.perception.head import ConvHead
from synbench.perception.precision import cpu_bf16, cpu_flags, resolve_perf
from synbench.seeding import resolve_device


def head_macs(head: ConvHead) -> tuple[int, int]:
    """(multiply-accumulates of one frame's forward, those of the first conv) from the layer shapes."""
    c, h, w = 3, *head.input_size
    total, first = 0, 0
    for i, (filters, kernel, stride) in enumerate(head.layers):
        h, w = -(-h // stride), -(-w // stride)
        macs = h * w * filters * c * kernel * kernel
        total += macs
        first = macs if i == 0 else first
        c = filters
    total += head.dense.weight.numel()  # F x (h*w) x k
    return total, first


def _cpu_field(name: str, cpuinfo: str = "/proc/cpuinfo") -> str | None:
    try:
        for line in Path(cpuinfo).read_text().splitlines():
            if line.split(":")[0].strip() == name:
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


CPUFREQ_MAX = "/sys/devices/system/cpu/cpu0/cpufreq/cpuinfo_max_freq"


def cpu_peak(threads: int, cpuinfo: str = "/proc/cpuinfo", cpufreq: str = CPUFREQ_MAX, cpus: int | None = None) -> dict:
    """Estimated fp32 and bf16 peak GFLOP/s of ``threads`` cores; see the module docstring."""
    flags = cpu_flags(cpuinfo)
    vendor = _cpu_field("vendor_id", cpuinfo) or ""
    family, model = int(_cpu_field("cpu family", cpuinfo) or 0), int(_cpu_field("model", cpuinfo) or 0)
    amd = "AMD" in vendor
    if "avx512f" in flags:
        per_cycle, isa = (32 if amd and not (family == 26 and model < 0x20) else 64), "AVX-512"
    elif "avx2" in flags and "fma" in flags:
        per_cycle, isa = (16 if amd and family == 23 and model < 0x30 else 32), "AVX2+FMA"
    else:
        per_cycle, isa = 8, "SSE"
    mhz, clock_src = None, ""
    f = Path(cpufreq)
    if f.exists():
        mhz, clock_src = int(f.read_text()) / 1000.0, "cpufreq max"
    elif _cpu_field("cpu MHz", cpuinfo):
        mhz, clock_src = float(_cpu_field("cpu MHz", cpuinfo)), "/proc/cpuinfo cpu MHz"
    cores = max(1, min(int(threads), cpus or os.cpu_count() or 1))
    fp32 = cores * (mhz or 0) * 1e-3 * per_cycle
    native, why = cpu_bf16(cpuinfo)
    bf16 = cores * (mhz or 0) * 1e-3 * (1024 if "amx_bf16" in flags else 2 * per_cycle) if native else None
    how = (f"{cores} cores x {mhz:.0f} MHz ({clock_src}) x {per_cycle} fp32 FLOP/cycle ({isa}, "
           f"{_cpu_field('model name', cpuinfo) or 'cpu'}, family {family} model {model}); bf16: {why}")
    return {"fp32_gflops": fp32 or None, "bf16_gflops": bf16, "how": how}


def _paths(cfg: DictConfig, device: torch.device) -> dict:
    paths = {"plain": resolve_perf("fp32", "contiguous", device),
             "channels_last": resolve_perf("fp32", "channels_last", device),
             "auto": resolve_perf("auto", "auto", device)}
    if bool(cfg.bench.get("head_bf16", False)):
        paths["bf16"] = resolve_perf("bf16", "channels_last", device)
    return paths


def _head_fns(perf, head: ConvHead, nhwc: torch.Tensor, compiled: bool = False, cfg=None):
    """(forward fn, forward+backward fn) of ``head`` prepared for ``perf`` on frames ``nhwc``;
    ``compiled``: through the frozen inference / compiled training graphs (two copies of the head)."""
    import copy

    from synbench.perception.compiled import CompiledHead
    head = perf.prepare(head)
    x = perf.prepare_input(nhwc) if perf.channels_last else nhwc.contiguous()
    if compiled:
        inf = CompiledHead(copy.deepcopy(head).eval(), perf, "inference", strict=True, cfg=cfg)
        trn = CompiledHead(head, perf, "training", strict=True, cfg=cfg)
        run_inf, run_trn = inf, trn
    else:
        def run_inf(v):
            with perf.autocast():
                return head(v)
        run_trn = run_inf

    def fwd():
        with torch.no_grad():
            return run_inf(x)

    def fwd_bwd():
        for p in head.parameters():
            p.grad = None
        perf.features(run_trn(x)).sum().backward()
    if compiled:
        fwd.compiled, fwd_bwd.compiled = inf, trn
    return fwd, fwd_bwd


def policy_steps(cfg: DictConfig, device: torch.device, size: tuple[int, int], reps: int) -> dict:
    """Closed-loop Policy.step for bench.head_policy_batch cars: plain fp32 vs auto, steps/s."""
    from synbench.policy import build_policy
    n = int(cfg.bench.head_policy_batch)
    base = OmegaConf.to_container(cfg, resolve=True)
    frames = np.random.default_rng(int(cfg.seed)).integers(0, 256, (n, *size, 3), dtype=np.uint8)
    from synbench.perception.compiled import compile_mode
    fns, desc, timers, pols = {}, {}, {}, {}
    variants = {"plain": ("fp32", "contiguous"), "auto": ("auto", "auto")}
    if compile_mode(cfg) != "false":
        variants["compiled"] = ("auto", "auto")
    for name, (prec, fmt) in variants.items():
        pol = build_policy(OmegaConf.create({**base, "size": 19, "precision": prec, "memory_format": fmt}), size, device)
        pol.eval().reset(n)
        compile_s = None
        if name == "compiled":
            pol.compile_head("inference", strict=True, cfg=cfg)
            pol.step(frames)
            compile_s = pol.compiled.compile_s
        timers[name] = {}
        pols[name] = pol
        fns[name] = lambda p=pol: p.step(frames)
        desc[name] = pol.perf.describe() + (f", compiled (first call {compile_s:.1f} s)" if compile_s is not None else "")
        cell = f"{type(pol.net).__name__} ({cfg.model.name}, {cfg.wiring.name}, {pol.net.neurons} neurons)"
    med = interleaved_medians(fns, repeats=reps, warmup=1)
    for name, pol in pols.items():   # the parts, from a second timed pass with the per-part timer on
        pol.timer = timers[name]
        for _ in range(reps):
            pol.step(frames)
        pol.timer = None
    out = {"batch": n, "cell": cell}
    for name, t in med.items():
        parts = {k: 1e3 * v / reps for k, v in timers[name].items()}
        out[name] = {"path": desc[name], "step_s": t, "steps_per_s": 1.0 / t, "frames_per_s": n / t,
                     "parts_ms_per_step": parts, "slowest_part": max(parts, key=parts.get)}
    out["speedup_auto"] = med["plain"] / med["auto"]
    if "compiled" in med:
        out["speedup_compiled_vs_auto"] = med["auto"] / med["compiled"]
    return out


def run(cfg: DictConfig) -> dict:
    device = resolve_device(str(cfg.device))
    b = int(cfg.bench.head_batch)
    size = (int(cfg.bench.head_height), int(cfg.bench.head_width))
    reps = int(cfg.bench.get("head_repeats") or cfg.bench.repeats)
    g = torch.Generator().manual_seed(int(cfg.seed))
    # frames as the loaders deliver them: uint8 (B, H, W, 3) -> float (B, 3, H, W), NHWC in memory
    nhwc = (torch.rand(b, *size, 3, generator=g) * 255).to(torch.uint8).to(device).permute(0, 3, 1, 2).float().div_(255.0)
    torch.manual_seed(int(cfg.seed))
    template = ConvHead(input_size=size)
    macs, first = head_macs(template)
    flop = {"fwd": 2.0 * macs, "fwd_bwd": 2.0 * (3 * macs - first)}
    from synbench.perception.compiled import compile_mode
    paths = _paths(cfg, device)
    if compile_mode(cfg) != "false":
        paths["compiled"] = paths["auto"]
    fns, compile_s = {}, {}
    for name, perf in paths.items():
        head = ConvHead(input_size=size)
        head.load_state_dict(template.state_dict())
        fns[f"{name}/fwd"], fns[f"{name}/fwd_bwd"] = _head_fns(perf, head, nhwc, name == "compiled", cfg)
        if name == "compiled":   # first calls: trace + compile (or cache load), timed on their own
            fns[f"{name}/fwd"]()
            fns[f"{name}/fwd_bwd"]()
            compile_s = {"fwd": fns[f"{name}/fwd"].compiled.compile_s,
                         "fwd_bwd": fns[f"{name}/fwd_bwd"].compiled.compile_s}
    threads = torch.get_num_threads()
    peak = cpu_peak(threads) if device.type == "cpu" else {"fp32_gflops": None, "bf16_gflops": None,
                                                           "how": "not estimated for GPUs"}
    console.err.print(f"bench head: batch {b} at {size[0]}x{size[1]}, {reps} repeats, {threads} threads, "
                      f"{flop['fwd'] / 1e6:.1f} MFLOP/frame forward; auto = {paths['auto'].describe()}")
    med = interleaved_medians(fns, repeats=reps, warmup=1)
    rows = {}
    for name, perf in paths.items():
        pk = peak["bf16_gflops"] if perf.dtype is not None and peak["bf16_gflops"] else peak["fp32_gflops"]
        row = {"path": perf.describe() + (", compiled" if name == "compiled" else ""), "peak_gflops": pk}
        for kind in ("fwd", "fwd_bwd"):
            fps = b / med[f"{name}/{kind}"]
            row[f"{kind}_fps"] = fps
            row[f"{kind}_gflops"] = fps * flop[kind] / 1e9
            row[f"{kind}_fraction_of_peak"] = fps * flop[kind] / 1e9 / pk if pk else None
        rows[name] = row
        frac = row["fwd_bwd_fraction_of_peak"]
        console.out.print(f"{name:14s} fwd {row['fwd_fps']:8.1f} frames/s  fwd+bwd {row['fwd_bwd_fps']:8.1f} frames/s"
                          + (f"  ({100 * frac:4.1f} % of peak)" if frac else "") + f"  [{row['path']}]")
    speed = {k: rows["auto"][f"{k}_fps"] / rows["plain"][f"{k}_fps"] for k in ("fwd", "fwd_bwd")}
    console.out.print(f"auto / plain: fwd {speed['fwd']:.2f}x  fwd+bwd {speed['fwd_bwd']:.2f}x; peak {peak['how']}")
    comp = ceiling = None
    if "compiled" in rows:
        comp = {k: rows["compiled"][f"{k}_fps"] / rows["auto"][f"{k}_fps"] for k in ("fwd", "fwd_bwd")}
        # the most any compiled graph could give over auto: frames/s at the peak of the compiled path's precision
        pk = rows["compiled"]["peak_gflops"]
        ceiling = {k: pk * 1e9 / flop[k] / rows["auto"][f"{k}_fps"] for k in ("fwd", "fwd_bwd")} if pk else None
        at_peak = (f"; at the peak at most fwd {ceiling['fwd']:.2f}x, fwd+bwd {ceiling['fwd_bwd']:.2f}x"
                   if ceiling else "")
        console.out.print(f"compiled / auto: fwd {comp['fwd']:.2f}x (target 3x)  fwd+bwd {comp['fwd_bwd']:.2f}x "
                          f"(target 1.5x){at_peak}; compile (first call, not in the medians): fwd "
                          f"{compile_s['fwd']:.1f} s, fwd+bwd {compile_s['fwd_bwd']:.1f} s")
    out = {"input_size": list(size), "batch": b, "repeats": reps, "threads": threads, "device": str(device),
           "mflop_per_frame": {k: v / 1e6 for k, v in flop.items()}, "peak": peak, "paths": rows,
           "speedup_auto": speed, "target_speedup_fwd_bwd": 3.0, "meets_target": speed["fwd_bwd"] >= 3.0,
           "speedup_compiled_vs_auto": comp, "compiled_vs_auto_at_peak": ceiling, "compile_s": compile_s or None,
           "compiled_meets_target": None if comp is None else (comp["fwd"] >= 3.0 and comp["fwd_bwd"] >= 1.5)}
    if int(cfg.bench.head_policy_batch) > 0:
        out["policy_step"] = policy_steps(cfg, device, size, reps)
        ps = out["policy_step"]
        console.out.print(f"policy step ({ps['batch']} cars, {ps['cell']}): plain {ps['plain']['steps_per_s']:.1f} "
                          f"steps/s, auto {ps['auto']['steps_per_s']:.1f} steps/s"
                          + (f", compiled {ps['compiled']['steps_per_s']:.1f} steps/s" if "compiled" in ps else ""))
        for name in ("plain", "auto", "compiled"):
            if name in ps:
                parts = ps[name]["parts_ms_per_step"]
                console.out.print(f"  {name:9s} per step: " + ", ".join(f"{k} {v:.2f} ms" for k, v in parts.items())
                                  + f"; slowest: {ps[name]['slowest_part']}")
    return out
