"""`synbench saliency` and `synbench ssim` end to end on a tiny checkpoint and a small recording
(the dataset frame source, so the test needs no simulator), plus the figures the report calls."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from omegaconf import OmegaConf

from tests.conftest import last_json
from synbench.config import compose
from synbench.errors import UserError
from synbench.io import read_meta, read_parquet, write_frames, write_parquet
from synbench.metrics.saliency import load_saliency, map_ssim
from synbench.perception.noise import add_noise, episode_generator
from synbench.perception.saliency_plot import saliency_grid, ssim_bars
from synbench.policy import build_policy
from synbench.perception.visualbackprop import visualbackprop
from tests.test_visualbackprop import assert_within_rounding, rounding_tolerance

H, W = 24, 48


def _frames(n: int, winter: bool) -> np.ndarray:
    ys, xs = np.mgrid[0:H, 0:W] / np.array([H, W])[:, None, None]
    out = np.empty((n, H, W, 3), np.uint8)
    for i in range(n):
        c = 0.5 + 0.2 * np.sin(0.7 * i)
        road = np.abs(xs - c) < 0.05 + 0.35 * ys
        img = np.stack([0.9 * winter + 0.2 + 0 * ys, 0.9 * winter + 0.5 + 0 * ys, 0.9 * winter + 0.2 + 0 * ys])
        img[:, road] = 0.4
        img[:, ys < 0.25] = 0.8
        out[i] = (np.clip(img, 0, 1).transpose(1, 2, 0) * 255).astype(np.uint8)
    return out


def _dataset(root, season: str, n_per_ep: int = 6, episodes: int = 3) -> None:
    imgs = np.concatenate([_frames(n_per_ep, season == "winter")] * episodes)
    n = len(imgs)
    cols = {"episode": np.repeat(np.arange(episodes), n_per_ep), "frame": np.tile(np.arange(n_per_ep), episodes),
            "t": np.zeros(n), "curvature": np.linspace(-0.01, 0.01, n), "speed": np.full(n, 10.0),
            "x": np.zeros(n), "y": np.zeros(n), "yaw": np.zeros(n), "lateral_offset": np.zeros(n),
            "heading_error": np.zeros(n), "season": season}
    d = root / "data" / f"sim-{season}"
    write_frames(d / "frames.parquet", imgs, cols, {"camera": {}})
    write_parquet(pd.DataFrame({"episode": range(episodes), "split": ["train", "test", "test"],
                                "n_frames": n_per_ep, "season": season}), d / "episodes.parquet")


def _overrides(root, *more):
    return ["experiment=smoke", f"root={root}", "saliency.source=dataset", "saliency.frames=5", "device=cpu", *more]


def _checkpoint(root, *more):
    """A checkpoint in the train wing's format (random weights) -> (cfg, policy)."""
    cfg = compose(_overrides(root, *more))
    policy = build_policy(cfg, (H, W))
    path = root / "runs" / str(cfg.run_name) / "checkpoint.pt"
    path.parent.mkdir(parents=True)
    torch.save({"model": policy.state_dict(), "config": OmegaConf.to_container(cfg, resolve=True),
                "input_size": [H, W]}, path)
    return cfg, policy


@pytest.fixture
def trained(root):
    """One checkpoint and summer + winter recordings under root."""
    for s in ("summer", "winter"):
        _dataset(root, s)
    return _checkpoint(root)


