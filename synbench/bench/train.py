"""``synbench bench train``: training throughput per network and the cell's share of a train step.

For each network of the experiment preset (cfg.networks; the paper's five by default), and one NCP-19
network of each cell in bench.train_cells not among them (every cell by default), one full train
step (head + cell forward, backward, grad clip, AdamW step) on a batch of train.batch_size x
train.seq_len random frames, against the same step with the head alone (head -> Linear(64, 1) per
frame, the cell removed). Timed round-robin (medians over bench.repeats), so machine noise hits all
alike. cell_overhead = (t_policy - t_head) / t_head, the target <= 0.25; cell_share = (t_policy - t_head) / t_policy.
Input size: the ingested data/sim-summer frames if present, else roadsim.camera, else 78 x 200; then
each of bench.train_sizes (default 48 x 128 and 78 x 200), every figure per size under ``by_size``.

With bench.train_parts, one train step of the first network as synbench.training runs it (the head compiled
for training unless perf.compile=false: auto compiles every real training) is also timed by part, medians over
bench.repeats: ``gather`` (the window's uint8 frames, SequenceData.gather on an in-memory synthetic
dataset), ``augment`` (photometric factors and the float copy), ``head`` and ``cell`` (their forwards),
``loss``, ``backward`` (head and cell), ``optimiser`` (clip, AdamW, constraints), and ``cell fwd+bwd``
(the cell alone on detached features, timed apart). The head's backward is backward minus the cell's own
backward (cell fwd+bwd - cell). The head's parts carry their FLOPs (2 x multiply-adds forward, 2 x (2 x
multiply-adds - the first conv's) backward: no input gradient) and their fraction of this CPU's fp32 FMA peak
(synbench.bench.head.cpu_peak, which the output states). The steps run in a fresh process, as a training does, and
their page faults are counted; with perf.keep_heap (synbench.seeding.keep_heap) the same steps in another fresh
process with glibc's default heap are the reference of the ratio printed under the parts.
"""
from __future__ import annotations

import math
import multiprocessing
import resource
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from synbench import console
from synbench.bench.timing import interleaved_medians
from synbench.io import read_meta
from synbench.networks import network_id
from synbench.policy import build_policy
from synbench.seeding import glibc, kept_heap, resolve_device

FALLBACK_SIZE = (78, 200)
TARGET = 0.25          # cell overhead over the head-alone step


def input_size(cfg: DictConfig) -> tuple[tuple[int, int], str]:
    """(H, W) of the default dataset and where it came from."""
    f = Path(cfg.paths.data) / f"{cfg.source}-summer" / "frames.parquet"
    if f.exists():
        m = read_meta(f)
        return (int(m["height"]), int(m["width"])), str(f)
    cam = cfg.get("roadsim", {}).get("camera", None)
    if cam is not None and cam.get("height") and cam.get("width"):
        return (int(cam.height), int(cam.width)), "roadsim.camera"
    return FALLBACK_SIZE, "fallback (docs/science.md §3 lineage crop)"


def _step_fn(model, params, forward, labels):
    opt = torch.optim.AdamW(params, lr=1e-3, weight_decay=1e-6)

    def step():
        opt.zero_grad(set_to_none=True)
        loss = ((forward() - labels) ** 2).mean()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 10.0)
        opt.step()
    return step


def meets(overhead: float, target: float = TARGET) -> bool:
    """overhead <= target, judged so that float rounding of an exact boundary (0.125 s over 0.100 s gives
    0.25000000000000006) counts as on target: a relative slack of 1e-9, far below any timer's resolution."""
    return overhead <= target or math.isclose(overhead, target, rel_tol=1e-9)


