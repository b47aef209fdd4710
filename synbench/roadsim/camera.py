"""Front camera: pinhole intrinsics from a field of view, pitched down, at a height over a flat road.

The ground point of every pixel ray is precomputed once per camera (car frame: X forward, Y left,
metres), so rendering a frame is a per-pixel look-up of that point in road coordinates.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from synbench.errors import UserError


@dataclass(frozen=True)
class Camera:
    """height x width pixels; fx = fy = (width/2) / tan(hfov/2); principal point at the image centre."""

    height: int
    width: int
    hfov_deg: float = 50.0
    pitch_deg: float = 6.0
    height_m: float = 1.4
    max_dist_m: float = 400.0

    @classmethod
    def from_cfg(cls, cam_cfg) -> "Camera":
        cam = cls(int(cam_cfg.height), int(cam_cfg.width), float(cam_cfg.hfov_deg), float(cam_cfg.pitch_deg),
                  float(cam_cfg.height_m), float(cam_cfg.max_dist_m))
        if cam.height < 8 or cam.width < 8:
            raise UserError(f"roadsim.camera: {cam.height}x{cam.width} px is too small (>= 8x8)")
        if not 5.0 <= cam.hfov_deg <= 150.0:
            raise UserError(f"roadsim.camera.hfov_deg={cam.hfov_deg} is outside 5..150")
        return cam

    @property
    def fx(self) -> float:
        return (self.width / 2) / np.tan(np.deg2rad(self.hfov_deg) / 2)

    def intrinsics(self) -> dict:
        """{fx, fy, cx, cy} in pixels, height_m (m) and pitch_rad (down-tilt, rad) at this resolution."""
        return {"fx": float(self.fx), "fy": float(self.fx), "cx": self.width / 2, "cy": self.height / 2,
                "height_m": self.height_m, "pitch_rad": float(np.deg2rad(self.pitch_deg))}

    @cached_property
    def rays(self) -> "GroundRays":
        return GroundRays.of(self)


@dataclass(frozen=True)
class GroundRays:
    """Per-pixel geometry, pixels flattened row-major (P = H*W); ground arrays have G entries.

    ground_index (P,) int64: index into the ground arrays, -1 for sky pixels. gx, gy (G,): ground
    point in the car frame, m. dist (G,): its distance, m. fp_lat / fp_depth (G,): pixel footprint
    across / along the viewing direction on the ground, m (for anti-aliasing). elev, azim (P,): ray
    elevation above the horizon and azimuth (+ = left), rad.
    """

    ground_index: np.ndarray
    gx: np.ndarray
    gy: np.ndarray
    dist: np.ndarray
    fp_lat: np.ndarray
    fp_depth: np.ndarray
    elev: np.ndarray
    azim: np.ndarray

    @cached_property
    def inv_dist(self) -> np.ndarray:
        """(G,) 1 / dist, 1/m."""
        return 1.0 / self.dist

    @classmethod
    def of(cls, cam: Camera) -> "GroundRays":
        f = cam.fx
        u, v = np.meshgrid(np.arange(cam.width) + 0.5, np.arange(cam.height) + 0.5)
        a, b = ((u - cam.width / 2) / f).ravel(), ((v - cam.height / 2) / f).ravel()
        th = np.deg2rad(cam.pitch_deg)
        down = np.sin(th) + b * np.cos(th)     # ray components in the car frame (ray = fwd, -a, -down)
        fwd = np.cos(th) - b * np.sin(th)
        norm = np.sqrt(fwd ** 2 + a ** 2 + down ** 2)
        with np.errstate(divide="ignore"):
            t = np.where(down > 1e-9, cam.height_m / np.maximum(down, 1e-9), np.inf)
        gx_all, gy_all = t * fwd, -t * a
        dist_all = np.hypot(gx_all, gy_all)
        ground = (down > 1e-9) & (dist_all < cam.max_dist_m)
        idx = np.full(a.shape, -1, np.int64)
        idx[ground] = np.arange(int(ground.sum()))
        rng_all = t * norm                                          # range along the ray, m
        fp_lat = rng_all / f
        fp_depth = fp_lat * norm / np.maximum(down, 1e-9)             # grazing rays stretch along depth
        return cls(idx, gx_all[ground], gy_all[ground], dist_all[ground], fp_lat[ground], fp_depth[ground],
                   np.arctan2(-down, np.hypot(fwd, a)), np.arctan2(-a, fwd))
