"""Procedural roads: a seeded piecewise-linear curvature profile integrated into a centreline.

A road is straights, constant-curvature arcs and clothoid ramps (curvature linear in arc length).
Every profile knot sits on the sample grid s_i = i * ds, so curvature is linear between samples and
the heading psi_i = integral of kappa is integrated exactly by the trapezoid rule; positions are
integrated with Simpson's rule using the exact mid-sample heading (error ~1e-12 m). The curvature
label kappa(s) is the profile itself, exact by construction.

Conventions: world x east, y north, heading CCW from +x; Frenet (s, d) = arc length along the
centreline and signed lateral offset (+ = left).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synbench.errors import UserError

#: seed-stream code per split: the three road sets come from disjoint SeedSequence streams
SPLITS = {"train": 1, "val": 2, "test": 3}


@dataclass
class Road:
    """One road. Arrays have M samples at spacing ``ds`` (m): s, kappa (1/m), heading (rad), x, y (m)."""

    road_id: str
    ds: float
    knots_s: np.ndarray   # (K,) arc length of the profile knots, m
    knots_k: np.ndarray   # (K,) curvature at the knots, 1/m
    s: np.ndarray
    kappa: np.ndarray
    heading: np.ndarray
    x: np.ndarray
    y: np.ndarray

    @property
    def length(self) -> float:
        """Arc length of the centreline, m."""
        return float(self.s[-1])

    def curvature(self, s) -> np.ndarray:
        """Exact curvature label kappa(s), 1/m (the profile; clamped at the ends)."""
        return np.interp(s, self.knots_s, self.knots_k)

    def heading_at(self, s) -> np.ndarray:
        """Exact heading psi(s), rad: psi_i + kappa_i u + (kappa_{i+1} - kappa_i) u^2 / (2 ds)."""
        i, u = self._cell(s)
        k0, k1 = self.kappa[i], self.kappa[i + 1]
        return self.heading[i] + k0 * u + (k1 - k0) * u * u / (2 * self.ds)

    def point(self, s) -> tuple[np.ndarray, np.ndarray]:
        """Centreline position (x, y) at arc length s, m (Simpson over the partial sample cell)."""
        i, u = self._cell(s)
        s = np.asarray(s, dtype=np.float64)
        h0, hm, h1 = self.heading[i], self.heading_at(s - u / 2), self.heading_at(s)
        x = self.x[i] + u / 6 * (np.cos(h0) + 4 * np.cos(hm) + np.cos(h1))
        y = self.y[i] + u / 6 * (np.sin(h0) + 4 * np.sin(hm) + np.sin(h1))
        return x, y

    def pose(self, s, d=0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World (x, y, heading) of the point at Frenet (s, d): centreline point + d * left normal."""
        x, y = self.point(s)
        h = self.heading_at(s)
        return x - d * np.sin(h), y + d * np.cos(h), h

    def _cell(self, s):
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        i = np.minimum((s / self.ds).astype(np.int64), len(self.s) - 2)
        return i, s - i * self.ds


