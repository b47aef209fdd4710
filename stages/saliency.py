"""saliency stage: VisualBackprop maps of a checkpoint's conv head on a fixed sample of test frames.

For each season the same ``saliency.frames`` frames (drawn from ``saliency.sample_seed``, so every run
sees the very same frames) are explained clean and at every noise level; frame i's noise comes from
``episode_generator(seed, i)``, the stream simulate gives episode i. Writes runs/<run>/saliency/ at
once (atomic folder; replacing it drops a stale ssim.parquet):

- maps.npz: ``maps`` float32 (K, H, W) in [0, 1] (|mask| scaled when ``saliency.abs``), ``raw`` float32
  (K, H, W) the unscaled masks (so the ssim stage can score both abs settings), ``inputs`` uint8
  (K, H, W, 3) (the noisy frames)
- saliency.parquet: one row per map: season, noise, frame, map_file, map_index, variant, abs, noise_std,
  origin (where the frame came from), curvature (1/m at that frame)
- grid.png (clean) and grid_noise<level>.png: input and overlaid mask, summer row above winter row
"""
from __future__ import annotations

import time

import numpy as np
import pandas as pd
import torch
from omegaconf import DictConfig

from synbench import console
from synbench.contract import check_world, contract_of_data, contract_of_roadsim
from synbench.errors import UserError
from synbench.io import atomic_path, provenance, read_frames, read_parquet, refuse_overwrite, write_parquet
from synbench.metrics.saliency import SaliencyRun
from synbench.networks import label, network_id
from synbench.paths import checkpoint_path, dataset_dir, run_dir
from synbench.perception.head import frames_to_tensor
from synbench.perception.noise import add_noise, episode_generator, noise_std
from synbench.perception.saliency_plot import saliency_grid
from synbench.perception.visualbackprop import VARIANTS, raw_mask, scale
from synbench.registry import Registry
from synbench.seeding import resolve_device, seed_everything

#: name -> fn(cfg, season, n, input_size) -> (frames uint8 (n, H, W, 3), info DataFrame with origin, curvature)
FRAME_SOURCES: Registry = Registry("saliency.source")


@FRAME_SOURCES.register("roadsim")
def roadsim_frames(cfg: DictConfig, season: str, n: int, input_size) -> tuple[np.ndarray, pd.DataFrame]:
    """n test roads (the split training never sees); car i spawns at a seeded arc length on road i and
    the expert drives it ``warmup_steps`` steps, so the frame shows a pose a driver actually takes."""
    from synbench.roadsim import Camera, Fleet, make_roads

    sc, seed = cfg.saliency, int(cfg.saliency.sample_seed)
    cam = Camera.from_cfg(cfg.roadsim.camera)
    if (int(cam.height), int(cam.width)) != tuple(input_size):
        raise UserError(f"roadsim.camera is {cam.height}x{cam.width} but the checkpoint's input size is "
                        f"{input_size[0]}x{input_size[1]}; use the roadsim preset it was trained on")
    roads = list(make_roads(cfg.roadsim, split="test", n=n, seed=seed))
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5A11]))
    s0 = np.array([rng.uniform(0.0, 0.5) * float(r.length) for r in roads])   # first half: room to drive on
    fleet = Fleet(roads, cam, cfg.roadsim, season=season, seed=seed)
    fleet.reset(s0=s0)
    for _ in range(int(sc.warmup_steps)):
        fleet.step(fleet.expert())
    st = fleet.state()
    info = pd.DataFrame({"origin": [f"roadsim test road {i} s={s:.1f}m" for i, s in enumerate(st["s"])],
                         "curvature": np.asarray(st["road_curvature"], dtype=np.float64)})
    return np.ascontiguousarray(fleet.observe()), info


