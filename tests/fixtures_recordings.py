"""Small crafted recordings in the real layouts (written into a tmp folder by each test).

Frames are flat colours that encode their index (JPEG and MJPG keep flat colours within a few
levels), so a test can tell which frame landed where; labels are simple known functions of the
index, so the expected curvature is computed by hand in the test.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

H, W = 40, 60          # raw frame size of the crafted recordings
FPS = 10.0


def frame(i: int, h: int = H, w: int = W) -> np.ndarray:
    """Flat RGB frame i: R = 10 + 20 i (mod 200), G = 100, B = left half 30, right half 220."""
    img = np.empty((h, w, 3), np.uint8)
    img[..., 0] = (10 + 20 * i) % 200
    img[..., 1] = 100
    img[:, : w // 2, 2] = 30
    img[:, w // 2:, 2] = 220
    return img


def save_jpeg(path: Path, img: np.ndarray) -> None:
    from PIL import Image
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(path, quality=95)


def driving_log(folder: Path, n: int = 6, header: bool = True, windows_paths: bool = True) -> Path:
    """Udacity simulator layout: IMG/{center,left,right}_YYYY_MM_DD_HH_MM_SS_mmm.jpg + driving_log.csv.

    steering_i = 0.1 * (i - 2); speed_i = 20 mph; frames 100 ms apart (in the image names).
    """
    rows = []
    for i in range(n):
        ms = 100 * i
        stamp = f"2016_12_01_13_30_{48 + ms // 1000:02d}_{ms % 1000:03d}"
        names = {}
        for cam in ("center", "left", "right"):
            rel = f"IMG/{cam}_{stamp}.jpg"
            save_jpeg(folder / rel, frame(i))
            # the simulator writes the recording machine's absolute path
            names[cam] = (f"C:\\Users\\me\\data\\IMG\\{cam}_{stamp}.jpg" if windows_paths else str(folder / rel))
        rows.append(f"{names['center']}, {names['left']}, {names['right']}, {0.1 * (i - 2):.4f}, 0.5, 0, 20.0")
    text = ("center,left,right,steering,throttle,brake,speed\n" if header else "") + "\n".join(rows) + "\n"
    (folder / "driving_log.csv").write_text(text)
    return folder


def interpolated(folder: Path, n: int = 6) -> Path:
    """Udacity CH2 bag-dump layout: center/<ns>.jpg (+ left rows) and interpolated.csv.

    angle_i = 0.5 * (i - 2) rad (steering wheel), speed_i = 8 m/s, 50 ms apart.
    """
    lines = ["index,timestamp,width,height,frame_id,filename,angle,torque,speed,lat,long,alt"]
    for i in range(n):
        ns = 1479424215880976321 + i * 50_000_000
        for cam in ("center", "left"):
            rel = f"{cam}/{ns}.jpg"
            save_jpeg(folder / rel, frame(i))
            lines.append(f"{len(lines) - 1},{ns},{W},{H},{cam}_camera,{rel},{0.5 * (i - 2)},0.1,8.0,37.4,-122.1,-5.0")
    (folder / "interpolated.csv").write_text("\n".join(lines) + "\n")
    return folder


def video(folder: Path, n: int = 8, label: str = "curvature", stem: str = "drive") -> Path:
    """A .avi (MJPG) with a CSV beside it: timestamp, speed 10 m/s and one label column.

    curvature_i = 0.001 * i; steering_angle_i = 0.2 * i (rad); yaw_rate_i = 0.01 * i (rad/s).
    """
    import cv2
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{stem}.avi"
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (W, H))
    for i in range(n):
        vw.write(frame(i)[:, :, ::-1].copy())
    vw.release()
    value = {"curvature": 0.001, "steering_angle": 0.2, "yaw_rate": 0.01}[label]
    lines = [f"timestamp,speed,{label}"] + [f"{i / FPS:.3f},10.0,{value * i}" for i in range(n)]
    path.with_suffix(".csv").write_text("\n".join(lines) + "\n")
    return path


def vista_trace(folder: Path, n: int = 8, kappa: float = 0.01, speed: float = 10.0) -> Path:
    """A VISTA trace written by synbench's own writer (round trip) — frames 0..n-1 at FPS."""
    from synbench.data.vista_trace import write_trace
    intr = {"fx": 52.0, "fy": 52.0, "cx": W / 2, "cy": H / 2, "height_m": 1.4, "pitch_rad": 0.05}
    images = np.stack([frame(i) for i in range(n)])
    t = 100.0 + np.arange(n) / FPS
    write_trace(folder, images, t, np.full(n, speed), np.full(n, kappa) * (1 + 0.1 * np.arange(n)), intr, FPS)
    return folder


