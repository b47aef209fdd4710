"""Season looks: palettes, world-fixed textures and the per-camera sky/haze tables.

Summer: green verge with bushes, blue sky, light haze, clean lines. Winter (as in the paper's
winter recordings): snow over the verge and the shoulders, snow on the road between the wheel
tracks, lines half covered, overcast sky, denser haze. Everything here is precomputed in numpy
and handed to both renderer backends, so the per-pixel work has no transcendental functions and
the numba and numpy paths agree bit for bit.

The networks train in the two TRAINING_SEASONS only; the UNSEEN_LOOKS draw the same roads (the same
world-fixed textures and geometry) in conditions training never saw, for the stress test:

* fog: the summer scene in dense fog. Light grey haze with haze_dist 12 m (the haze weight is
  1 - exp(-dist / haze_dist), so the meteorological visibility, contrast 2 %, is 3.912 * 12 = 47 m),
  the sky the haze colour, the tree line 90 % faded into it; the flat light of fog makes the verge
  greyer, its texture flatter and the paint dimmer (192 instead of 232).
* dusk: the summer scene after sunset: every surface at ~0.33 of its summer colour (and texture
  amplitude), a warm orange-pink horizon under a dark blue zenith, dim lines (paint ~2.2x the road's
  value instead of ~2.4x, a third of summer's road-line difference), a dim violet haze.
* autumn: ochre and brown verge, a wet darker road, fallen leaves: the verge colour over the shoulders
  and between the wheel tracks (the winter snow masks, knobs shoulder_snow and road_snow, which paint
  the verge colour) and over 35 % of the line paint, orange-brown trees, grey overcast sky.

``tree_haze`` (optional, default 0.35) is how far the distant tree line is faded into the haze colour.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from synbench.errors import UserError
from synbench.roadsim.camera import Camera

TEX = 512          # coarse texture tile, texels (power of two: indices wrap by & (TEX-1))
FINE = 256         # fine asphalt/snow texture tile, texels
TREES = 4096       # tree-line samples over 360 deg of azimuth

#: RGB 0..255 colours and shading knobs per season
SEASONS: dict[str, dict] = {
    "summer": dict(sky_top=(88, 138, 210), sky_horizon=(182, 203, 230), haze=(178, 194, 210),
                   ground=(78, 122, 46), ground_dark=(44, 68, 28), road=(96, 96, 100), line=(232, 232, 222),
                   trees=(34, 58, 30), ground_var=52.0, road_var=16.0, dark_from=0.68, haze_dist=260.0,
                   line_cover=0.0, shoulder_snow=0.0, road_snow=0.0, tree_height=0.05),
    "winter": dict(sky_top=(172, 179, 190), sky_horizon=(210, 214, 221), haze=(204, 208, 215),
                   ground=(234, 237, 243), ground_dark=(104, 100, 96), road=(78, 80, 86), line=(214, 214, 210),
                   trees=(66, 70, 74), ground_var=22.0, road_var=22.0, dark_from=0.8, haze_dist=140.0,
                   line_cover=0.6, shoulder_snow=1.0, road_snow=0.75, tree_height=0.04),
    # ---- looks training never saw (UNSEEN_LOOKS), on the same roads
    "fog": dict(sky_top=(196, 200, 204), sky_horizon=(196, 200, 204), haze=(196, 200, 204),
                ground=(104, 120, 88), ground_dark=(78, 90, 68), road=(110, 110, 114), line=(192, 192, 188),
                trees=(70, 84, 72), ground_var=30.0, road_var=10.0, dark_from=0.68, haze_dist=12.0,
                line_cover=0.0, shoulder_snow=0.0, road_snow=0.0, tree_height=0.05, tree_haze=0.9),
    "dusk": dict(sky_top=(18, 26, 62), sky_horizon=(182, 104, 88), haze=(58, 46, 60),
                 ground=(26, 40, 16), ground_dark=(15, 23, 10), road=(32, 32, 35), line=(70, 70, 68),
                 trees=(10, 16, 11), ground_var=17.0, road_var=5.0, dark_from=0.68, haze_dist=200.0,
                 line_cover=0.0, shoulder_snow=0.0, road_snow=0.0, tree_height=0.05, tree_haze=0.2),
    "autumn": dict(sky_top=(132, 144, 162), sky_horizon=(186, 188, 190), haze=(176, 176, 174),
                   ground=(150, 112, 48), ground_dark=(96, 62, 30), road=(62, 62, 66), line=(204, 202, 194),
                   trees=(128, 70, 28), ground_var=48.0, road_var=12.0, dark_from=0.72, haze_dist=180.0,
                   line_cover=0.35, shoulder_snow=0.7, road_snow=0.3, tree_height=0.05),
}
#: the seasons the networks are trained in, and the looks drawn only for the stress test
TRAINING_SEASONS = ("summer", "winter")
UNSEEN_LOOKS = ("fog", "dusk", "autumn")
assert tuple(SEASONS) == TRAINING_SEASONS + UNSEEN_LOOKS
PALETTE_ORDER = ("ground", "ground_dark", "road", "line", "haze", "trees")
#: order of the scalar knobs in Look.knobs (the renderer indexes them by these positions)
KNOB_ORDER = ("ground_var", "road_var", "dark_from", "line_cover", "shoulder_snow", "road_snow")


def _octave_layers(n: int, octaves: tuple[int, ...], rng: np.random.Generator, dims: int = 2) -> list[np.ndarray]:
    """Tileable value-noise layers ((n,) or (n, n)) in [0, 1]: smoothstep interpolation of a wrapped lattice."""
    layers = []
    for o in octaves:
        g = rng.random((o,) * dims)
        u = np.arange(n) * o / n
        i0 = np.floor(u).astype(np.int64)
        f = u - i0
        f = f * f * (3 - 2 * f)
        i1 = (i0 + 1) % o
        if dims == 1:
            layers.append(g[i0] * (1 - f) + g[i1] * f)
            continue
        rows = g[i0] * (1 - f)[:, None] + g[i1] * f[:, None]
        layers.append(rows[:, i0] * (1 - f)[None, :] + rows[:, i1] * f[None, :])
    return layers


def _fbm(n: int, octaves: tuple[int, ...], keep: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Fractal noise and its low-pass version (octaves past ``keep`` replaced by their mean 0.5),
    both mapped by the same affine map into [0, 1]: the low-pass one is the far-distance 'mip level'."""
    layers = _octave_layers(n, octaves, rng)
    amps = 0.6 ** np.arange(len(octaves))
    full = sum(a * l for a, l in zip(amps, layers))
    low = sum(a * (l if j < keep else 0.5) for j, (a, l) in enumerate(zip(amps, layers)))
    lo, hi = full.min(), full.max()
    return (full - lo) / (hi - lo), np.clip((low - lo) / (hi - lo), 0, 1)


