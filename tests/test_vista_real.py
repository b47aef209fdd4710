"""sim=vista against VISTA 2.0.6 itself (the ``vista`` extra; .ci/run installs it with ffmpeg and Mesa EGL).

A short roadsim recording is exported with ``synbench export-trace``; VISTA's World / Car / Camera drive
it. Checked against things known without VISTA: the recorded frames, the exact flat-ground view of an
offset pose (synbench.data.synthesis), the recording's own lane offsets, the trace's length. Skips only
where VISTA or ffmpeg cannot be had; under CI=true it fails instead.
"""
from __future__ import annotations

import functools
import json
import os
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from synbench.config import compose
from synbench.data.vista_trace import read_params
from synbench.errors import UserError
from synbench.io import read_frames, read_parquet
from synbench.sim import vista_adapter as va
from tests.conftest import last_json, run_cli
from tests.test_train_support import tiny_overrides

SMOKE = ["experiment=smoke", "roadsim.dataset.train_episodes=1", "roadsim.dataset.val_episodes=1",
         "roadsim.dataset.frames=120"]          # two 12 s recordings at 32x80, 10 frames/s


def _vista():
    why = va.vista_missing()       # the extra, ffmpeg, EGL
    if why:
        if os.environ.get("CI"):
            pytest.fail(f"CI: {why} (.ci/run installs the vista extra, ffmpeg and Mesa EGL)")
        pytest.skip(why)
    import vista
    va.patch_logging()
    return vista


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    """(root, trace folders, frames, frame table) of an exported two-episode roadsim recording."""
    _vista()
    from synbench.stages import ingest
    root = tmp_path_factory.mktemp("vista")
    ingest.run(compose(SMOKE + [f"root={root}"]))
    r = run_cli("export-trace", *SMOKE, f"root={root}", "data.name=sim-summer", "--json")
    assert r.returncode == 0, r.stderr
    out = last_json(r.stdout)
    traces = sorted(str(p) for p in (root / "data" / "sim-summer-vista").glob("episode_*"))
    assert out["episodes"] == 2 and len(traces) == 2
    images, df, _ = read_frames(root / "data" / "sim-summer" / "frames.parquet")
    return root, traces, images, df


def _world(traces, n, lateral=None, yaw=None, steps=20, starts=None, frames=True, expert=None, **sim):
    vista = _vista()
    sc = compose(SMOKE + ["sim=vista"] + [f"sim.{k}={v}" for k, v in sim.items()]).sim
    if starts is not None:      # every car at a given (trace, segment, frame)
        orig, va.start_locations = va.start_locations, lambda world, e, *a: list(starts)[:e]
    try:
        return va.VistaWorld(vista, traces[:1], sc, n, 1, 0, (32, 80), np.zeros(n) if lateral is None else lateral,
                             np.zeros(n) if yaw is None else yaw, steps, {"crop": None, "resize": None},
                             frames=frames, expert=expert)
    finally:
        if starts is not None:
            va.start_locations = orig


def _recorded(df, images, episode, frame):
    return images[np.flatnonzero(df["episode"].to_numpy() == episode)[frame]]


def _mae(a, b):
    return float(np.abs(a.astype(float) - b.astype(float)).mean())


def test_view_at_the_recorded_pose_is_the_recorded_frame(rec):
    _, traces, images, df = rec
    errs = {}
    for scale in (1, 2):
        w = _world(traces, 1, starts=[(0, 0, 40)], render_scale=scale)
        car = w.cars[0]
        frame = w.observe()[0]
        f = int(car.frame_number)
        near = {k: _mae(frame, _recorded(df, images, 0, k)) for k in range(f - 8, f + 9)}
        errs[scale] = near[f]
        assert min(near, key=near.get) == f      # the frame recorded there, not one ~1 m before or after
    # measured 7.3 (x2) and 12.0 (x1) grey levels: MJPG, and VISTA's black column 0 and last row
    assert errs[2] < 9.0 and errs[2] < 0.8 * errs[1]


@functools.lru_cache(maxsize=None)
def _exact_views(root):
    """roadsim's exact views of the recording (gpl.rendered_views) and its frame table."""
    from synbench.data.gpl import rendered_views
    _, df, meta = read_frames(root / "data" / "sim-summer" / "frames.parquet", with_images=False)
    eps = read_parquet(root / "data" / "sim-summer" / "episodes.parquet")
    return rendered_views(meta, eps, lambda e: "summer"), df, eps