def _time_size(cfg: DictConfig, h: int, w: int, device) -> dict:
    """Train-step medians of cfg.networks and of the head alone at frames h x w -> the figures of one size."""
    b, t = int(cfg.train.batch_size), int(cfg.train.seq_len)
    g = torch.Generator().manual_seed(int(cfg.seed))
    nhwc = (torch.rand(b * t, h, w, 3, generator=g) * 255).to(torch.uint8)
    frames = nhwc.to(device).permute(0, 3, 1, 2).float().div_(255.0).reshape(b, t, 3, h, w)
    labels = torch.randn(b, t, generator=g).to(device)
    networks = bench_networks(cfg)
    fns, info = {}, {}
    base = OmegaConf.to_container(cfg, resolve=True)
    head_policy = None
    for n in networks:
        pol = build_policy(_network_cfg(cfg, base, n), (h, w), device)
        name = network_id(n["model"], n["wiring"], n["size"])
        fns[name] = _step_fn(pol, list(pol.parameters()), lambda p=pol: p.forward_sequence(frames)[0], labels)
        info[name] = pol.net.counts()
        head_policy = head_policy or pol
    # the head alone: same head architecture and precision path, a per-frame Linear readout instead of a cell
    head_only = build_policy(OmegaConf.create(base), (h, w), device)
    readout = torch.nn.Linear(head_only.head.out_features, 1).to(device)
    fns["head"] = _step_fn(head_only, list(head_only.head.parameters()) + list(readout.parameters()),
                           lambda: readout(head_only.features(frames.reshape(b * t, 3, h, w))).reshape(b, t), labels)
    reps = int(cfg.bench.repeats)
    console.err.print(f"bench train: {len(fns)} train steps of {b}x{t} frames at {h}x{w}, {reps} repeats each, "
                      f"{torch.get_num_threads()} threads, head path: {head_policy.perf.describe()}")
    med = interleaved_medians(fns, repeats=reps, warmup=1)
    t_head = med["head"]
    rows = {}
    for name in info:
        tm = med[name]
        over = (tm - t_head) / t_head
        rows[name] = {"step_s": tm, "frames_per_s": b * t / tm, "cell_overhead": over,
                      "cell_share": (tm - t_head) / tm, "params": info[name].get("params"), "meets_target": meets(over)}
        console.out.print(f"{h}x{w} {name:16s} {b * t / tm:7.1f} frames/s  step {tm * 1e3:7.1f} ms  "
                          f"cell {100 * over:+5.1f} % of the head, {100 * (tm - t_head) / tm:+5.1f} % of the step")
    console.out.print(f"{h}x{w} {'head alone':16s} {b * t / t_head:7.1f} frames/s  step {t_head * 1e3:7.1f} ms")
    return {"input_size": [h, w], "head_step_s": t_head, "head_frames_per_s": b * t / t_head, "networks": rows,
            "head_path": head_policy.perf.describe()}


PARTS = ("gather", "augment", "head", "cell", "loss", "backward", "optimiser")
EPISODES, EPISODE_FRAMES = 8, 250     # the synthetic dataset the parts' windows are gathered from


def _synthetic_data(h: int, w: int, seed: int):
    """A SequenceData of EPISODES train episodes of random uint8 frames (h, w) and labels."""
    from synbench.training_data import Episodes, Part, SequenceData
    rng = np.random.default_rng(seed)
    n = EPISODES * EPISODE_FRAMES
    part = Part(Path("synthetic"), rng.integers(0, 256, (n, h, w, 3), dtype=np.uint8),
                rng.standard_normal(n).astype(np.float32), np.full(n, "summer", object))
    e = np.arange(EPISODES)
    eps = Episodes(np.zeros(EPISODES, int), e * EPISODE_FRAMES, np.full(EPISODES, EPISODE_FRAMES),
                   np.full(EPISODES, "train", object), np.full(EPISODES, "summer", object))
    return SequenceData([part], [np.arange(n)], eps)


def part_rows(med: dict[str, float], macs: int, first: int, frames: int, peak_gflops: float | None) -> dict:
    """Median seconds per part (PARTS and "cell fwd+bwd") -> rows {part: {ms, share of the step[, gflop, gflops,
    fraction_of_peak]}}, adding "head backward" (backward - the cell's own backward) and "head fwd+bwd", whose
    FLOPs come from the head's ``macs`` multiply-adds a frame (``first`` of them in its first conv) x ``frames``."""
    med = dict(med)
    step = sum(med[k] for k in PARTS)
    med["head backward"] = max(med["backward"] - (med["cell fwd+bwd"] - med["cell"]), 0.0)
    med["head fwd+bwd"] = med["head"] + med["head backward"]
    flop = {"head": 2.0 * macs * frames, "head backward": 2.0 * (2 * macs - first) * frames}
    flop["head fwd+bwd"] = flop["head"] + flop["head backward"]
    rows = {}
    for k in (*PARTS, "cell fwd+bwd", "head backward", "head fwd+bwd"):
        r = {"ms": 1e3 * med[k], "share": med[k] / step}
        if k in flop and med[k] > 0:
            gflops = flop[k] / 1e9 / med[k]
            r.update(gflop=flop[k] / 1e9, gflops=gflops, fraction_of_peak=gflops / peak_gflops if peak_gflops else None)
        rows[k] = r
    return rows