@dataclass(frozen=True)
class Look:
    """Everything season- and camera-specific the renderer needs (float64 arrays).

    palette (6, 3): PALETTE_ORDER colours; knobs (6,): KNOB_ORDER; sky (P, 3): sky colour per pixel;
    haze_w (G,): haze weight 1 - exp(-dist / haze_dist) per ground pixel; tex, tex_low (TEX, TEX):
    verge texture and its low-pass; fine (FINE, FINE): asphalt/snow grain; treeline (TREES,): tree-top
    elevation per azimuth, rad.
    """

    season: str
    palette: np.ndarray
    knobs: np.ndarray
    sky: np.ndarray
    haze_w: np.ndarray
    tex: np.ndarray
    tex_low: np.ndarray
    fine: np.ndarray
    treeline: np.ndarray


@lru_cache(maxsize=16)
def textures(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """World-fixed textures shared by both seasons: (tex, tex_low, fine, treeline_unit in [0, 1])."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7E87]))
    tex, tex_low = _fbm(TEX, (8, 16, 32, 64, 128, 256), 3, rng)
    fine, _ = _fbm(FINE, (32, 64, 128, 256), 4, rng)
    line = _octave_layers(TREES, (16, 64, 256, 1024), rng, dims=1)
    tl = sum(0.55 ** j * l for j, l in enumerate(line))
    # float32 halves the cache footprint of the per-pixel gathers; both backends widen to float64 exactly
    f32 = lambda a: np.ascontiguousarray(a, np.float32)   # noqa: E731
    return f32(tex), f32(tex_low), f32(fine), (tl - tl.min()) / (tl.max() - tl.min())


def fog_look(visibility_m: float) -> str:
    """The name of the fog look at meteorological visibility ``visibility_m`` (m): ``fog-<v>m``."""
    return f"fog-{float(visibility_m):g}m"


def look_params(name: str) -> dict:
    """SEASONS[name], or for ``fog-<v>m`` (:func:`fog_look`) the fog look with haze_dist = v / 3.912 (m): the
    distance at which the haze weight 1 - exp(-d / haze_dist) reaches 98 % (Koschmieder's 2 % contrast)."""
    if name in SEASONS:
        return SEASONS[name]
    if name.startswith("fog-") and name.endswith("m"):
        try:
            v = float(name[4:-1])
        except ValueError:
            v = math.nan
        if v > 0 and math.isfinite(v):
            return {**SEASONS["fog"], "haze_dist": v / 3.912}
    raise UserError(f"roadsim: unknown season or look {name!r}; valid: {', '.join(SEASONS)}, fog-<visibility>m")


@lru_cache(maxsize=32)
def look_for(cam: Camera, season: str, texture_seed: int = 0) -> Look:
    """The Look of ``season`` (a training season, summer | winter, an unseen look, fog | dusk | autumn, or fog at
    a visibility, :func:`fog_look`) for camera ``cam``."""
    p = look_params(season)
    rays = cam.rays
    t = np.clip(rays.elev / 0.35, 0, 1)[:, None]      # sky gradient: horizon colour -> zenith colour
    sky = np.asarray(p["sky_horizon"], float) * (1 - t) + np.asarray(p["sky_top"], float) * t
    haze_w = 1 - np.exp(-rays.dist / p["haze_dist"])
    tex, tex_low, fine, tl = textures(int(texture_seed))
    palette = np.array([p[k] for k in PALETTE_ORDER], dtype=np.float64)
    th = p.get("tree_haze")
    if th is None:
        palette[5] = 0.65 * palette[5] + 0.35 * palette[4]   # distant trees are seen through haze
    else:
        palette[5] = (1.0 - th) * palette[5] + th * palette[4]
    return Look(season, palette, np.array([p[k] for k in KNOB_ORDER], np.float64), np.ascontiguousarray(sky),
                haze_w, tex, tex_low, fine, 0.006 + p["tree_height"] * tl)