def _exact(root, car, lateral, yaw):
    """roadsim's exact render (32x80) at the pose `lateral` m left of and `yaw` rad from the recorded pose
    at VISTA car `car`'s place on its trace (trace i is val episode i of the recording)."""
    views, df, eps = _exact_views(root)
    e = int(eps["episode"].iloc[int(car.trace_index)])
    f = df[df["episode"].to_numpy() == e]
    x, y, h = (float(np.interp(car.timestamp, f["t"], f[k])) for k in ("x", "y", "yaw"))
    return views(SimpleNamespace(episode=e, x=[x - lateral * np.sin(h)], y=[y + lateral * np.cos(h)], yaw=[h + yaw]))[0]


def _dark(frame):
    """Fraction of pixels darker than 8 in every channel (VISTA fills what the recording did not see black)."""
    return float((frame.max(axis=-1) < 8).mean())


def test_lateral_sign_matches_roadsim_and_the_exact_view(rec):
    root, traces, _, df = rec
    lat = np.array([0.0, 0.5, -0.5])
    w = _world(traces, 3, lateral=lat, starts=[(0, 0, 40)] * 3)
    st = w.state()
    rec_lat = float(np.interp(w.cars[0].timestamp, df["t"].to_numpy()[df["episode"].to_numpy() == 0],
                              df["lateral_offset"].to_numpy()[df["episode"].to_numpy() == 0]))
    # + left of the lane centre, as roadsim: the recorded car's own offset plus the spawn offset
    np.testing.assert_allclose(st["lateral_offset"], rec_lat + lat, atol=2e-6)
    np.testing.assert_allclose([c.relative_state.x for c in w.cars], -lat, atol=1e-9)   # VISTA's x: + right
    frames = w.observe()
    for i in (1, 2):
        right, wrong = _exact(root, w.cars[i], lat[i], 0.0), _exact(root, w.cars[i], -lat[i], 0.0)
        g = slice(12, None)          # the ground, below the horizon (row 7)
        # measured 6.4 against the exact view and 11.4 against the mirrored one (grey levels)
        assert _mae(frames[i][g], right[g]) < 0.7 * _mae(frames[i][g], wrong[g])