def _step_times(cfg_c: dict, h: int, w: int, device: str, keep: bool, threads: int) -> dict:
    """In a process of its own: two warm-up steps (the compile happens in the first) and bench.repeats timed train
    steps of cfg.networks[0] at h x w with the heap kept or not (synbench.seeding.keep_heap) -> {"times": {part:
    [seconds a timed step]}, "faults": page faults a timed step, "macs": (the head's multiply-adds a frame, those of
    its first conv), "compiled", "why", "name"}."""
    from synbench.bench.head import head_macs
    from synbench.perception.compiled import compile_mode
    from synbench.seeding import set_threads
    from synbench.training import _frames, _train_step

    cfg = OmegaConf.create(cfg_c)
    set_threads(threads)
    device = torch.device(device)
    b, t = int(cfg.train.batch_size), int(cfg.train.seq_len)
    n = bench_networks(cfg)[0]
    torch.manual_seed(int(cfg.seed))
    policy = build_policy(_network_cfg(cfg, cfg_c, n), (h, w), device).train()
    data = _synthetic_data(h, w, int(cfg.seed))
    mode = compile_mode(cfg)                     # auto compiles every real training (> perf.auto_min_frames frames)
    compiled, why = mode != "false", f"perf.compile={mode}"
    if compiled:
        policy.compile_head("training", strict=False, cfg=cfg)
    params = [p for p in policy.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=1e-4, weight_decay=float(cfg.train.weight_decay))
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 1.0)
    pcfg = cfg.train.photometric if bool(cfg.train.photometric.enabled) else None
    reps = int(cfg.bench.repeats)
    eps = np.arange(EPISODES)
    times: dict[str, list[float]] = {k: [] for k in (*PARTS, "cell fwd+bwd")}
    faults = 0
    with kept_heap(keep):
        for i in range(reps + 2):
            timer: dict[str, float] = {}
            f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
            w_ = data.train_windows(eps, t, int(cfg.seed), i)[:b]
            t0 = time.perf_counter()
            frames, labels = data.gather(w_[:, 0], w_[:, 1], t)
            t1 = time.perf_counter()
            x = _frames(frames, pcfg, int(cfg.seed), 0, i, device)
            timer["gather"], timer["augment"] = t1 - t0, time.perf_counter() - t1
            _train_step(policy, opt, sched, params, x, torch.from_numpy(labels).to(device), 1.0,
                        float(cfg.train.grad_clip), 0, i, Path("bench"), timer)
            with torch.no_grad():
                u = policy.features(x.reshape(b * t, *x.shape[2:])).reshape(b, t, -1)
            u.requires_grad_(True)
            t0 = time.perf_counter()
            policy.net(u)[0].sum().backward()
            timer["cell fwd+bwd"] = time.perf_counter() - t0
            opt.zero_grad(set_to_none=True)
            if i >= 2:
                for k, v in timer.items():
                    times[k].append(v)
                faults += resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0
    return {"times": times, "faults": faults / reps, "macs": head_macs(policy.head), "compiled": compiled, "why": why,
            "name": network_id(n["model"], n["wiring"], n["size"])}


def _in_own_process(fn, *args):
    """fn(*args) in a fresh spawned process: glibc's heap as a new process has it, no state of this one."""
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(fn, *args).result()


