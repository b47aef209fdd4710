"""Ground-plane view synthesis (VISTA-1 idea): the recorded frame as seen from a pose offset.

For a flat road, a camera moved by lateral offset t (m, + = left) and yaw theta (rad, + = left,
CCW seen from above) sees the ground through the homography

    H = K (R + T n^T / d) K^-1         (source pixel -> target pixel)

with R, T the source-to-target camera transform, n the ground normal in the source camera
frame and d the camera height. Pixels above the horizon (and anything not on the ground) smear,
as in VISTA; the road itself is exact up to resampling.

Frames: vehicle X forward, Y left, Z up; camera (OpenCV) x right, y down, z forward, pitched
down by ``pitch_rad``. Intrinsics use roadsim's convention (synbench.roadsim.Camera.intrinsics):
continuous image coordinates in which pixel (row i, column j) has its centre at (j + 0.5, i + 0.5),
so a centred principal point is (W/2, H/2).
"""
from __future__ import annotations

import cv2
import numpy as np


def intrinsic_matrix(intr: dict) -> np.ndarray:
    """K (3, 3) from {fx, fy, cx, cy}."""
    return np.array([[intr["fx"], 0.0, intr["cx"]], [0.0, intr["fy"], intr["cy"]], [0.0, 0.0, 1.0]])


def vehicle_to_camera(pitch_rad: float) -> np.ndarray:
    """Rotation A (3, 3): camera coords = A @ vehicle coords (rows: camera x, y, z in vehicle axes)."""
    s, c = np.sin(pitch_rad), np.cos(pitch_rad)
    return np.array([[0.0, -1.0, 0.0],       # x right  = -Y
                     [-s, 0.0, -c],          # y down, tilted forward by the pitch
                     [c, 0.0, -s]])          # z forward, tilted down


def ground_homography(intr: dict, lateral: float, yaw: float, forward: float = 0.0) -> np.ndarray:
    """H (3, 3) mapping source pixels (recorded pose) to target pixels (pose offset by lateral, yaw and
    forward, m along the recorded heading).

    Target vehicle frame: P' = Rz(-yaw) (P - [forward, lateral, 0]); the camera is at height d = height_m
    above the origin of each vehicle frame, so the ground plane is n^T X = d in camera coords.
    """
    A = vehicle_to_camera(float(intr["pitch_rad"]))
    cz, sz = np.cos(yaw), np.sin(yaw)
    rz_inv = np.array([[cz, sz, 0.0], [-sz, cz, 0.0], [0.0, 0.0, 1.0]])      # Rz(-yaw)
    R = A @ rz_inv @ A.T
    T = -A @ rz_inv @ np.array([forward, lateral, 0.0])
    n = -A @ np.array([0.0, 0.0, 1.0])        # ground normal (pointing down) in camera coords
    d = float(intr["height_m"])
    K = intrinsic_matrix(intr)
    return K @ (R + np.outer(T, n) / d) @ np.linalg.inv(K)


def rotation_homography(intr: dict, yaw: float) -> np.ndarray:
    """K R K^-1 (3, 3): the image motion of points at infinity under a yaw (+ = left)."""
    A = vehicle_to_camera(float(intr["pitch_rad"]))
    cz, sz = np.cos(yaw), np.sin(yaw)
    R = A @ np.array([[cz, sz, 0.0], [-sz, cz, 0.0], [0.0, 0.0, 1.0]]) @ A.T
    K = intrinsic_matrix(intr)
    return K @ R @ np.linalg.inv(K)


def horizon_row(intr: dict) -> float:
    """Image row (px) of the horizon: rays above it never meet the ground."""
    return float(intr["cy"] - intr["fy"] * np.tan(float(intr["pitch_rad"])))


