"""``sim=replay``: closed loop on a real recording through ground-plane view synthesis (VISTA-1 idea).

An episode is a recorded segment (sim.segment_seconds long). The car starts on the recorded pose
(plus the episode's spawn offset) and follows its own commanded curvature at the recorded speed;
after each step the nearest recorded pose ahead of the last match is its reference frame, and the
view is that frame warped by ``synbench.data.synthesis.synthesize_view`` to the car's lateral and
heading offset. Crash: |lateral offset| > road_width / 2 or |heading error| > max_heading_rad.
Reaching the segment's last frame ends the episode without a crash (``done``).

The longitudinal gap between the car and its reference frame (at most half a frame's spacing) is
not warped, as in VISTA-1.
"""
from __future__ import annotations

import numpy as np

from synbench.errors import UserError
from synbench.io import read_frames
from synbench.roadsim.vehicle import arc_step, wrap_angle
from synbench.seeding import spawn_offsets
from synbench.sim.spec import WorldSpec, episode_steps

POSE = ("x", "y", "yaw", "speed", "curvature", "t")
INTRINSICS = ("fx", "fy", "cx", "cy", "height_m", "pitch_rad")


class ReplayWorld:
    """N cars on recorded segments ``(start, stop)`` (frame rows, stop exclusive) of one recording.

    images uint8 (F, H, W, 3); rec: dict of (F,) arrays POSE; intr: camera intrinsics at (H, W).
    Implements the Fleet protocol of synbench.sim.closedloop.
    """

    def __init__(self, images, rec, segments, intr, dt, road_width, max_heading, search=50,
                 lateral=None, yaw=None, synth=None):
        if synth is None:
            from synbench.data.synthesis import synthesize_view as synth
        self.images, self.rec, self.intr, self.dt = images, rec, intr, float(dt)
        self.half_width, self.max_heading, self.search = road_width / 2, max_heading, int(search)
        self.synth = synth
        seg = np.asarray(segments, dtype=np.int64).reshape(-1, 2)
        self.start, self.stop = seg[:, 0], seg[:, 1]
        n = len(seg)
        self.k = self.start.copy()
        lat = np.zeros(n) if lateral is None else np.asarray(lateral, float)
        dyaw = np.zeros(n) if yaw is None else np.asarray(yaw, float)
        ry = rec["yaw"][self.k]
        self.x = rec["x"][self.k] - np.sin(ry) * lat
        self.y = rec["y"][self.k] + np.cos(ry) * lat
        self.yaw = ry + dyaw
        self.t = np.zeros(n)
        self.dist = np.zeros(n)
        self.crashed = np.zeros(n, bool)
        self.done = self.stop - self.start < 2
        self._update()

    def _update(self):
        r = self.rec
        k = self.k
        dx, dy = self.x - r["x"][k], self.y - r["y"][k]
        self.lat = -np.sin(r["yaw"][k]) * dx + np.cos(r["yaw"][k]) * dy       # + = left of the path
        self.head = wrap_angle(self.yaw - r["yaw"][k])
        self.crashed |= (np.abs(self.lat) > self.half_width) | (np.abs(self.head) > self.max_heading)

    def observe(self) -> np.ndarray:
        return self.synth(self.images[self.k], self.intr, self.lat, self.head)

    def step(self, kappa) -> None:
        r = self.rec
        d = r["speed"][self.k] * self.dt
        self.x, self.y, self.yaw = arc_step(self.x, self.y, self.yaw, np.asarray(kappa, float), d)
        self.t += self.dt
        self.dist += d
        for i in range(len(self.k)):   # nearest recorded pose ahead of the last match (monotone, like VISTA)
            lo, hi = self.k[i], min(self.k[i] + self.search, self.stop[i])
            j = np.argmin((r["x"][lo:hi] - self.x[i]) ** 2 + (r["y"][lo:hi] - self.y[i]) ** 2)
            self.k[i] = lo + j
        self.done |= self.k >= self.stop - 1
        self._update()

    def state(self) -> dict:
        return {"t": self.t.copy(), "x": self.x.copy(), "y": self.y.copy(), "yaw": self.yaw.copy(),
                "lateral_offset": self.lat.copy(), "heading_error": self.head.copy(),
                "road_curvature": self.rec["curvature"][self.k].astype(np.float64),
                "crashed": self.crashed.copy(), "distance": self.dist.copy(), "done": self.done.copy()}


def integrate_pose(t, speed, curvature):
    """Dead-reckoned (x, y, yaw) from (T,) time (s), speed (m/s) and curvature (1/m), starting at the
    origin heading +x: exact arcs of the interval's starting speed and curvature (yaw_rate = v kappa)."""
    n = len(t)
    x, y, yaw = np.zeros(n), np.zeros(n), np.zeros(n)
    for i in range(1, n):
        d = speed[i - 1] * (t[i] - t[i - 1])
        nx, ny, nyaw = arc_step(x[i - 1:i], y[i - 1:i], yaw[i - 1:i], curvature[i - 1:i], d)
        x[i], y[i], yaw[i] = nx[0], ny[0], nyaw[0]
    return x, y, yaw


