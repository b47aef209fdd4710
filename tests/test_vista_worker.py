"""VISTA as a worker (``sim=external sim.worker=synbench/sim/worker_vista.py``) against ``sim=vista`` in-process.

The worker runs in a subprocess of this interpreter (``sim.python``, standing for a venv of its own) on the
roadsim trace that tests/test_vista_real.py exports; both paths drive the same VistaWorld code, so frames,
poses, flags and every table must agree exactly (measured: identical frames, EGL llvmpipe renders the same in
both processes). Skips only where VISTA or ffmpeg cannot be had; under CI=true it fails instead.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from synbench.config import compose
from synbench.errors import UserError
from synbench.sim import vista_adapter as va
from tests.test_vista_real import SMOKE, _vista, rec  # noqa: F401 - rec: the module-scoped export fixture

HERE = Path(__file__).resolve().parent
WORKER = str(HERE.parent / "synbench" / "sim" / "worker_vista.py")
COMMON = ["device=cpu", "simulate.noise_levels=[0.0,0.1]", "simulate.seasons=[summer]"]


def _cfgs(traces, worker=WORKER, episodes=2, seconds=3):
    """(sim=vista, sim=external through ``worker``) configs of the same drive on ``traces``."""
    t = f"[{','.join(traces)}]"
    common = SMOKE + COMMON + [f"simulate.episodes={episodes}", f"simulate.seconds={seconds}"]
    inproc = compose(common + ["sim=vista", f"sim.traces={t}"])
    ext = compose(common + ["sim=external", f"sim.worker={worker}", f"sim.python={sys.executable}",
                            f"+sim.config.traces={t}"])
    return inproc, ext


def test_frames_poses_and_cut_short_come_back_unchanged(rec, monkeypatch):
    """World level: the same cars (episode 1 started 2 s before its trace ends) step by step, frames bit for bit."""
    _, traces, _, _ = rec
    sys.path.insert(0, str(HERE / "workers"))
    try:
        import vista_late
    finally:
        sys.path.remove(str(HERE / "workers"))
    from synbench.sim.external import external_worlds, last_stats
    inproc, ext = _cfgs(traces[:1], str(HERE / "workers" / "vista_late.py"))
    monkeypatch.setattr(va, "start_locations", vista_late.late_starts)
    a = next(va.vista_worlds(inproc, (32, 80), [0.0, 0.1]))
    gen = external_worlds(ext, (32, 80), [0.0, 0.1])
    b = next(gen)
    assert (b.episodes, b.steps, b.dt) == (a.episodes, a.steps, a.dt) == (2, 30, 0.1)
    rng = np.random.default_rng(0)
    for t in range(a.steps):
        fa, fb = a.world.observe(), b.world.observe()
        assert fa.shape == fb.shape == (4, 32, 80, 3)
        np.testing.assert_array_equal(fa, fb, err_msg=f"step {t}")
        sa, sb = a.world.state(), b.world.state()
        for k in ("t", "x", "y", "yaw", "lateral_offset", "heading_error", "road_curvature", "distance",
                  "crashed", "done", "cut_short", "crashed_vista"):
            np.testing.assert_array_equal(sa[k], sb[k], err_msg=f"{k} at step {t}")
        kappa = sa["road_curvature"] + rng.normal(0.0, 2e-3, 4)     # near the recorded path, not on it
        a.world.step(kappa)
        b.world.step(kappa)
    st = b.world.state()
    # episode 1 (cars 1 and 3) reached the end of its trace after ~2 s: done and cut short, in both groups
    assert st["cut_short"].tolist() == [False, True, False, True] and st["done"].tolist() == [False, True, False, True]
    assert not st["crashed"].any()
    assert list(gen) == []
    assert last_stats()["steps"] == a.steps


def test_the_worker_gives_the_in_process_episodes_and_metrics(rec):
    """The same (untrained, seeded) policy through sim=vista and through the worker: identical tables."""
    _, traces, _, _ = rec
    from synbench.policy import build_policy
    from synbench.sim.closedloop import simulate_policy

    torch.set_num_threads(1)
    out = []
    for cfg in _cfgs(traces, episodes=2, seconds=2):
        torch.manual_seed(0)
        out.append(simulate_policy(cfg, build_policy(cfg, (32, 80)).eval(), "cpu"))
    (s1, e1, c1, _), (s2, e2, c2, _) = out
    assert len(e1) == 4 and len(s1) > 8 and {"cut_short", "crashed_vista"} <= set(e2)
    assert {"cut_short", "crashes_vista", "crashes_per_km"} <= set(c2)
    pd.testing.assert_frame_equal(s1, s2, check_exact=True)
    pd.testing.assert_frame_equal(e1, e2, check_exact=True)
    pd.testing.assert_frame_equal(c1, c2, check_exact=True)


def test_the_worker_refuses_a_season_or_key_it_does_not_have(rec):
    _, traces, _, _ = rec
    _vista()
    from synbench.sim.worker_vista import World
    with pytest.raises(UserError, match=r"sim.config.trace is not a key of the VISTA worker; valid: overrides"):
        World({"trace": traces}, 0, None, None)
    w = World({"traces": traces[:1]}, 0, None, None)
    assert w.info()["frame"] == [32, 80] and w.info()["crop"] is None      # the trace's size, no crop, no resize
    with pytest.raises(UserError, match=r"season 'summer' .sim.config.season., not 'winter'.*simulate.seasons=\[summer\]"):
        w.reset("winter", np.zeros(1, np.int64), {"lateral": np.zeros(1), "yaw": np.zeros(1), "steps": np.ones(1)})


def test_a_worker_error_reaches_the_master_as_one_line(rec):
    """Through the wire: the worker's UserError is the master's one line, naming the worker, said once."""
    _, traces, _, _ = rec
    from synbench.sim.external import external_worlds
    _, ext = _cfgs(traces[:1])
    ext.simulate.seasons = ["winter"]
    with pytest.raises(UserError) as e:
        next(external_worlds(ext, (32, 80), [0.0]))
    msg = str(e.value)
    assert msg.startswith(f"sim.worker={WORKER} (pid ") and "\n" not in msg
    assert msg.count("drive them once, with simulate.seasons=[summer]") == 1, msg