def _drive(cfg, steps=6):
    """(the world, its frames (steps, N, H, W, 3) and states) over ``steps`` steps of a fixed weave."""
    (spec,) = list(va.vista_worlds(cfg, (32, 80), [0.0, 0.1], {"crop": None, "resize": None}))
    w, frames, states = spec.world, [], []
    for k in range(steps):
        frames.append(w.observe())
        states.append(w.state())
        w.step(np.full(len(w.cars), 0.02 * (-1) ** (k // 3)))
    return w, np.stack(frames), states


def test_the_next_seed_respawns_the_world_and_drives_as_a_fresh_one(rec, monkeypatch):
    """reproduce drives every network and seed in one process: the second run on the same traces keeps the loaded
    world and respawns its cars, and gives the frames and states of a world built afresh for it."""
    _, traces, _, _ = rec
    monkeypatch.setattr(va, "_WORLDS", {})
    cfg = lambda seed, *extra: compose(SMOKE + ["sim=vista", f"sim.traces=[{traces[0]}]", f"seed={seed}",   # noqa: E731
                                                "simulate.episodes=2", "simulate.seconds=3", *extra])
    first, frames0, _ = _drive(cfg(0))
    again, frames, states = _drive(cfg(1))
    assert again is first                                             # respawned, not built
    assert not np.array_equal(frames0, frames)                        # the seeds start elsewhere
    va._WORLDS.clear()
    fresh, frames1, states1 = _drive(cfg(1))
    assert fresh is not first
    np.testing.assert_array_equal(frames, frames1)
    for a, b in zip(states, states1):
        for k in b:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    other, _, _ = _drive(cfg(1, "simulate.episodes=3"))                 # other cars: another world
    assert other is not fresh and len(va._WORLDS) == 2


def test_a_videos_stream_info_is_asked_of_ffmpeg_once(rec):
    _, traces, _, _ = rec
    video = str(next(Path(traces[0]).glob("*.avi")))
    calls = []

    class Reader:                # ffio.FFReader's protocol: __init__ sets self.info = self.get_info()
        def __init__(self, path):
            self.path = path
            self.info = self.get_info()

        def get_info(self):
            calls.append(self.path)
            return f"info of {self.path}"

    assert va.patch_video_info(Reader) and va.patch_video_info(Reader)          # idempotent
    assert [Reader(video).info for _ in range(3)] == [f"info of {video}"] * 3 and calls == [video]
    st = os.stat(video)
    os.utime(video, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))              # another version of the file
    assert Reader(video).info == f"info of {video}" and calls == [video, video]
    from ffio import FFReader     # the real reader, patched: what ffmpeg itself says of the video
    va.patch_video_info()
    r = FFReader(video)
    fresh = FFReader._synbench_original_get_info(SimpleNamespace(path=video))
    addresses = functools.partial(re.sub, r"0x[0-9a-f]+", "0x")      # ffmpeg prints its pointers too
    assert addresses(r.info) == addresses(fresh) and "Video" in r.info
    r.close()


def test_the_exported_margin_keeps_offset_views_whole(rec, tmp_path, capsys):
    """Off the recorded pose VISTA can only show what the recorded camera saw and paints the rest black: the
    policy then sees a black wedge that grows as it leaves the path (in the study every network drifted
    into it and left the road to the left). export-trace's default margin renders a wider camera around the
    recorded frame, so views within its cover (data.trace.margin: 1.5 m, 0.15 rad) are whole."""
    root, traces, _, _ = rec
    from synbench.data.vista_trace import read_view
    out = json.loads((root / "data" / "sim-summer-vista" / "export.json").read_text())
    mv, mh = out["margin_px"]
    intr = read_params(Path(traces[0]) / "params.xml")
    assert (intr["height"], intr["width"]) == (32 + 2 * mv, 80 + 2 * mh) and mh > 20
    assert read_view(traces[0], (intr["height"], intr["width"])) == (mh, mv, mh + 80, mv + 32)
    r = run_cli("export-trace", *SMOKE, f"root={root}", "data.name=sim-summer", "data.trace.margin=null",
                f"data.trace.out={tmp_path / 'bare'}", "--json")
    assert r.returncode == 0, r.stderr
    bare = sorted(str(p) for p in (tmp_path / "bare").glob("episode_*"))
    poses = [(1.0, 0.1), (-1.0, -0.1), (1.5, 0.0), (0.0, 0.15), (-1.5, 0.0)]
    lat, yaw = (np.array(v) for v in zip(*poses))
    err = {}
    for name, tr, only in (("margin", traces, True), ("full", traces, False), ("bare", bare, True)):
        capsys.readouterr()
        w = _world(tr, len(poses), lateral=lat, yaw=yaw, starts=[(0, 0, 40)] * len(poses), render_view_only=only)
        said = " ".join(capsys.readouterr().out.split())
        assert ("paints black where the recording did not look" in said) == (name == "bare")
        frames = w.observe()
        err[name] = [(_dark(f), _mae(f, _exact(root, c, a, b))) for f, c, a, b in zip(frames, w.cars, lat, yaw)]
    # measured: with the margin no dark pixel and 5.8-6.9 grey levels from the exact view (MJPG, VISTA's
    # resampling); without it 12-26 % of the pixels black and 17-35 grey levels
    for (dark, mae), (dark_bare, mae_bare) in zip(err["margin"], err["bare"]):
        assert dark == 0.0 and dark_bare > 0.05
        assert mae < 9.0 and mae < 0.5 * mae_bare
    # rendering only the recorded view's window (sim.render_view_only, the default) meshes the trace frame at the
    # ground's depth, not VISTA's depth / 1.1: measured 5.8-6.9 grey levels against 6.6-7.3 rendering it all
    assert np.mean([m for _, m in err["margin"]]) < np.mean([m for _, m in err["full"]])


def test_episodes_fit_in_their_trace_and_too_long_ones_are_refused(rec):
    _, traces, _, _ = rec
    steps = 100                                    # 10 s + 1 s margin of the 11.9 s trace
    w = _world(traces, 4, steps=steps)
    starts = [c.frame_index for c in w.cars]
    assert max(starts) <= 9
    for _ in range(steps):                         # drive the recorded curvature: on the path, never crashes
        w.step(np.array([c.human_curvature for c in w.cars]))
    st = w.state()
    assert not st["done"].any() and not st["cut_short"].any() and not st["crashed"].any()
    assert (w.n_steps == steps).all()
    with pytest.raises(UserError, match="no start frame leaves 12.0 s"):
        _world(traces, 1, steps=110)


def test_simulate_drives_a_trained_policy_through_vista(rec, tmp_path):
    root, traces, _, _ = rec
    from synbench.training import train
    run = tmp_path / "runs" / "t"
    train(compose(tiny_overrides(root, "train.epochs=1", "train.max_steps_per_epoch=2")), run)
    r = run_cli("simulate", "experiment=smoke", f"root={tmp_path}", f"checkpoint={run / 'checkpoint.pt'}",
                "run_name=t", "device=cpu", "threads=1", "sim=vista", f"sim.traces=[{','.join(traces)}]",
                "simulate.episodes=2", "simulate.seconds=3", "simulate.noise_levels=[0.0,0.1]",
                "simulate.figures=false", "--json")
    assert r.returncode == 0, r.stderr
    out = last_json(r.stdout)
    assert out.get("skipped") is not True and out["sim"] == "vista" and out["episodes"] == 4
    conds = read_parquet(run / "simulate-vista" / "conditions.parquet")
    eps = read_parquet(run / "simulate-vista" / "episodes.parquet")
    assert (conds["cut_short"] == 0).all() and {"crashes_vista", "crashes_per_km", "crashes_per_km_vista"} <= set(conds)
    assert not eps["cut_short"].any()
    # an episode that did not crash drove all 30 steps
    assert (eps.loc[~eps["crashed"], "steps"] == 30).all()
    assert not (run / "conditions.json").exists()      # DVC's metrics stay roadsim's


def test_patched_logging_reads_as_vistas_and_skips_filtered_messages(monkeypatch):
    import inspect
    import logging
    _vista()
    from vista.utils import logging as vlog
    records = []
    handler = logging.Handler()
    handler.emit = records.append
    monkeypatch.setattr(vlog.logger, "handlers", [handler])
    level = vlog.logger.level
    vlog.logger.setLevel(logging.DEBUG)
    try:
        vlog._synbench_originals["info"]("hello")
        vlog.info("hello")
    finally:
        vlog.logger.setLevel(level)
    assert len(records) == 2 and records[0].getMessage() == records[1].getMessage()
    assert records[0].getMessage().endswith(".test_patched_logging_reads_as_vistas_and_skips_filtered_messages] hello")
    assert not vlog.logger.isEnabledFor(logging.DEBUG)

    def stack(*a, **k):
        raise AssertionError("inspect.stack() called for a filtered message")
    monkeypatch.setattr(inspect, "stack", stack)
    vlog.debug("filtered")                              # patched: the level is checked first
    with pytest.raises(AssertionError, match="filtered message"):
        vlog._synbench_originals["debug"]("filtered")   # VISTA's own looks at the stack regardless
    assert len(records) == 2


def test_bench_simulate_times_vista_beside_roadsim(rec):
    _, traces, _, _ = rec
    from synbench.bench import simulate as bench_simulate
    out = bench_simulate.run(compose(SMOKE + ["device=cpu", "networks=[{model:ltc,wiring:ncp,size:19}]",
                                              "simulate.episodes=1", "simulate.steps=5", "simulate.noise_levels=[0.0]",
                                              "simulate.seasons=[summer]", "sim=vista", f"sim.traces=[{traces[0]}]",
                                              "bench.simulate_external=false", "bench.vista_episodes=2",
                                              "bench.vista_steps=6"]))
    assert [n["network"] for n in out["networks"]] == ["ltc-ncp19"]      # roadsim's totals, as without sim=vista
    (o,) = out["other_sims"]
    assert o["sim"] == "vista" and o["episodes"] == 1 and 0 < o["car_steps"] <= 5 and o["car_steps_per_s"] > 0
    # in one run: roadsim, VISTA in-process and VISTA through its worker, on the same small grid (2 cars x 6 steps)
    v = out["vista"]
    assert v["traces"] == [traces[0]] and (v["cars"], v["steps"]) == (2, 6)
    for k in ("roadsim", "vista", "external"):
        assert 0 < v[k]["car_steps"] <= 12 and v[k]["step_ms"] > 0, k
    assert v["vista"]["parts_ms_per_step"]["render"] > 0 and v["vista"]["parts_ms_per_step"]["vehicle"] > 0
    x = v["external"]
    assert x["steps_timed"] == 6 and 0 < x["step_work_median_ms"] < x["step_rtt_median_ms"]
    assert 0 < x["step_overhead_median_ms"] < x["step_rtt_median_ms"]      # the round trip beyond the worker's own work


# ------------------------------------------------------------------------------ reference drivers in VISTA
def _gains(preview_s=None):
    ex = compose(SMOKE).roadsim.expert          # roadsim's expert gains, as vista_worlds passes them
    return {"omega": float(ex.omega), "zeta": float(ex.zeta),
            "preview_s": float(ex.preview_s if preview_s is None else preview_s)}


def _curviest(df, steps):
    """(episode, how far m the recorded path strays from the straight line of its first pose in ``steps`` frames)
    of the recording's most curved episode: what a zero command would have to stay within."""
    best = (None, -1.0)
    for e in sorted(df["episode"].unique()):
        d = df[df["episode"] == e].iloc[:steps + 1]
        x, y, yaw = (d[k].to_numpy() for k in ("x", "y", "yaw"))
        off = np.abs(-(x - x[0]) * np.sin(yaw[0]) + (y - y[0]) * np.cos(yaw[0])).max()
        best = max(best, (int(e), float(off)), key=lambda b: b[1])
    return best


def test_reference_drivers_drive_vista_without_a_camera(rec, monkeypatch):
    """Each kind drives VISTA for real through the closed loop, which builds its world without a camera: no frame is
    ever rendered (VISTA's Camera.capture would raise). From the recorded pose the feed-forward (no preview) retraces
    the recorded path, as driving the recorded curvature must; the expert from +-0.5 m and +-0.03 rad spawn offsets comes
    back to the lane centre (roadsim's gains: omega 0.8 rad/s, zeta 0.9, so the error's envelope is e^(-0.72 t))."""
    _, traces, _, _ = rec
    from synbench.sim.closedloop import drive
    from synbench.sim.reference import ReferenceDriver

    def no_render(*a, **k):
        raise AssertionError("a reference driver's world rendered a frame")
    import importlib
    monkeypatch.setattr(importlib.import_module("vista.entities.sensors.Camera").Camera, "capture", no_render)
    from synbench.sim.closedloop import simulate_policy    # the stage's path: sim=vista builds the world camera-less
    cfg = compose(SMOKE + ["sim=vista", f"sim.traces=[{traces[0]}]", "simulate.episodes=2", "simulate.steps=10",
                           "simulate.noise_levels=[0.0]", "device=cpu"])
    _, eps, _, _ = simulate_policy(cfg, ReferenceDriver("expert", (1, 1)), "cpu")   # no frames: any size does
    assert len(eps) == 2 and not eps["crashed"].any() and (eps["steps"] == 10).all()
    steps = 60
    for kind, lat, yaw, preview in (("feedforward", [0.0, 0.0], [0.0, 0.0], 0.0), ("zero", [0.0, 0.0], [0.0, 0.0], None),
                                    ("expert", [0.5, -0.5], [0.03, -0.03], None)):
        w = _world(traces, 2, lateral=np.array(lat), yaw=np.array(yaw), steps=steps, starts=[(0, 0, 5)] * 2,
                   frames=False, expert=_gains(preview))
        assert all(not c.sensors for c in w.cars)
        with pytest.raises(RuntimeError, match="frames=False"):
            w.observe()
        ro = drive(w, ReferenceDriver(kind, (32, 80)), [0.0], 2, steps, 0.1, 0)
        assert np.isfinite(ro.kappa_pred).all(), kind
        if kind == "zero":
            assert (ro.kappa_pred == 0).all()
        elif kind == "feedforward":   # on the recorded path: VISTA's x and yaw from it stay ~0
            assert not ro.crash_step.max() >= 0 and (ro.alive.sum(0) == steps).all()
            assert max(abs(c.relative_state.x) for c in w.cars) < 0.05
            assert max(abs(c.relative_state.yaw) for c in w.cars) < 0.01
        else:
            assert not ro.crash_step.max() >= 0 and (ro.alive.sum(0) == steps).all()
            lat0, late = np.abs(ro.fields["lateral_offset"][0]), np.abs(ro.fields["lateral_offset"][-10:]).max(0)
            # the recorded car is itself ~0.2 m left of its lane centre there: +0.7 and -0.3 m at the start
            assert (lat0 > 0.25).all() and (late < 0.35 * lat0).all(), (lat0, late)   # decays, on both sides


def test_expert_stays_on_a_curved_trace_that_the_zero_command_leaves(rec):
    """The most curved recorded episode strays more than half a lane from a straight line in 8 s (checked from
    the recording's own poses), so the zero command must leave the road there; the expert, from a spawn offset,
    must drive the whole episode (a wrong sign of its feedback or of the lane offsets would crash it)."""
    _, traces, _, df = rec
    import vista   # noqa: F401
    from synbench.sim.closedloop import drive
    from synbench.sim.reference import ReferenceDriver

    steps = 80
    ep, stray = _curviest(df, steps)
    half = float(compose(SMOKE + ["sim=vista"]).sim.road_width) / 2
    assert stray > half + 0.5, f"the recording's roads are too straight for this test ({stray:.2f} m)"
    trace = [t for t in traces if t.endswith(f"episode_{ep:04d}")]
    got = {}
    for kind in ("expert", "zero"):
        w = _world(trace, 2, lateral=np.array([0.3, -0.3]), yaw=np.array([-0.02, 0.02]), steps=steps,
                   starts=[(0, 0, 0)] * 2, frames=False, expert=_gains())
        ro = drive(w, ReferenceDriver(kind, (32, 80)), [0.0], 2, steps, 0.1, 0)
        got[kind] = (ro.crash_step >= 0, ro.alive.sum(0), w.state()["cut_short"])
    crashed, alive, cut = got["expert"]
    assert not crashed.any() and (alive == steps).all() and not cut.any()
    assert got["zero"][0].all()


def test_image_grid_is_vistas_pixel_loop():
    _vista()
    from vista.entities.sensors.camera_utils.ViewSynthesis import ViewSynthesis
    va.patch_view_synthesis()
    original = ViewSynthesis._synbench_original_grid
    for h, w in ((2, 2), (5, 7), (78, 200)):
        cam = SimpleNamespace(get_height=lambda h=h: h, get_width=lambda w=w: w)
        want_coords, want_faces = original(None, cam, get_mesh=True)
        coords, faces = va.image_grid(h, w)
        assert coords.dtype == want_coords.dtype and faces.dtype == want_faces.dtype
        np.testing.assert_array_equal(coords, want_coords)
        np.testing.assert_array_equal(faces, want_faces)
        np.testing.assert_array_equal(ViewSynthesis._get_homogeneous_image_coords(None, cam), original(None, cam))


def test_fast_view_synthesis_renders_vistas_frames_bit_for_bit(rec, monkeypatch):
    """The numpy image grid and the skipped empty object scene change no pixel: the same cars, offset off the
    recorded path and driven a few steps, render the same frames with VISTA's own grid loop and object render."""
    _, traces, _, _ = rec
    from vista.entities.sensors.camera_utils.ViewSynthesis import ViewSynthesis

    def drive():
        w = _world(traces, 3, lateral=np.array([0.0, 0.4, -0.3]), yaw=np.array([0.0, 0.05, -0.08]),
                   starts=[(0, 0, 40)] * 3)
        frames = [w.observe()]
        for _ in range(3):
            w.step(np.array([0.02, -0.03, 0.0]))
            frames.append(w.observe())
        return w, np.stack(frames)

    w, fast = drive()
    assert all(isinstance(s.view_synthesis._renderer, va.SkipEmptyScene) for c in w.cars for s in c.sensors)
    monkeypatch.setattr(ViewSynthesis, "_get_homogeneous_image_coords", ViewSynthesis._synbench_original_grid)
    monkeypatch.setattr(va, "SkipEmptyScene", lambda renderer: renderer)
    _, slow = drive()
    assert fast.std() > 10          # real frames, not blank ones
    np.testing.assert_array_equal(fast, slow)


def test_without_multisampling_the_frames_are_nearly_vistas_own(rec):
    """sim.msaa=false (the default) renders one sample a pixel: offset views within a grey level of VISTA's 4x
    multisampled ones, the recorded view as close to its recording, and not the same frames (the switch works)."""
    _, traces, images, df = rec
    got, err = {}, {}
    for msaa in (True, False):
        w = _world(traces, 3, lateral=np.array([0.0, 0.4, -0.3]), yaw=np.array([0.0, 0.05, -0.08]),
                   starts=[(0, 0, 40)] * 3, msaa=msaa)
        got[msaa] = w.observe()
        err[msaa] = _mae(got[msaa][0], _recorded(df, images, 0, int(w.cars[0].frame_number)))
    assert 0 < _mae(got[True], got[False]) < 0.6      # measured 0.29 grey levels
    assert err[False] < err[True] + 0.1                # measured 5.288 against 5.284