def _parts(cfg: DictConfig, h: int, w: int, device) -> dict:
    """One train step of cfg.networks[0] at h x w by part (module docstring) -> {"parts": {part: {ms, share,
    gflop, gflops, fraction_of_peak}}, ...}. The steps run in a process of their own, as a training does, with the
    heap as perf.keep_heap says; where it says keep, the same steps in another fresh process with glibc's default
    heap are the reference of the ratio printed."""
    from synbench.bench.head import cpu_peak

    b, t = int(cfg.train.batch_size), int(cfg.train.seq_len)
    base = OmegaConf.to_container(cfg, resolve=True)
    args = (base, h, w, str(device))
    kept = bool(cfg.perf.keep_heap)
    heap = None
    if kept:
        ref = _in_own_process(_step_times, *args, False, torch.get_num_threads())
        heap = {"default_step_ms": 1e3 * sum(statistics.median(ref["times"][k]) for k in PARTS),
                "default_faults_per_step": ref["faults"]}
    run = _in_own_process(_step_times, *args, kept, torch.get_num_threads())
    times, faults, compiled, why = run["times"], run["faults"], run["compiled"], run["why"]
    kept = kept and glibc() is not None
    reps = int(cfg.bench.repeats)
    med = {k: statistics.median(v) for k, v in times.items()}
    peak = cpu_peak(torch.get_num_threads()) if device.type == "cpu" else {"fp32_gflops": None, "how": str(device)}
    pk = peak["fp32_gflops"]
    frames_n = b * t
    rows = part_rows(med, *run["macs"], frames_n, pk)
    step = sum(med[k] for k in PARTS)
    name = run["name"]
    console.out.print(f"{h}x{w} one train step of {name} by part ({b}x{t} frames, {reps} repeats, "
                      f"head {'compiled' if compiled else 'eager'}: {why}); fp32 peak {pk or float('nan'):.0f} GFLOP/s: {peak['how']}")
    for k, r in rows.items():
        extra = (f"  {r['gflop']:6.2f} GFLOP  {r['gflops']:6.1f} GFLOP/s" +
                 (f"  {100 * r['fraction_of_peak']:5.1f} % of peak" if r.get("fraction_of_peak") else "")) if "gflop" in r else ""
        console.out.print(f"  {k:14s} {r['ms']:8.1f} ms  {100 * r['share']:5.1f} % of the step{extra}")
    console.out.print(f"  {'step':14s} {1e3 * step:8.1f} ms  {frames_n / step:.0f} frames/s  {faults:.0f} page faults a step "
                      f"(perf.keep_heap={'true' if kept else 'false'})")
    if heap:
        heap.update(kept_step_ms=1e3 * step, kept_faults_per_step=faults, speedup=heap["default_step_ms"] / (1e3 * step))
        console.out.print(f"  heap kept: {heap['default_step_ms']:.1f} ms a step with glibc's default heap "
                          f"({heap['default_faults_per_step']:.0f} page faults), {1e3 * step:.1f} ms kept: "
                          f"{heap['speedup']:.2f}x")
    return {"network": name, "compiled": compiled, "compile_why": why, "step_ms": 1e3 * step,
            "frames_per_s": frames_n / step, "page_faults_per_step": faults, "heap": heap, "parts": rows, "peak": peak}


def run(cfg: DictConfig) -> dict:
    """The data's frame size first (its figures at the top level), then each of bench.train_sizes besides it
    (under ``by_size``, keyed "HxW", the data's size included)."""
    device = resolve_device(str(cfg.device))
    (h, w), source = input_size(cfg)
    sizes = [(h, w)] + [tuple(int(v) for v in s) for s in (cfg.bench.get("train_sizes") or [])]
    by_size = {}
    with kept_heap(bool(cfg.perf.keep_heap)):      # as a training has it
        for sh, sw in dict.fromkeys(sizes):          # in order, without repeats
            by_size[f"{sh}x{sw}"] = _time_size(cfg, sh, sw, device)
            if bool(cfg.bench.get("train_parts", True)):
                by_size[f"{sh}x{sw}"]["step_by_part"] = _parts(cfg, sh, sw, device)
    first = by_size[f"{h}x{w}"]
    return {"input_size": [h, w], "input_source": source, "batch": int(cfg.train.batch_size),
            "seq_len": int(cfg.train.seq_len), "repeats": int(cfg.bench.repeats), "threads": torch.get_num_threads(),
            "device": str(device), "head_path": first["head_path"], "head_step_s": first["head_step_s"],
            "head_frames_per_s": first["head_frames_per_s"], "networks": first["networks"],
            "target_cell_overhead": TARGET, "by_size": by_size}


def bench_networks(cfg: DictConfig) -> list[dict]:
    """cfg.networks (or the configured network), then an NCP-19 network of each cell of bench.train_cells
    ("all" = every registered cell) whose cell is not among them yet."""
    from synbench.neurons import CELLS

    nets = [dict(n) for n in (cfg.get("networks") or [{"model": cfg.model.name, "wiring": cfg.wiring.name, "size": cfg.size}])]
    cells = cfg.bench.get("train_cells", [])
    cells = CELLS.names() if cells == "all" else [str(c) for c in cells or []]
    have = {n["model"] for n in nets}
    for c in cells:
        CELLS.get(c)                                    # an unknown name: the registry's error lists the valid ones
        if c not in have:
            nets.append({"model": c, "wiring": "ncp", "size": 19})
            have.add(c)
    return nets


def _network_cfg(cfg: DictConfig, base: dict, n: dict) -> DictConfig:
    """The config ``base`` (cfg resolved) with network ``n``'s model, wiring and size (the model's own yaml, with
    cfg's model keys where it is cfg's model)."""
    model = {**_group("model", n["model"]), **(base["model"] if n["model"] == cfg.model.name else {})}
    return OmegaConf.create({**base, "model": model, "wiring": _group("wiring", n["wiring"]), "size": int(n["size"])})


def _group(group: str, name: str) -> dict:
    """The composed yaml of conf/<group>/<name>.yaml (its defaults for that option)."""
    from synbench.config import compose
    return OmegaConf.to_container(compose([f"{group}={name}"])[group], resolve=True)