@FRAME_SOURCES.register("dataset")
def dataset_frames(cfg: DictConfig, season: str, n: int, input_size) -> tuple[np.ndarray, pd.DataFrame]:
    """n frames drawn without replacement from the ``saliency.split`` episodes of a recording's season."""
    sc = cfg.saliency
    folder = _dataset_folder(cfg, season)
    images, cols, meta = read_frames(folder / "frames.parquet")
    eps = read_parquet(folder / "episodes.parquet", columns=["episode", "split"])
    keep = set(eps.loc[eps["split"] == str(sc.split), "episode"])
    rows = np.flatnonzero(cols["episode"].isin(keep).to_numpy() & (cols["season"] == season).to_numpy())
    if len(rows) < n:
        raise UserError(f"{folder}/frames.parquet: {len(rows)} {season} frames in split {sc.split!r}, "
                        f"saliency.frames={n} asked for")
    if images.shape[1:3] != tuple(input_size):
        raise UserError(f"{folder}/frames.parquet: frames are {images.shape[1]}x{images.shape[2]}, the checkpoint "
                        f"takes {input_size[0]}x{input_size[1]}")
    rng = np.random.default_rng(np.random.SeedSequence([int(sc.sample_seed), 0xDA7A]))
    pick = np.sort(rng.choice(rows, size=n, replace=False))
    info = pd.DataFrame({"origin": [f"{folder.name} episode {e} frame {f}" for e, f in
                                    zip(cols["episode"].to_numpy()[pick], cols["frame"].to_numpy()[pick])],
                         "curvature": cols["curvature"].to_numpy(np.float64)[pick]})
    return np.ascontiguousarray(images[pick]), info


def _dataset_folder(cfg: DictConfig, season: str):
    """The dataset folder saliency.source=dataset draws ``season``'s frames from."""
    sc = cfg.saliency
    names = [str(sc.dataset)] if sc.dataset else [f"{cfg.source}-{season}", f"{cfg.source}-all"]
    folder = next((dataset_dir(cfg, nm) for nm in names if (dataset_dir(cfg, nm) / "frames.parquet").exists()), None)
    if folder is None:
        raise UserError(f"saliency.source=dataset: no frames.parquet in {', '.join(str(dataset_dir(cfg, nm)) for nm in names)}")
    return folder


def source_contract(cfg: DictConfig, season: str) -> dict:
    """The world contract (synbench.contract) of the frames saliency.source shows for ``season``; no dt:
    saliency explains single frames."""
    source = str(cfg.saliency.source)
    if source == "roadsim":
        c = contract_of_roadsim(cfg)
    elif source == "dataset":
        c = contract_of_data(_dataset_folder(cfg, season) / "frames.parquet")
    else:
        return {}
    c.pop("dt", None)
    return c


def explain(head, frames: np.ndarray, stds: list[float], variant: str, seed: int, device, batch: int,
            absolute: bool = False):
    """frames uint8 (n, H, W, 3) -> maps float32 (L, n, H, W) (scaled, of |raw| when ``absolute``), raw
    masks float32 (L, n, H, W), noisy inputs uint8 (L, n, H, W, 3) for the L noise stds; frame i's noise
    is drawn from episode_generator(seed, i) on ``device``."""
    n = len(frames)
    maps = np.empty((len(stds), n, *frames.shape[1:3]), np.float32)
    raws = np.empty_like(maps)
    inputs = np.empty((len(stds), *frames.shape), np.uint8)
    for lv, std in enumerate(stds):
        for a in range(0, n, batch):
            x = frames_to_tensor(frames[a:a + batch], device=device)
            gens = [episode_generator(seed, i, device=device) for i in range(a, min(a + batch, n))]
            x = add_noise(x, std, gens)
            raw = raw_mask(head, x, variant)
            raws[lv, a:a + len(x)] = raw.cpu().numpy()
            maps[lv, a:a + len(x)] = scale(raw, absolute).cpu().numpy()
            inputs[lv, a:a + len(x)] = (x * 255).round().byte().permute(0, 2, 3, 1).cpu().numpy()
    return maps, raws, inputs


def _levels(sc) -> tuple[list[float], list[float]]:
    levels = [float(v) for v in sc.noise_levels]
    if len(set(levels)) != len(levels) or any(v < 0 for v in levels) or 0.0 not in levels:
        raise UserError(f"config key saliency.noise_levels={levels}: distinct levels >= 0, including 0.0")
    try:
        return levels, [noise_std(v, str(sc.noise_parameter)) for v in levels]
    except ValueError:
        raise UserError(f"config key saliency.noise_parameter={sc.noise_parameter!r}; valid: std, variance") from None


