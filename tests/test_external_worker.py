"""sim=external: the outside-world protocol (synbench/sim/worker_protocol.py) against in-process roadsim and
against workers that break it (tests/workers/faulty.py): every failure is one line naming the worker, exit 2."""
from __future__ import annotations

import glob
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from synbench.config import compose
from synbench.contract import contract_of_roadsim
from synbench.errors import UserError
from synbench.sim import worker_protocol as wp
from synbench.sim.external import external_contract, external_worlds, last_stats
from synbench.sim.worlds import roadsim_worlds
from tests.conftest import run_cli

FAULTY = str(Path(__file__).parent / "workers" / "faulty.py")
TINY = ["experiment=smoke", "device=cpu", "simulate.episodes=2", "simulate.steps=6", "simulate.seasons=[winter]",
        "simulate.noise_levels=[0.0,0.1]"]
REFERENCE = ["sim=external", "sim.worker=synbench.sim.worker_roadsim", "+sim.config.experiment=smoke"]


def _faulty(cls, *more):
    return compose(["experiment=smoke", "simulate.episodes=2", "simulate.seasons=[summer]", "sim=external",
                    f"sim.worker={FAULTY}:{cls}", "sim.timeout_s=1.5", *more])


def test_wire_round_trip_is_exact_and_refuses_inconsistent_arrays():
    a = {"frames": np.arange(2 * 3 * 4 * 3, dtype=np.uint8).reshape(2, 3, 4, 3), "x": np.array([0.1, -1e-300]),
         "live": np.array([True, False]), "episode": np.array([3, 7], np.int64)}
    prefix, hb, *bufs = wp.encode({"op": "frame", "work_s": 1e-4}, a)
    hl, pl = wp.PREFIX.unpack(prefix)
    payload = bytearray(b"".join(bytes(b) for b in bufs))
    assert hl == len(hb) and pl == len(payload) == a["frames"].nbytes + 16 + 2 + 16
    head, out = wp.decode(bytes(hb), payload)
    assert head["op"] == "frame" and head["work_s"] == 1e-4
    for k, v in a.items():
        assert out[k].dtype == v.dtype and np.array_equal(out[k], v)
    assert out["frames"].flags.writeable                         # the policy may take it as a tensor
    with pytest.raises(wp.ProtocolError, match="payload has"):
        wp.decode(bytes(hb), payload + b"\0")
    with pytest.raises(wp.ProtocolError, match="needs"):
        wp.decode(bytes(hb), payload[:-1])
    with pytest.raises(wp.ProtocolError, match="not JSON"):
        wp.decode(b"{op: frame}", bytearray())
    with pytest.raises(wp.ProtocolError, match="array spec"):
        wp.decode(b'{"op": "frame", "arrays": [["x", "O", [1]]]}', bytearray(8))   # no object dtype, no pickle
    with pytest.raises(wp.ProtocolError):
        wp.encode({"op": "x"}, {"o": np.array([None], dtype=object)})


@pytest.mark.parametrize("shm", ["true", "false"])   # frames through shared memory, or inline on the pipe
def test_reference_worker_gives_roadsim_frames_and_poses_bit_for_bit(shm):
    cfg, cfge = compose(TINY), compose(TINY + REFERENCE + [f"sim.shared_memory={shm}"])
    assert external_contract(cfge) == contract_of_roadsim(cfg)
    a = next(roadsim_worlds(cfg, (32, 80), [0.0, 0.1]))
    gen = external_worlds(cfge, (32, 80), [0.0, 0.1])
    b = next(gen)
    assert (b.episodes, b.steps, b.dt, b.season) == (a.episodes, a.steps, a.dt, a.season)
    rng = np.random.default_rng(0)
    for t in range(8):
        fa, fb = a.world.observe(), b.world.observe()
        assert fa.dtype == fb.dtype == np.uint8 and fa.shape == fb.shape == (4, 32, 80, 3)
        np.testing.assert_array_equal(fa, fb)
        sa, sb = a.world.state(), b.world.state()
        for k in ("t", "x", "y", "yaw", "lateral_offset", "heading_error", "road_curvature", "distance", "crashed"):
            np.testing.assert_array_equal(sa[k], sb[k], err_msg=k)
        np.testing.assert_array_equal(sa["at_end"], sb["done"])
        kappa = np.array([0.0, 0.15, -0.15, 0.0]) + rng.normal(0.0, 1e-3, 4)   # cars 1, 2 turn off the road
        a.world.step(kappa)
        b.world.step(kappa)
    assert a.world.state()["crashed"].tolist() == [False, True, True, False]   # the crash rule ran on both sides
    assert list(gen) == []
    assert glob.glob(f"/dev/shm/synbench-frames-{os.getpid()}-*") == []       # the frame file is gone once both mapped it
    s = last_stats()
    assert s["steps"] == 8 and s["cars"] == 4 and 0 < s["work_median_s"] < s["rtt_median_s"]


