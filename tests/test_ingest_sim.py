"""`synbench ingest source=sim`: a valid frames.parquet whose labels and poses agree with the world."""
import numpy as np
import pandas as pd
import pytest

from synbench.config import compose
from synbench.io import FRAME_COLUMNS, read_frames, read_parquet
from synbench.roadsim import RoadPack, make_roads
from tests.conftest import last_json, run_cli

TINY = ["experiment=smoke", "roadsim.dataset.train_episodes=2", "roadsim.dataset.val_episodes=1",
        "roadsim.dataset.frames=30", "roadsim.camera.height=16", "roadsim.camera.width=40"]


@pytest.fixture(scope="module")
def ingested(tmp_path_factory):
    root = tmp_path_factory.mktemp("ingest")
    out = {}
    for season in ("summer", "winter", "all"):
        r = run_cli("ingest", "source=sim", f"season={season}", f"root={root}", *TINY, "--json")
        assert r.returncode == 0, r.stderr
        out[season] = last_json(r.stdout)
    return root, out


def test_ingest_writes_a_valid_frames_file(ingested):
    root, out = ingested
    assert out["summer"]["frames"] == 90 and out["summer"]["episodes"] == 3
    images, df, meta = read_frames(root / "data" / "sim-summer" / "frames.parquet")
    assert images.shape == (90, 16, 40, 3) and images.dtype == np.uint8
    assert set(FRAME_COLUMNS) <= set(df.columns)
    assert np.isfinite(df[["t", "curvature", "speed", "x", "y", "yaw", "lateral_offset", "heading_error"]]).all().all()
    assert (df["season"] == "summer").all()
    cfg = compose(TINY)
    assert meta["camera"]["fx"] == pytest.approx(20 / np.tan(np.deg2rad(cfg.roadsim.camera.hfov_deg) / 2))
    assert meta["fps"] == pytest.approx(10.0)
    eps = read_parquet(root / "data" / "sim-summer" / "episodes.parquet")
    assert list(eps["split"]) == ["train", "train", "val"] and (eps["source"] == "sim").all()
    assert (eps["n_frames"] == 30).all()
    np.testing.assert_allclose(df.groupby("episode")["t"].max(), 2.9)


def test_poses_and_offsets_agree_with_the_rebuilt_roads(ingested):
    """Rebuild each episode's road from episodes.parquet and re-project the stored poses."""
    root, _ = ingested
    cfg = compose(TINY)
    _, df, _ = read_frames(root / "data" / "sim-winter" / "frames.parquet", with_images=False)
    eps = read_parquet(root / "data" / "sim-winter" / "episodes.parquet")
    for _, e in eps.iterrows():
        road = make_roads(cfg.roadsim, e["split"], 1, int(e["road_seed"]), start=int(e["road_id"]))[0]
        f = df[df["episode"] == e["episode"]]
        pack = RoadPack.of([road] * len(f))
        s, d = pack.project(f["x"].to_numpy(), f["y"].to_numpy(), pack.nearest_s(f["x"].to_numpy(), f["y"].to_numpy()))
        np.testing.assert_allclose(d - cfg.roadsim.road.lane_center_m, f["lateral_offset"], atol=1e-6)
        he = (f["yaw"].to_numpy() - road.heading_at(s) + np.pi) % (2 * np.pi) - np.pi
        np.testing.assert_allclose(he, f["heading_error"], atol=1e-6)
        # the label is what was driven: the commanded curvature tracks the road's (expert feed-forward)
        assert np.abs(f["curvature"].to_numpy() - road.curvature(s)).mean() < 0.003


def test_train_and_val_roads_differ_and_season_all_holds_both(ingested):
    root, out = ingested
    eps = read_parquet(root / "data" / "sim-all" / "episodes.parquet")
    assert list(eps["season"]) == ["summer"] * 3 + ["winter"] * 3
    assert out["all"]["frames"] == 180
    im_all, df_all, _ = read_frames(root / "data" / "sim-all" / "frames.parquet")
    im_s, df_s, _ = read_frames(root / "data" / "sim-summer" / "frames.parquet")
    im_w, df_w, _ = read_frames(root / "data" / "sim-winter" / "frames.parquet")
    np.testing.assert_array_equal(im_all[:90], im_s)
    np.testing.assert_array_equal(im_all[90:], im_w)
    pd.testing.assert_series_equal(df_all["curvature"][90:].reset_index(drop=True), df_w["curvature"])
    assert set(df_all["season"]) == {"summer", "winter"}
    summer_eps = read_parquet(root / "data" / "sim-summer" / "episodes.parquet")
    winter_eps = read_parquet(root / "data" / "sim-winter" / "episodes.parquet")
    assert summer_eps["road_seed"].iloc[0] != winter_eps["road_seed"].iloc[0]   # each season has its own roads


def test_ingest_refuses_too_short_roads_and_leaves_nothing(root):
    r = run_cli("ingest", "source=sim", f"root={root}", *TINY, "roadsim.dataset.frames=5000")
    assert r.returncode == 2 and "roadsim.road.length_m" in r.stderr
    assert len([l for l in r.stderr.splitlines() if l.strip()]) == 1
    assert not (root / "data").exists() or not any((root / "data").rglob("*.parquet"))