def load_recording(path, input_size, pose_from: str = "auto"):
    """(images, df, intrinsics, dt) of a frames.parquet; UserError naming file/row/key.

    pose_from: ``recorded`` needs finite x, y, yaw; ``integrate`` dead-reckons them per episode from
    speed and curvature (recordings without poses, e.g. Udacity logs); ``auto`` integrates only the
    episodes whose recorded pose is incomplete.
    """
    if pose_from not in ("auto", "recorded", "integrate"):
        raise UserError(f"config key sim.pose_from={pose_from!r}; valid: auto, recorded, integrate")
    images, df, meta = read_frames(path)
    if tuple(images.shape[1:3]) != tuple(input_size):
        raise UserError(f"{path}: frames are {images.shape[1]}x{images.shape[2]} but the checkpoint's input "
                        f"size is {input_size[0]}x{input_size[1]}")
    for col in ("speed", "curvature", "t") + (("x", "y", "yaw") if pose_from == "recorded" else ()):
        bad = np.flatnonzero(~np.isfinite(df[col].to_numpy(dtype=np.float64)))
        if bad.size:
            raise UserError(f"{path}: row {int(bad[0])}: column {col!r} is not finite (replay needs it)")
    if pose_from != "recorded":
        df = df.copy()
        for ep, d in df.groupby("episode", sort=False):
            pose = d[["x", "y", "yaw"]].to_numpy(dtype=np.float64)
            if pose_from == "integrate" or not np.isfinite(pose).all():
                x, y, yaw = integrate_pose(*(d[c].to_numpy(dtype=np.float64) for c in ("t", "speed", "curvature")))
                df.loc[d.index, "x"], df.loc[d.index, "y"], df.loc[d.index, "yaw"] = x, y, yaw
    intr = meta.get("camera") or {}
    missing = [k for k in INTRINSICS if k not in intr]
    if missing:
        raise UserError(f"{path}: metadata 'camera' lacks {', '.join(missing)} (needed to synthesise views)")
    dts = []
    for ep, d in df.groupby("episode", sort=False):
        dt = np.diff(d["t"].to_numpy())
        if (dt <= 0).any():
            raise UserError(f"{path}: row {int(d.index[np.argmax(dt <= 0) + 1])}: column 't' is not increasing")
        dts.append(dt)
    allt = np.concatenate(dts) if dts else np.array([])
    if allt.size == 0:
        raise UserError(f"{path}: no episode has two frames to drive between")
    return images, df, {k: float(intr[k]) for k in INTRINSICS}, float(np.median(allt))


def segments_of(df, n_frames: int, season: str):
    """(start, stop) row ranges: each recorded episode of ``season`` cut into n_frames-long pieces
    (a shorter tail is kept if it has at least 2 frames). Rows must be sorted by episode, frame."""
    out = []
    for ep, d in df[df["season"] == season].groupby("episode", sort=False):
        lo, hi = int(d.index[0]), int(d.index[-1]) + 1
        for a in range(lo, hi, n_frames):
            b = min(a + n_frames, hi)
            if b - a >= 2:
                out.append((a, b))
    return out


def _only_split(df, frames_path, split: str):
    """Rows of the episodes that episodes.parquet (beside frames.parquet) puts in ``split``;
    ``held_out``: the test episodes if the recording has any, else the val ones (never training or guard
    episodes: a real recording's val blocks, data.block_s)."""
    from pathlib import Path

    from synbench.io import read_parquet
    ep_path = Path(frames_path).with_name("episodes.parquet")
    eps = read_parquet(ep_path, columns=["episode", "split"])
    if split == "held_out":
        split = "test" if (eps["split"] == "test").any() else "val"
    keep = set(eps.loc[eps["split"] == split, "episode"])
    if not keep:
        raise UserError(f"{ep_path}: no episode has split {split!r} (sim.split)")
    return df[df["episode"].isin(keep)]


def recording_path(cfg):
    """The frames.parquet sim=replay drives: sim.path, else data/<data.name or source-season>/."""
    from synbench.paths import dataset_dir
    return cfg.sim.path or dataset_dir(cfg) / "frames.parquet"


def replay_contract(cfg) -> dict:
    """The world contract of the recording: views are synthesised at its camera, size and frame period."""
    from synbench.contract import contract_of_data
    return contract_of_data(recording_path(cfg))


def replay_worlds(cfg, input_size, noise_levels):
    """sim=replay backend: one ReplayWorld per season of the recording, segments x noise groups."""
    path = recording_path(cfg)
    images, df, intr, dt = load_recording(path, input_size, str(cfg.sim.pose_from))
    for ep, d in df.groupby("episode", sort=False):   # segments are row ranges: episodes must be contiguous
        if d.index[-1] - d.index[0] + 1 != len(d) or (np.diff(d["frame"].to_numpy()) <= 0).any():
            raise UserError(f"{path}: episode {ep}: rows are not contiguous in frame order (as ingest writes them)")
    # rec is indexed by the file's row number (= the image row); segments keep those numbers
    rec = {c: df[c].to_numpy(dtype=np.float64) for c in POSE}
    if cfg.sim.get("split"):
        df = _only_split(df, path, str(cfg.sim.split))
    seg_frames = max(2, int(round(float(cfg.sim.segment_seconds) / dt)) + 1)
    seasons = [s for s in dict.fromkeys(df["season"]) if s in set(cfg.simulate.seasons)] or list(dict.fromkeys(df["season"]))
    g = len(noise_levels)
    for season in seasons:
        segs = segments_of(df, seg_frames, season)[: int(cfg.simulate.episodes)]
        if not segs:
            continue
        e = len(segs)
        lat, yaw = spawn_offsets(int(cfg.seed), e, float(cfg.simulate.spawn_lateral_m), float(cfg.simulate.spawn_yaw_rad))
        world = ReplayWorld(images, rec, segs * g, intr, dt, float(cfg.sim.road_width), float(cfg.sim.max_heading_rad),
                            int(cfg.sim.search_frames), np.tile(lat, g), np.tile(yaw, g))
        steps = min(episode_steps(cfg.simulate, dt), max(b - a for a, b in segs) - 1)
        yield WorldSpec(str(season), world, e, steps, dt, {"recording": str(path)})