@pytest.mark.parametrize("shm", [True, False])
def test_a_world_that_takes_out_renders_into_the_shared_slot(shm):
    """reset / step with an ``out`` parameter get the slot of their reply (the frames are not copied in the
    worker); without shared memory they get none and their frames travel on the pipe."""
    gen = external_worlds(_faulty("IntoSlot", f"sim.shared_memory={shm}"), (8, 12), [0.0])
    w = next(gen).world
    for k in range(4):
        f = w.observe()
        assert f[0, 0, 0].tolist() == ([k, 1, k] if shm else [k, k, k]) and (f[1] == k).all()
        w.step(np.zeros(2))
    gen.close()


def test_render_into_out_is_the_same_bits_in_the_callers_array():
    from synbench.roadsim import Camera, Fleet, make_roads

    cfg = compose(["experiment=smoke"]).roadsim
    fleet = Fleet(make_roads(cfg, split="test", n=3, seed=0), Camera.from_cfg(cfg.camera), cfg, season="winter", seed=0)
    fleet.reset()
    ref = fleet.observe()
    buf = np.zeros((2, *ref.shape), np.uint8)
    got = fleet.observe(out=buf[1])
    assert np.shares_memory(got, buf[1]) and got.ctypes.data == buf[1].ctypes.data
    np.testing.assert_array_equal(buf[1], ref)
    assert not buf[0].any()
    with pytest.raises(ValueError, match=r"out is uint8\[3, 16"):
        fleet.observe(out=np.zeros((3, 16, 16, 3), np.uint8))


def test_reference_worker_gives_the_same_episodes_and_metrics():
    from synbench.policy import build_policy
    from synbench.sim.closedloop import simulate_policy

    torch.set_num_threads(1)
    out = []
    for extra in ([], REFERENCE):
        cfg = compose(TINY + extra)
        torch.manual_seed(0)
        policy = build_policy(cfg, (32, 80)).eval()
        out.append(simulate_policy(cfg, policy, "cpu"))
    (s1, e1, c1, _), (s2, e2, c2, _) = out
    assert len(s1) > 0 and len(e1) == 4
    pd.testing.assert_frame_equal(s1, s2, check_exact=True)
    pd.testing.assert_frame_equal(e1, e2, check_exact=True)
    pd.testing.assert_frame_equal(c1, c2, check_exact=True)


def test_an_unbatched_worker_is_stacked_and_its_crash_reason_kept():
    gen = external_worlds(_faulty("OneCar"), (4, 6), [0.0])
    spec = next(gen)
    w = spec.world
    for _ in range(4):
        w.step(np.zeros(2))
    assert [int(f[0, 0, 0]) for f in w.observe()] == [0, 1]          # car i drives episode i
    assert w.state()["crashed"].tolist() == [False, True] and w.reasons == [None, "collision"]
    np.testing.assert_allclose(w.state()["t"], [0.4, 0.3])             # the crashed car is no longer stepped
    gen.close()


@pytest.mark.parametrize("cls, needle", [
    ("CrashStart", "exited with status 3 before replying to hello; its last stderr line: CrashStart: the simulator"),
    ("CrashMid", "exited with status 4 before replying to step; its last stderr line: CrashMid: segmentation"),
    ("Raises", "failed in step: RuntimeError: road network has no lane 7"),
    ("Hang", "no reply to step within sim.timeout_s=1.5 s"),
    ("BadJson", "malformed reply to step: header is not JSON"),
    ("Huge", "malformed reply to step: header of 2 and payload of 4294967295 bytes"),
    ("WrongSize", "malformed reply to step: frames is uint8[2, 8, 10, 3], expected uint8[2, 8, 12, 3]"),
    ("NanPose", "malformed reply to step: heading_error has NaN or inf for a car still driving"),
    ("OldVersion", "speaks protocol version 99, synbench speaks 1"),
    ("Nope", "has no class Nope"),
])
def test_a_broken_worker_is_one_line_naming_it(cls, needle):
    cfg = _faulty(cls)
    with pytest.raises(UserError) as e:
        gen = external_worlds(cfg, (8, 12), [0.0])
        w = next(gen).world
        for _ in range(3):
            w.step(np.zeros(2))
    msg = str(e.value)
    assert msg.startswith(f"sim.worker={FAULTY}:{cls} (pid ") and needle in msg and "\n" not in msg, msg


def test_the_worker_helper_needs_only_the_standard_library_and_numpy():
    import ast
    import sys

    tree = ast.parse(Path(wp.__file__).read_text())
    mods = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    mods |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 0}
    assert mods - {"__future__", "numpy"} <= set(sys.stdlib_module_names), mods
    gen = external_worlds(_faulty("Isolated"), (8, 12), [0.0])
    assert next(gen).meta["worker_name"] == ""          # no synbench module was loaded in the worker
    gen.close()