def test_saliency_then_ssim_cli(root, trained, cli):
    cfg, policy = trained
    r = cli("ssim", *_overrides(root))                   # nothing to compare yet: one line, exit 2
    assert r.returncode == 2 and "saliency.parquet: no such file" in r.stderr and "Traceback" not in r.stderr
    r = cli("saliency", *_overrides(root), "--json")
    assert r.returncode == 0, r.stderr
    s = last_json(r.stdout)
    assert s["maps"] == 2 * 3 * 5 and (s["height"], s["width"]) == (H, W)
    sal = load_saliency(root / "runs" / str(cfg.run_name))
    assert sal.label == "LTC NCP-19" and sal.maps.shape == (30, H, W) and sal.inputs.shape == (30, H, W, 3)
    assert sal.maps.min() >= 0 and sal.maps.max() <= 1
    ix = sal.index
    assert list(ix.groupby(["season", "noise"]).size()) == [5] * 6
    # every map is the policy head's VisualBackprop of the stored frame with frame i's noise stream
    frames = _frames(6, False)                            # test episodes 1, 2 hold the same 6 frames
    for row in ix[(ix.season == "summer")].itertuples():
        src = int(row.origin.rsplit(" ", 1)[-1])
        x = torch.as_tensor(frames[src:src + 1]).permute(0, 3, 1, 2).float() / 255
        x = add_noise(x, row.noise_std, [episode_generator(0, row.frame)])
        # the stage ran frames in batches, in another process: equal up to float32 summation order
        assert_within_rounding(torch.as_tensor(sal.maps[row.map_index]), visualbackprop(policy.head, x)[0],
                               rounding_tolerance(policy.head, x)[0], f"map {row.map_index}")
    assert all(Path(png).exists() for png in s["figures"]) and len(s["figures"]) == 3

    r = cli("ssim", *_overrides(root), "--json")
    assert r.returncode == 0, r.stderr
    out = last_json(r.stdout)
    t = read_parquet(root / "runs" / str(cfg.run_name) / "saliency" / "ssim.parquet")
    assert list(t.columns) == ["season", "noise", "frame", "ssim", "ssim_noabs", "ssim_abs"] and len(t) == 2 * 2 * 5
    row = t.iloc[0]
    clean = ix[(ix.season == row.season) & (ix.noise == 0) & (ix.frame == row.frame)].map_index.item()
    noisy = ix[(ix.season == row.season) & (ix.noise == row.noise) & (ix.frame == row.frame)].map_index.item()
    assert row.ssim == pytest.approx(map_ssim(sal.maps[clean], sal.maps[noisy])) == pytest.approx(row.ssim_noabs)
    mm = [(a - a.min()) / (a.max() - a.min()) for a in np.abs(sal.raw[[clean, noisy]].astype(np.float64))]
    assert row.ssim_abs == pytest.approx(map_ssim(*mm))      # saliency.abs=true's maps, by hand
    c = {(d["season"], d["noise"]): d for d in out["conditions"]}
    assert c[("summer", 0.1)]["ssim_mean"] == pytest.approx(t[(t.season == "summer") & (t.noise == 0.1)].ssim.mean())
    assert read_meta(root / "runs" / str(cfg.run_name) / "saliency" / "ssim.parquet")["label"] == "LTC NCP-19"

    from synbench.stages import ssim
    with pytest.raises(UserError, match="exists"):
        ssim.run(cfg)


@pytest.mark.parametrize("override,message", [
    ("saliency.variant=gradcam", "ncp2020, original"),
    ("saliency.noise_levels=[0.1,0.2]", "saliency.noise_levels"),
    ("saliency.frames=50", "frames.parquet: 12 summer frames in split 'test'"),
    ("saliency.source=carla", "roadsim"),
    ("checkpoint=/nonexistent/c.pt", "no such checkpoint"),
])
def test_saliency_bad_inputs(root, trained, override, message):
    from synbench.stages import saliency
    with pytest.raises(UserError, match=message):
        saliency.run(compose(_overrides(root, override)))
    assert not (root / "runs" / str(trained[0].run_name) / "saliency").exists()   # nothing half-written


def test_report_figures_from_two_runs(root, trained):
    from synbench.stages import saliency, ssim

    other, _ = _checkpoint(root, "model=ctrnn", "wiring=fully", "size=64")
    dirs = []
    for cfg in (trained[0], other):
        saliency.run(cfg)
        summary = ssim.run(cfg)
        assert {c["noise"] for c in summary["conditions"]} == {0.1, 0.2}
        dirs.append(root / "runs" / str(cfg.run_name))
    grid = saliency_grid(dirs, root / "fig" / "saliency.png", noise=0.1)
    bars = ssim_bars(dirs, root / "fig" / "ssim.png")
    import matplotlib.image as mpimg
    for png in (grid, bars):
        img = mpimg.imread(png)
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 200 and img.std() > 0.05
    with pytest.raises(UserError, match="no maps at noise 0.3"):
        saliency_grid(dirs, root / "fig" / "x.png", noise=0.3)
    with pytest.raises(UserError, match="ssim.parquet"):
        ssim_bars([root / "runs" / "nope"], root / "fig" / "y.png")


def test_roadsim_sample_is_the_same_for_every_run_seed(root):
    from synbench.stages.saliency import roadsim_frames
    cfgs = [compose(["experiment=smoke", f"root={root}", f"seed={s}", "saliency.warmup_steps=5"]) for s in (0, 3)]
    size = (int(cfgs[0].roadsim.camera.height), int(cfgs[0].roadsim.camera.width))
    a, info = roadsim_frames(cfgs[0], "summer", 3, size)
    b, _ = roadsim_frames(cfgs[1], "summer", 3, size)
    w, _ = roadsim_frames(cfgs[0], "winter", 3, size)
    assert a.shape == (3, *size, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)               # the run's seed does not move the sample...
    assert np.abs(a.astype(int) - w).mean() > 10       # ...the season repaints the same roads
    assert len(set(info["origin"])) == 3 and np.isfinite(info["curvature"]).all()
    with pytest.raises(UserError, match="input size is 10x20"):
        roadsim_frames(cfgs[0], "summer", 3, (10, 20))