def curvature_profile(rc, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Knots (s, kappa) of a random profile of total length >= rc.length_m, all on the ds grid.

    Segments are a clothoid ramp from the previous curvature followed by an arc. When the heading is
    past half the bound the next arc turns back, and arcs stop before |heading| > max_heading_deg,
    so |heading| stays below max_heading + kappa_max * ramp_max / 2 (< 90 deg for the presets): the
    road is then a graph over x and can never cross itself.
    """
    ds = float(rc.ds_m)
    q = lambda v: round(float(v) / ds) * ds   # noqa: E731 - snap to the sample grid
    max_h = np.deg2rad(float(rc.max_heading_deg))
    s, k_prev, psi = q(rc.lead_in_m), 0.0, 0.0
    knots_s, knots_k = [0.0, s], [0.0, 0.0]
    while s < float(rc.length_m):
        ramp = q(rng.uniform(*rc.ramp_m))
        arc = q(rng.uniform(*rc.arc_m))
        if rng.random() < float(rc.p_straight):
            k = 0.0
        else:
            sign = rng.choice((-1.0, 1.0)) if abs(psi) < max_h / 2 else -np.sign(psi)
            k = sign * rng.uniform(float(rc.kappa_min), float(rc.kappa_max))
        psi_ramp = psi + ramp * (k_prev + k) / 2
        if k != 0.0:   # shorten the arc so that it ends inside the heading bound
            room = max(max_h - np.sign(k) * psi_ramp, 0.0)
            arc = min(arc, np.floor(room / abs(k) / ds) * ds)
        knots_s += [s + ramp, s + ramp + arc]
        knots_k += [k, k]
        psi = psi_ramp + arc * k
        s, k_prev = s + ramp + arc, k
    return np.asarray(knots_s), np.asarray(knots_k)


def build_road(road_id: str, knots_s: np.ndarray, knots_k: np.ndarray, length: float, ds: float) -> Road:
    """Integrate a profile into a centreline of ``length`` m sampled every ``ds`` m."""
    m = int(round(length / ds)) + 1
    s = np.arange(m) * ds
    kappa = np.interp(s, knots_s, knots_k)
    k0, k1 = kappa[:-1], kappa[1:]
    heading = np.concatenate([[0.0], np.cumsum(ds * (k0 + k1) / 2)])   # exact for linear kappa
    h0, h1 = heading[:-1], heading[1:]
    hm = h0 + ds * (3 * k0 + k1) / 8                                   # exact heading at mid-cell
    dx = ds / 6 * (np.cos(h0) + 4 * np.cos(hm) + np.cos(h1))
    dy = ds / 6 * (np.sin(h0) + 4 * np.sin(hm) + np.sin(h1))
    x = np.concatenate([[0.0], np.cumsum(dx)])
    y = np.concatenate([[0.0], np.cumsum(dy)])
    return Road(road_id, ds, knots_s, knots_k, s, kappa, heading, x, y)


def road_seed(seed: int, split: str, index: int) -> np.random.SeedSequence:
    """The seed stream of road ``index`` of ``split``: disjoint across splits and indices."""
    if split not in SPLITS:
        raise UserError(f"roadsim: unknown split {split!r}; valid: {', '.join(SPLITS)}")
    return np.random.SeedSequence([int(seed), SPLITS[split], int(index)])


def make_roads(roadsim_cfg, split: str, n: int, seed: int, start: int = 0) -> list[Road]:
    """Roads ``start .. start+n-1`` of ``split`` (train | val | test) for ``seed``; same args, same roads."""
    rc = roadsim_cfg.road
    if float(rc.kappa_max) * float(rc.ramp_m[1]) / 2 + np.deg2rad(float(rc.max_heading_deg)) >= np.pi / 2:
        raise UserError("roadsim.road: max_heading_deg + kappa_max*ramp_m[1]/2 must stay below 90 deg "
                        "(else a road may loop back onto itself)")
    roads = []
    for i in range(start, start + int(n)):
        rng = np.random.default_rng(road_seed(seed, split, i))
        ks, kk = curvature_profile(rc, rng)
        roads.append(build_road(f"{split}-{seed}-{i}", ks, kk, float(rc.length_m), float(rc.ds_m)))
    return roads


# ------------------------------------------------------------------------------------ batches
@dataclass
class RoadPack:
    """N roads padded to M samples for batched look-ups: cx, cy, cos_h, sin_h, heading, kappa (N, M)
    float64 (centreline, heading's cosine/sine, heading in rad, curvature in 1/m), count (N,) samples."""

    roads: list
    ds: float
    cx: np.ndarray
    cy: np.ndarray
    cos_h: np.ndarray
    sin_h: np.ndarray
    heading: np.ndarray
    kappa: np.ndarray
    count: np.ndarray
    table: np.ndarray     # (N, M, 4): cx, cy, cos_h, sin_h interleaved (the four above are views of it)

    @classmethod
    def of(cls, roads: list[Road]) -> "RoadPack":
        ds = roads[0].ds
        if any(r.ds != ds for r in roads):
            raise ValueError("all roads of a batch need the same sample spacing ds")
        m = max(len(r.s) for r in roads)
        # the renderer reads cx, cy, cos_h, sin_h of one sample together: interleave them (one cache line)
        table = np.zeros((len(roads), m, 4))
        heading, kappa = np.zeros((len(roads), m)), np.zeros((len(roads), m))
        for n, r in enumerate(roads):
            table[n, :len(r.s)] = np.stack([r.x, r.y, np.cos(r.heading), np.sin(r.heading)], axis=1)
            heading[n, :len(r.s)], kappa[n, :len(r.s)] = r.heading, r.kappa
        return cls(roads, ds, table[..., 0], table[..., 1], table[..., 2], table[..., 3], heading, kappa,
                   np.array([len(r.s) for r in roads], np.int64), table)

    @property
    def length(self) -> np.ndarray:
        """(N,) road lengths, m."""
        return (self.count - 1) * self.ds

    def _cell(self, s):
        s = np.clip(np.asarray(s, np.float64), 0.0, self.length)
        i = np.minimum((s / self.ds).astype(np.int64), self.count - 2)
        return np.arange(len(self.count)), i, s - i * self.ds

    def curvature(self, s) -> np.ndarray:
        """(N,) exact curvature of road n at s[n], 1/m (linear between samples, as the profile is)."""
        r, i, u = self._cell(s)
        return self.kappa[r, i] + (self.kappa[r, i + 1] - self.kappa[r, i]) * u / self.ds

    def heading_at(self, s) -> np.ndarray:
        """(N,) exact heading of road n at s[n], rad (see Road.heading_at)."""
        r, i, u = self._cell(s)
        k0, k1 = self.kappa[r, i], self.kappa[r, i + 1]
        return self.heading[r, i] + k0 * u + (k1 - k0) * u * u / (2 * self.ds)

    def project(self, x: np.ndarray, y: np.ndarray, s_guess: np.ndarray, iters: int = 6):
        """Frenet (s, d) of one world point per road, (N,) each, by foot-point iteration from s_guess.

        Each iteration snaps s to the nearest sample and adds the tangential part of the offset
        (divided by 1 - kappa d on the last one); the centreline's deviation from a sample's tangent
        within half a cell is kappa * ds^2 / 8 < 1e-4 m for the presets.
        """
        rows = np.arange(len(self.count))
        s = np.asarray(s_guess, dtype=np.float64)
        for _ in range(iters):
            i = np.clip(np.floor(s / self.ds + 0.5).astype(np.int64), 0, self.count - 1)
            dx, dy = x - self.cx[rows, i], y - self.cy[rows, i]
            t = dx * self.cos_h[rows, i] + dy * self.sin_h[rows, i]
            s = i * self.ds + t
        d = -dx * self.sin_h[rows, i] + dy * self.cos_h[rows, i]
        # a point d off the centreline moves (1 - kappa d) m per metre of s: undo that on the last step
        # (only near the road: far off, on the inside of a bend, the factor goes to zero)
        stretch = 1 - self.kappa[rows, i] * d
        return i * self.ds + np.where(stretch > 0.5, t / np.maximum(stretch, 0.5), t), d

    def nearest_s(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Arc length of the nearest centreline sample of each road to (x[n], y[n]) (global search), m."""
        d2 = (self.cx - np.asarray(x)[:, None]) ** 2 + (self.cy - np.asarray(y)[:, None]) ** 2
        d2[np.arange(self.cx.shape[1])[None, :] >= self.count[:, None]] = np.inf
        return np.argmin(d2, axis=1) * self.ds
