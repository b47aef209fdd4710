"""One continuous drive in Udacity layout (rendered by roadsim) through ingest -> augment -> train
(smoke) -> evaluate -> simulate sim=replay, each stage's outputs checked against the others."""
from __future__ import annotations

import math

import numpy as np
import pytest

from synbench.config import compose
from synbench.io import read_frames, read_parquet
from tests import fixtures_recordings as fx

FRAMES, BLOCK_S, GUARD_S = 400, 10.0, 1.0     # 40 s at 0.1 s: 4 blocks, one of them val


@pytest.fixture(scope="module")
def lap(tmp_path_factory):
    root = tmp_path_factory.mktemp("lap")
    fx.roadsim_driving_log(root / "raw", FRAMES)
    # the platform keys of the rendering camera (roadsim smoke: hfov 50 deg, pitch 6 deg) and the split
    ov = [f"root={root}", "experiment=smoke", "source=udacity", f"path={root / 'raw'}", "data.name=lap",
          "data.camera.hfov_deg=50", f"platform.camera_pitch_rad={math.radians(6)}",
          f"data.block_s={BLOCK_S}", f"data.guard_s={GUARD_S}", "device=cpu", "threads=1"]
    return root, ov


def test_continuous_udacity_drive_end_to_end(lap):
    from synbench.sim.replay import replay_worlds
    from synbench.stages import augment, evaluate, ingest, simulate, train
    from synbench.training import dataset_dirs
    from synbench.training_data import load_datasets

    root, ov = lap
    cfg = compose(ov)
    # ingest: every frame kept, labels as rendered, whole val block with guard frames around it
    s = ingest.run(cfg)
    images, df, meta = read_frames(root / "data" / "lap" / "frames.parquet")
    eps = read_parquet(root / "data" / "lap" / "episodes.parquet")
    truth = np.load(root / "raw" / "truth.npz")
    assert s["frames"] == len(df) == len(images) == FRAMES and sum(s["frames_by_split"].values()) == FRAMES
    np.testing.assert_allclose(df["curvature"], truth["curvature"], atol=1e-6)
    np.testing.assert_allclose(df["speed"], truth["speed"], rtol=1e-6)
    assert s["frames_by_split"]["val"] == BLOCK_S / 0.1 and s["frames_by_split"]["guard"] > 0
    lo, hi = np.percentile(truth["curvature"], [0.5, 99.5]) * 1000
    assert s["curvature_p0.5_per_km"] == pytest.approx(lo, abs=1e-3) and s["curvature_p99.5_per_km"] == pytest.approx(hi, abs=1e-3)
    split_of = eps.set_index("episode")["split"]
    frame_split = split_of.loc[df["episode"]].to_numpy()
    drive_t = eps.set_index("episode")["drive_t_s"].loc[df["episode"]].to_numpy() + df["t"].to_numpy()
    np.testing.assert_allclose(drive_t, truth["t"], atol=1e-6)          # episodes are the drive in time order
    t_val, t_train = drive_t[frame_split == "val"], drive_t[frame_split == "train"]
    assert np.abs(t_train[:, None] - t_val[None, :]).min() > GUARD_S    # no training frame beside a val frame

    # augment: recorded episodes copied, recovery snippets keep their parent's split
    a = augment.run(cfg)
    _, adf, _ = read_frames(root / "data" / "lap-aug" / "frames.parquet")
    aeps = read_parquet(root / "data" / "lap-aug" / "episodes.parquet")
    assert a["frames_in"] == FRAMES and a["frames_out"] == len(adf) == FRAMES + a["gpl_frames"]
    assert (aeps["split"].to_numpy() == split_of.loc[aeps["parent"]].to_numpy()).all()
    assert (root / "results" / "figures" / "gpl_lap.png").is_file()

    # train: the windows it draws hold only training frames of the recording and of its train snippets
    data = load_datasets([d for d, _ in dataset_dirs(cfg)], 1.0, [x for _, x in dataset_dirs(cfg)])
    tr = data.select("train")
    T = int(cfg.train.seq_len)
    for epoch in range(int(cfg.train.epochs)):
        w = data.train_windows(tr, T, int(cfg.seed), epoch)
        assert set(data.episodes.split[w[:, 0]]) == {"train"}
    base = data.episodes.part == 0
    assert data.episodes.length[base & (data.episodes.split == "train")].sum() == s["frames_by_split"]["train"]
    assert data.episodes.length[base & (data.episodes.split == "val")].sum() == s["frames_by_split"]["val"]
    t = train.run(cfg)
    assert math.isfinite(t["best_val_loss"])
    ev = evaluate.run(cfg)                       # open loop on exactly the val block's frames
    assert ev["split"] == "val" and ev["seasons"]["other"]["n_frames"] == s["frames_by_split"]["val"]

    # simulate sim=replay: only the held-out (val) block is driven
    scfg = compose(ov + ["sim=replay", "simulate.noise_levels=[0.0]", "simulate.figures=false"])
    val_rows = set(np.flatnonzero(frame_split == "val"))
    for spec in replay_worlds(scfg, images.shape[1:3], [0.0]):
        assert all(set(range(a_, b_)) <= val_rows for a_, b_ in zip(spec.world.start, spec.world.stop))
    out = simulate.run(scfg)
    sim_eps = read_parquet(root / "runs" / str(cfg.run_name) / "simulate" / "episodes.parquet")
    assert len(sim_eps) == sum(c["episodes"] for c in out["conditions"]) >= 1