def ncp_h5(path: Path, n: int = 6, h: int = H, w: int = W) -> Path:
    """NCP-2020 layout: camera_front (n, h, w, 3) uint8, timestamp (n,) s, inverse_r = 0.002 * i."""
    import h5py
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        f["camera_front"] = np.stack([frame(i, h, w) for i in range(n)])
        f["timestamp"] = 5.0 + np.arange(n) / FPS
        f["inverse_r"] = 0.002 * np.arange(n)
    return path


def roadsim_views_pair(lateral: float, yaw: float, size=(66, 200), s0: float = 60.0, d0: float = -1.75):
    """(exact, synthesised) uint8 (1, H, W, 3) views of one roadsim pose offset from (s0, d0) on a road:
    exact = roadsim's render at the offset pose, synthesised = the render at (s0, d0) warped."""
    from synbench.config import compose
    from synbench.data.synthesis import synthesize_view
    from synbench.roadsim import Camera, make_roads, render_views

    cfg = compose(["experiment=smoke", f"roadsim.camera.height={size[0]}", f"roadsim.camera.width={size[1]}"])
    roads = make_roads(cfg.roadsim, "train", 1, 0)
    cam = Camera.from_cfg(cfg.roadsim.camera)
    road = roads[0]
    x0, y0, psi0 = _road_pose(road, s0)
    x0, y0 = x0 - d0 * np.sin(psi0), y0 + d0 * np.cos(psi0)
    base = render_views(roads, cam, np.array([x0]), np.array([y0]), np.array([psi0]), "summer", cfg.roadsim)
    nx, ny = -np.sin(psi0), np.cos(psi0)
    exact = render_views(roads, cam, np.array([x0 + lateral * nx]), np.array([y0 + lateral * ny]),
                         np.array([psi0 + yaw]), "summer", cfg.roadsim)
    synth = synthesize_view(base, cam.intrinsics(), np.array([lateral]), np.array([yaw]))
    return exact, synth


def _road_pose(road, s):
    """(x, y, heading) of a road's centreline at arc length s (roadsim's Road; attribute names
    tried in order, since the roadsim wing owns that class)."""
    for name in ("pose", "at"):
        if hasattr(road, name):
            out = getattr(road, name)(s)
            if len(out) >= 3 and np.ndim(out[0]) == 0:
                return float(out[0]), float(out[1]), float(out[2])
            xy, psi = out[0], out[1]
            return float(xy[0]), float(xy[1]), float(psi)
    raise AttributeError("roadsim Road exposes neither pose(s) nor at(s)")


def roadsim_driving_log(folder: Path, frames: int = 400, *overrides: str) -> Path:
    """One continuous roadsim drive (the expert on one smoke-scale road, 32x80 px, 0.1 s apart)
    written as the Udacity simulator writes it: IMG/center_<stamp>.jpg and a headerless
    driving_log.csv whose steering is the road-wheel angle / 25 deg (+ = right) and speed in mph.
    Returns the folder; the exact recording (curvature 1/m, speed m/s) is in ``folder/truth.npz``."""
    import math
    from datetime import datetime, timedelta

    from synbench.config import compose
    from synbench.data.sources import get_reader

    cfg = compose(["experiment=smoke", "roadsim.dataset.train_episodes=1", "roadsim.dataset.val_episodes=0",
                   f"roadsim.dataset.frames={frames}", "roadsim.road.length_m=1200", *overrides])
    rec = get_reader("sim")(cfg)
    kappa, speed, t = (np.asarray(rec.columns[k], np.float64) for k in ("curvature", "speed", "t"))
    L, S = float(cfg.data.vehicle.wheelbase_m), float(cfg.data.vehicle.steering_ratio)
    steering = -S * np.arctan(L * kappa) / (math.radians(25) * S)       # road-wheel angle / 25 deg, + = right
    t0 = datetime(2016, 12, 1, 13, 30, 48)
    lines = []
    for i in range(frames):
        stamp = (t0 + timedelta(milliseconds=round(1000 * t[i]))).strftime("%Y_%m_%d_%H_%M_%S_%f")[:-3]
        rel = f"IMG/center_{stamp}.jpg"
        save_jpeg(folder / rel, rec.images[i])
        name = f"C:\\Users\\me\\lap\\{rel.replace('/', chr(92))}"
        lines.append(f"{name},{name},{name},{steering[i]:.8f},0.3,0,{speed[i] / 0.44704:.6f}")
    (folder / "driving_log.csv").write_text("\n".join(lines) + "\n")
    np.savez(folder / "truth.npz", curvature=kappa, speed=speed, t=t)
    return folder