def run(cfg: DictConfig) -> dict:
    sc = cfg.saliency
    out = run_dir(cfg) / "saliency"
    refuse_overwrite(out / "saliency.parquet", bool(cfg.overwrite))
    VARIANTS.get(str(sc.variant))                   # fail on a bad name before loading anything
    source = FRAME_SOURCES.get(str(sc.source))
    levels, stds = _levels(sc)
    n = int(sc.frames)
    if n < 1 or int(sc.batch_size) < 1:
        raise UserError(f"config keys saliency.frames={n}, saliency.batch_size={sc.batch_size}: must be >= 1")
    seed_everything(int(cfg.seed))
    device = resolve_device(str(cfg.device))
    from synbench.policy import load_policy
    policy = load_policy(checkpoint_path(cfg), device=device)
    notes = [check_world(getattr(policy, "world", None), source_contract(cfg, str(season)), str(checkpoint_path(cfg)),
                         f"saliency.source={sc.source}") for season in sc.seasons]   # all checked before any work
    for note in dict.fromkeys(n for n in notes if n):
        console.err.print(f"[yellow]warning[/] {note}", soft_wrap=True)
    head = policy.head.eval()
    t0 = time.perf_counter()
    rows, maps, raws, inputs = [], [], [], []
    absolute = bool(sc.abs)
    for season in sc.seasons:
        frames, info = source(cfg, str(season), n, policy.input_size)
        m, r, x = explain(head, frames, stds, str(sc.variant), int(cfg.seed), device, int(sc.batch_size), absolute)
        for lv, (level, std) in enumerate(zip(levels, stds)):
            for i in range(n):
                rows.append({"season": str(season), "noise": level, "frame": i, "map_file": "maps.npz",
                             "map_index": len(rows), "variant": str(sc.variant), "abs": absolute, "noise_std": std,
                             "origin": info["origin"].iloc[i], "curvature": float(info["curvature"].iloc[i])})
        maps.append(m.reshape(-1, *m.shape[2:]))
        raws.append(r.reshape(-1, *r.shape[2:]))
        inputs.append(x.reshape(-1, *x.shape[2:]))
    wall = time.perf_counter() - t0
    index = pd.DataFrame(rows)
    net = network_id(str(cfg.model.name), str(cfg.wiring.name), int(cfg.size))
    meta = {**provenance(cfg), "kind": "saliency", "label": label(net), "run": str(cfg.run_name),
            "variant": str(sc.variant), "abs": absolute, "checkpoint": str(checkpoint_path(cfg))}
    result = SaliencyRun(meta["label"], index, np.concatenate(maps), np.concatenate(inputs), meta,
                         raw=np.concatenate(raws))
    shown = list(range(min(n, int(sc.plot_frames))))
    pngs = ["grid.png"] + [f"grid_noise{lv:g}.png" for lv in levels if lv > 0]
    with atomic_path(out) as tmp:                   # every file of the folder appears together
        tmp.mkdir()
        np.savez_compressed(tmp / "maps.npz", maps=result.maps, raw=result.raw, inputs=result.inputs)
        write_parquet(index, tmp / "saliency.parquet", meta)
        for lv, png in zip(levels, pngs):
            saliency_grid([result], tmp / png, noise=lv, frames=shown)
    summary = {"run": str(cfg.run_name), "label": meta["label"], "variant": str(sc.variant), "abs": absolute,
               "frames": n,
               "seasons": [str(s) for s in sc.seasons], "noise_levels": levels, "maps": int(len(index)),
               "height": int(result.maps.shape[1]), "width": int(result.maps.shape[2]),
               "seconds": wall, "maps_per_s": len(index) / wall if wall > 0 else float("nan"),
               "dir": str(out), "figures": [str(out / p) for p in pngs],
               "mean_saliency": {f"{s}/{lv:g}": float(result.maps[g["map_index"]].mean())
                                 for (s, lv), g in index.groupby(["season", "noise"])}}
    console.out.print(f"[green]saliency[/] {len(index)} {sc.variant} maps ({n} frames x {len(sc.seasons)} seasons x "
                      f"{len(levels)} noise levels) in {wall:.1f}s -> {out}")
    return summary
