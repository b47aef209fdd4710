"""The world contract: the checkpoint carries the dt, camera and image size of its data, and simulate and
saliency refuse (one line, exit 2, nothing written) a world that differs; older checkpoints get a warning."""
from __future__ import annotations

import pytest
import torch

from synbench.config import compose
from synbench.contract import check_world, contract_of_data, contract_of_roadsim, ingest_geometry
from synbench.errors import UserError
from synbench.io import read_frames, write_frames
from synbench.training import train
from tests.conftest import run_cli
from tests.test_train_support import make_dataset, tiny_overrides

SMOKE = contract_of_roadsim(compose(["experiment=smoke"]))   # 32x80 px, dt 0.1 s
CAM = {"fx": 40.0, "fy": 40.0, "cx": 40.0, "cy": 16.0, "height_m": 1.4, "pitch_rad": 0.1}
TRAINED = {"image_size": [32, 80], "camera": CAM, "dt": 0.1, "crop": None, "resize": None}


def test_equal_worlds_pass_and_unknown_keys_are_not_compared():
    assert check_world(TRAINED, dict(TRAINED), "ck.pt", "sim=roadsim") is None
    assert check_world(TRAINED, {"image_size": [32, 80]}, "ck.pt", "sim=roadsim") is None
    assert check_world(TRAINED, {**TRAINED, "dt": 0.102}, "ck.pt", "sim=replay") is None   # frame jitter, < 5 %


@pytest.mark.parametrize("world, needle", [
    ({"image_size": [24, 64]}, "image_size 32x80 vs 24x64"),
    ({"camera": {**CAM, "fx": 30.0}}, "camera.fx 40 vs 30"),
    ({"dt": 0.05}, "dt 0.1 s vs 0.05 s"),
    ({"crop": [0, 10, 80, 42]}, "crop None vs [0, 10, 80, 42]"),
])
def test_a_differing_key_is_one_line_naming_checkpoint_and_key(world, needle):
    with pytest.raises(UserError) as e:
        check_world(TRAINED, {**TRAINED, **world}, "runs/x/checkpoint.pt", "sim=roadsim")
    msg = str(e.value)
    assert msg.startswith("runs/x/checkpoint.pt: ") and needle in msg and "\n" not in msg


def test_a_checkpoint_without_contract_gives_a_note():
    assert "no world contract" in check_world(None, TRAINED, "old.pt", "sim=roadsim")


def test_vista_resizing_its_frames_is_an_explicit_adaptation():
    from synbench.sim.worlds import world_contract
    world = world_contract(compose(["experiment=smoke", "sim=vista", "sim.camera_size=[64,160]"]))
    assert check_world(TRAINED, world, "ck.pt", "sim=vista") == "sim=vista adapts to ck.pt: image_size 32x80 vs 64x160"
    assert world_contract(compose(["experiment=smoke"])) == SMOKE


def test_contract_of_data_reads_size_dt_and_camera(root):
    p = make_dataset(root, size=(24, 32)) / "frames.parquet"
    assert contract_of_data(p) == {"image_size": [24, 32], "dt": pytest.approx(0.1)}   # camera {}: unknown
    images, cols, meta = read_frames(p)
    write_frames(p, images, cols, {**meta, "camera": CAM, "dt": 0.1, "crop": None, "resize": None})
    assert contract_of_data(p) == {**TRAINED, "image_size": [24, 32]}


def test_ingest_records_the_crop_and_resize_it_applied():
    assert ingest_geometry(compose(["source=sim"])) == {"crop": None, "resize": None}   # rendered at the camera size
    real = compose(["source=udacity", "data.crop=[0,60,320,140]", "data.size=[32,80]"])
    assert ingest_geometry(real) == {"crop": [0, 60, 320, 140], "resize": {"size": [32, 80], "interpolation": "area"}}
    assert ingest_geometry(compose(["source=udacity", "data.size=null"])) == {"crop": None, "resize": None}


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A tiny run trained on 32x80 frames with the smoke roadsim camera and dt (as `ingest` writes them)."""
    root = tmp_path_factory.mktemp("contract")
    p = make_dataset(root, size=(32, 80)) / "frames.parquet"
    images, cols, meta = read_frames(p)
    write_frames(p, images, cols, {**meta, "camera": SMOKE["camera"], "dt": 0.1, "crop": None, "resize": None})
    train(compose(tiny_overrides(root, "train.epochs=1", "train.max_steps_per_epoch=1")), root / "runs" / "t")
    return root / "runs" / "t" / "checkpoint.pt"


def _files(root):
    return sorted(p for p in root.rglob("*") if p.is_file())


def _simulate(root, ckpt, *more):
    return run_cli("simulate", "experiment=smoke", f"root={root}", f"checkpoint={ckpt}", "device=cpu", "threads=1",
                   "simulate.episodes=1", "simulate.steps=2", "simulate.seasons=[summer]",
                   "simulate.noise_levels=[0.0]", "simulate.figures=false", *more)


def test_the_checkpoint_carries_the_contract_of_its_data(checkpoint):
    world = torch.load(checkpoint, weights_only=True)["world"]
    assert world == {"image_size": [32, 80], "camera": pytest.approx(SMOKE["camera"]), "dt": 0.1,
                     "crop": None, "resize": None}


@pytest.mark.slow
@pytest.mark.parametrize("override, needle", [
    ("roadsim.camera.width=64", "image_size 32x80 vs 32x64"),
    ("roadsim.camera.hfov_deg=70", "camera.fx"),      # same size, another lens: the old size check let it through
    ("roadsim.dt=0.05", "dt 0.1 s vs 0.05 s"),
])
def test_simulate_refuses_a_world_that_differs(checkpoint, root, override, needle):
    r = _simulate(root, checkpoint, override)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert str(checkpoint) in lines[0] and needle in lines[0]
    assert _files(root) == []


@pytest.mark.slow
def test_saliency_refuses_a_camera_that_differs(checkpoint, root):
    r = run_cli("saliency", "experiment=smoke", f"root={root}", f"checkpoint={checkpoint}", "device=cpu",
                "saliency.source=roadsim", "saliency.frames=2", "roadsim.camera.hfov_deg=70")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "camera.fx" in lines[0], r.stderr
    assert _files(root) == []


@pytest.mark.slow
def test_the_world_it_was_trained_for_drives_and_an_old_checkpoint_warns(checkpoint, root):
    r = _simulate(root, checkpoint)
    assert r.returncode == 0 and "world contract" not in r.stderr, r.stderr
    ckpt = torch.load(checkpoint, weights_only=True)
    del ckpt["world"]                                   # as checkpoints were before they carried one
    old = root / "old.pt"
    torch.save(ckpt, old)
    r = _simulate(root, old, "overwrite=true")
    warn = [line for line in r.stderr.splitlines() if "world contract" in line]
    assert r.returncode == 0 and len(warn) == 1 and str(old) in warn[0], r.stderr


@pytest.mark.slow
def test_replay_refuses_a_recording_at_another_frame_rate(checkpoint, root):
    from tests.test_replay import straight_recording
    images, cols = straight_recording(n=30)
    images = images[:, :1, :1].repeat(32, 1).repeat(80, 2)         # 32x80, the size it was trained on
    cols["t"] = cols["t"] / 2                                        # 20 frames/s, trained at 10
    p = root / "rec" / "frames.parquet"
    write_frames(p, images, cols, {"camera": SMOKE["camera"]})
    before = _files(root)
    r = _simulate(root, checkpoint, "sim=replay", f"sim.path={p}", "sim.split=null")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "dt 0.1 s vs 0.05 s" in lines[0], r.stderr
    assert _files(root) == before
