"""``synbench bench train``: training throughput per network and the cell's share of a train step.

For each network of the experiment preset (cfg.networks; the paper's five by default), and one NCP-19
network of each cell in bench.train_cells not among them (every cell by default), one full train
step (head + cell forward, backward, grad clip, AdamW step) on a batch of train.batch_size x
train.seq_len random frames, against the same step with the head alone (head -> Linear(64, 1) per
frame, the cell removed). Timed round-robin (medians over bench.repeats), so machine noise hits all
alike. cell_overhead = (t_policy - t_head) / t_head, the target <= 0.25; cell_share = (t_policy - t_head) / t_policy.
Input size: the ingested data/sim-summer frames if present, else roadsim.camera, else 78 x 200; then
each of bench.train_sizes (default 48 x 128 and 78 x 200), every figure per size under ``by_size``.
"""
from __future__ import annotations

import math
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from synbench import console
from synbench.bench.timing import interleaved_medians
from synbench.io import read_meta
from synbench.networks import network_id
from synbench.policy import build_policy
from synbench.seeding import resolve_device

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
        c = OmegaConf.create({**base, "model": {**_group("model", n["model"]), **(base["model"] if n["model"] == cfg.model.name else {})},
                              "wiring": _group("wiring", n["wiring"]), "size": int(n["size"])})
        pol = build_policy(c, (h, w), device)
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


def run(cfg: DictConfig) -> dict:
    """The data's frame size first (its figures at the top level), then each of bench.train_sizes besides it
    (under ``by_size``, keyed "HxW", the data's size included)."""
    device = resolve_device(str(cfg.device))
    (h, w), source = input_size(cfg)
    sizes = [(h, w)] + [tuple(int(v) for v in s) for s in (cfg.bench.get("train_sizes") or [])]
    by_size = {}
    for sh, sw in dict.fromkeys(sizes):          # in order, without repeats
        by_size[f"{sh}x{sw}"] = _time_size(cfg, sh, sw, device)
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


def _group(group: str, name: str) -> dict:
    """The composed yaml of conf/<group>/<name>.yaml (its defaults for that option)."""
    from synbench.config import compose
    return OmegaConf.to_container(compose([f"{group}={name}"])[group], resolve=True)