def test_an_interpreter_that_cannot_start_is_one_line():
    with pytest.raises(UserError, match=r"^sim.worker=.*: cannot start sim.python=/nonexistent/python"):
        external_contract(_faulty("Good", "sim.python=/nonexistent/python"))


def test_the_worker_contract_is_checked_against_the_checkpoint():
    from synbench.contract import check_world
    with pytest.raises(UserError, match="dt 0.1 s vs 0.05 s"):
        check_world({"dt": 0.1, "image_size": [8, 12]}, external_contract(_faulty("SlowClock")), "ck.pt", "sim=external")
    with pytest.raises(UserError, match="frames are 8x12 .hello. but the checkpoint's input size is 32x80"):
        next(external_worlds(_faulty("Good"), (32, 80), [0.0]))
    with pytest.raises(UserError, match="sim.worker is empty"):
        external_contract(compose(["sim=external"]))


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A tiny run trained on 32x80 frames with the smoke roadsim camera and dt (as tests/test_contract.py makes it)."""
    from synbench.contract import contract_of_roadsim
    from synbench.io import read_frames, write_frames
    from synbench.training import train
    from tests.test_train_support import make_dataset, tiny_overrides

    smoke = contract_of_roadsim(compose(["experiment=smoke"]))
    root = tmp_path_factory.mktemp("external")
    p = make_dataset(root, size=(32, 80)) / "frames.parquet"
    images, cols, meta = read_frames(p)
    write_frames(p, images, cols, {**meta, "camera": smoke["camera"], "dt": 0.1, "crop": None, "resize": None})
    train(compose(tiny_overrides(root, "train.epochs=1", "train.max_steps_per_epoch=1")), root / "runs" / "t")
    return root / "runs" / "t" / "checkpoint.pt"


def _simulate(root, ckpt, *more):
    return run_cli("simulate", "experiment=smoke", f"root={root}", f"checkpoint={ckpt}", "device=cpu", "threads=1",
                   "simulate.episodes=1", "simulate.steps=3", "simulate.seasons=[summer]",
                   "simulate.noise_levels=[0.0]", "simulate.figures=false", "sim=external", *more)


@pytest.mark.parametrize("cls, needle", [("CrashMid", "exited with status 4"), ("Hang", "no reply to step"),
                                         ("OldVersion", "protocol version 99")])
def test_the_cli_exits_2_with_one_line_and_writes_nothing(checkpoint, root, cls, needle):
    r = _simulate(root, checkpoint, f"sim.worker={FAULTY}:{cls}", "sim.timeout_s=1.5",
                 "+sim.config.frame=[32,80]")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and needle in lines[0] and cls in lines[0], r.stderr
    assert sorted(p for p in root.rglob("*") if p.is_file()) == []


def test_the_cli_drives_the_reference_worker(checkpoint, root):
    r = _simulate(root, checkpoint, "sim.worker=synbench.sim.worker_roadsim", "+sim.config.experiment=smoke")
    assert r.returncode == 0, r.stderr
    # another world's results go beside roadsim's, never in its place (nor into DVC's roadsim metrics)
    assert [p.parent.name for p in root.rglob("episodes.parquet")] == ["simulate-external"]
    assert not list(root.rglob("conditions.json"))


def test_episode_flags_cross_the_wire_and_a_cut_short_episode_never_counts_as_safe():
    from synbench.sim.closedloop import EPISODE_FLAGS, conditions_table, drive, episode_rows

    assert wp.EPISODE_FLAGS == EPISODE_FLAGS          # the stdlib-only helper keeps its own copy of the names

    class Straight:                                   # a policy that steers 0 (frames unused)
        def reset(self, n):
            pass

        def step(self, frames, noise_std=0.0, generators=None):
            return np.zeros(len(frames)), np.zeros((len(frames), 1), np.float32)

    gen = external_worlds(_faulty("EndsEarly", "simulate.steps=6"), (8, 12), [0.0])
    spec = next(gen)
    ro = drive(spec.world, Straight(), [0.0], 2, spec.steps, spec.dt, 0)
    assert list(gen) == []
    # car 1 ended at step 2 = spawn_steps 6 - 4; its later crashed_vista came after it had stopped driving
    assert ro.flags["cut_short"].tolist() == [False, True] and ro.flags["crashed_vista"].tolist() == [True, False]
    assert ro.alive.sum(0).tolist() == [6, 2] and (ro.crash_step == -1).all()
    _, eps = episode_rows(ro, "summer", [0.0], 2, 0)
    assert eps["cut_short"].tolist() == [False, True]
    (c,) = conditions_table(eps).to_dict("records")
    # the cut-short episode is counted apart, not as a safe one: 1 full episode, no synbench crash, 1 by the other rule
    assert (c["episodes"], c["crashes"], c["cut_short"], c["crashes_vista"]) == (1, 0, 1, 1)