def source_points(intr: dict, height: int, width: int, lateral: float, yaw: float, forward: float = 0.0) -> np.ndarray:
    """(2, H*W) where each pixel centre of the view from the offset pose lies in the recorded camera's image
    (continuous px, row-major): ground rows through :func:`ground_homography`, rows at or above the horizon
    + 1 px as a pure rotation (:func:`rotation_homography`), as :func:`synthesize_view` warps them."""
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    target = np.stack([u.ravel(), v.ravel(), np.ones(height * width)])
    src = np.linalg.inv(ground_homography(intr, lateral, yaw, forward)) @ target
    sky = v.ravel() <= horizon_row(intr) + 1.0
    src[:, sky] = np.linalg.inv(rotation_homography(intr, yaw)) @ target[:, sky]
    return src[:2] / src[2]


def view_margin(intr: dict, height: int, width: int, lateral_m: float, yaw_rad: float,
                forward_m: float = 0.0) -> tuple[int, int]:
    """(rows, columns) px to add on each side of a height x width recorded frame so that every view from a
    pose within +-lateral_m m, +-yaw_rad rad and +-forward_m m of the recorded one sees only what the wider
    recording saw (flat ground; the extreme poses bound it: a pixel's source moves monotonically with each
    offset). A view synthesiser (VISTA) fills what the recording did not see with black."""
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for lat in (-lateral_m, 0.0, lateral_m):
        for yaw in (-yaw_rad, 0.0, yaw_rad):
            for fwd in (-forward_m, 0.0, forward_m):
                p = source_points(intr, height, width, lat, yaw, fwd)
                lo, hi = np.minimum(lo, p.min(axis=1)), np.maximum(hi, p.max(axis=1))
    cols = max(0.0, -lo[0], hi[0] - width)
    rows = max(0.0, -lo[1], hi[1] - height)
    return int(np.ceil(rows - 1e-9)), int(np.ceil(cols - 1e-9))


def synthesize_view(frames: np.ndarray, intrinsics: dict, lateral: np.ndarray, yaw: np.ndarray,
                    interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """Warp recorded frames to offset poses by the ground-plane homography.

    frames uint8 (N, H, W, 3); intrinsics {fx, fy, cx, cy, height_m, pitch_rad} at this resolution;
    lateral (N,) m, + = left; yaw (N,) rad, + = left. Returns uint8 (N, H, W, 3). Target pixels
    at or above the horizon (no ground) and those mapping outside the frame take the nearest
    valid source pixel along the border (cv2.BORDER_REPLICATE).
    """
    frames = np.asarray(frames)
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"frames must be uint8 (N, H, W, 3), got {frames.dtype} {frames.shape}")
    n, h, w, _ = frames.shape
    lateral = np.broadcast_to(np.asarray(lateral, np.float64), (n,))
    yaw = np.broadcast_to(np.asarray(yaw, np.float64), (n,))
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)           # pixel centres
    target = np.stack([u.ravel(), v.ravel(), np.ones(h * w)])            # (3, H*W)
    # Rows at or above the horizon have no ground point; warp them as a pure rotation (infinitely
    # far away), which is what the sky and distant scenery do under a yaw.
    sky = v.ravel() <= horizon_row(intrinsics) + 1.0
    out = np.empty_like(frames)
    for i in range(n):
        if lateral[i] == 0.0 and yaw[i] == 0.0:
            out[i] = frames[i]
            continue
        H_inv = np.linalg.inv(ground_homography(intrinsics, float(lateral[i]), float(yaw[i])))
        src = H_inv @ target
        src[:, sky] = np.linalg.inv(rotation_homography(intrinsics, float(yaw[i]))) @ target[:, sky]
        z = src[2]
        bad = z <= 1e-9                                                    # behind the camera
        z = np.where(bad, 1.0, z)
        # back to cv2.remap's pixel indices (centre of pixel j at j)
        mx = (src[0] / z - 0.5).astype(np.float32).reshape(h, w)
        my = (src[1] / z - 0.5).astype(np.float32).reshape(h, w)
        out[i] = cv2.remap(frames[i], mx, my, interpolation, borderMode=cv2.BORDER_REPLICATE)
    return out
