"""roadsim looks training never saw (fog, dusk, autumn): drawn on the same roads by both backends bit for
bit, summer and winter untouched, and each as different from summer as its name says."""
import numpy as np
import pytest

from synbench.config import compose
from synbench.errors import UserError
from synbench.roadsim import Camera, make_roads, render_views
from synbench.roadsim.fleet import RoadPack
from synbench.roadsim.looks import (KNOB_ORDER, PALETTE_ORDER, SEASONS, TRAINING_SEASONS, UNSEEN_LOOKS, Look,
                                    look_for, textures)
from synbench.roadsim.render import geometry, numba, render

#: summer and winter as they were before the unseen looks came (the training data depends on every value)
FROZEN = {
    "summer": dict(sky_top=(88, 138, 210), sky_horizon=(182, 203, 230), haze=(178, 194, 210),
                   ground=(78, 122, 46), ground_dark=(44, 68, 28), road=(96, 96, 100), line=(232, 232, 222),
                   trees=(34, 58, 30), ground_var=52.0, road_var=16.0, dark_from=0.68, haze_dist=260.0,
                   line_cover=0.0, shoulder_snow=0.0, road_snow=0.0, tree_height=0.05),
    "winter": dict(sky_top=(172, 179, 190), sky_horizon=(210, 214, 221), haze=(204, 208, 215),
                   ground=(234, 237, 243), ground_dark=(104, 100, 96), road=(78, 80, 86), line=(214, 214, 210),
                   trees=(66, 70, 74), ground_var=22.0, road_var=22.0, dark_from=0.8, haze_dist=140.0,
                   line_cover=0.6, shoulder_snow=1.0, road_snow=0.75, tree_height=0.04),
}


@pytest.fixture(scope="module")
def rc():
    return compose(["experiment=smoke"]).roadsim


def scene(rc, n=6, seed=2, split="val"):
    """n cars at random poses (in the lane, on the verge, turned) on their roads."""
    roads = make_roads(rc, split, n, seed)
    rng = np.random.default_rng(seed)
    p = np.array([r.pose(s, d) for r, s, d in zip(roads, rng.uniform(5, 380, n), rng.uniform(-4, 3, n))])
    return roads, p[:, 0], p[:, 1], p[:, 2] + rng.uniform(-0.3, 0.3, n)


def original_look(cam: Camera, season: str, texture_seed: int) -> Look:
    """look_for as it was before the unseen looks, on the frozen palettes."""
    p = FROZEN[season]
    rays = cam.rays
    t = np.clip(rays.elev / 0.35, 0, 1)[:, None]
    sky = np.asarray(p["sky_horizon"], float) * (1 - t) + np.asarray(p["sky_top"], float) * t
    haze_w = 1 - np.exp(-rays.dist / p["haze_dist"])
    tex, tex_low, fine, tl = textures(int(texture_seed))
    palette = np.array([p[k] for k in PALETTE_ORDER], dtype=np.float64)
    palette[5] = 0.65 * palette[5] + 0.35 * palette[4]
    return Look(season, palette, np.array([p[k] for k in KNOB_ORDER], np.float64), np.ascontiguousarray(sky),
                haze_w, tex, tex_low, fine, 0.006 + p["tree_height"] * tl)


def test_names():
    assert TRAINING_SEASONS == ("summer", "winter")
    assert UNSEEN_LOOKS[:2] == ("fog", "dusk") and set(UNSEEN_LOOKS).isdisjoint(TRAINING_SEASONS)
    assert tuple(SEASONS) == TRAINING_SEASONS + UNSEEN_LOOKS
    for name in UNSEEN_LOOKS:                      # every look has every knob the renderer reads
        assert set(PALETTE_ORDER + KNOB_ORDER) | {"sky_top", "sky_horizon", "haze_dist", "tree_height"} <= set(SEASONS[name])


def test_unknown_look_lists_every_name():
    with pytest.raises(UserError, match="valid: summer, winter, fog, dusk, autumn"):
        look_for(Camera(16, 40), "spring")


@pytest.mark.parametrize("season", TRAINING_SEASONS)
def test_training_seasons_are_unchanged(rc, season):
    assert SEASONS[season] == FROZEN[season]
    cam = Camera(30, 72)
    roads, x, y, yaw = scene(rc)
    seed = int(rc.look.texture_seed)
    new, old = look_for(cam, season, seed), original_look(cam, season, seed)
    for field in ("palette", "knobs", "sky", "haze_w", "treeline"):
        np.testing.assert_array_equal(getattr(new, field), getattr(old, field))
    pack = RoadPack.of(list(roads))
    s, _ = pack.project(x, y, pack.nearest_s(x, y))
    for backend in ("numpy",) + (("numba",) if numba is not None else ()):
        ref = render(pack, cam, old, geometry(rc.road), x, y, yaw, s, backend=backend)
        np.testing.assert_array_equal(render_views(roads, cam, x, y, yaw, season, rc, backend=backend), ref)


@pytest.mark.skipif(numba is None, reason="numba is not installed")
@pytest.mark.parametrize("look", UNSEEN_LOOKS)
def test_numba_is_bit_identical_to_numpy(rc, look):
    cam = Camera(30, 72, hfov_deg=70.0, pitch_deg=4.0)
    roads, x, y, yaw = scene(rc)
    a = render_views(roads, cam, x, y, yaw, look, rc, backend="numpy")
    b = render_views(roads, cam, x, y, yaw, look, rc, backend="numba")
    assert a.shape == (6, 30, 72, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)


@pytest.fixture(scope="module")
def frames(rc):
    cam = Camera(48, 128)
    roads, x, y, yaw = scene(rc, n=12, seed=0, split="test")
    return {k: render_views(roads, cam, x, y, yaw, k, rc).astype(float) for k in ("summer",) + UNSEEN_LOOKS}


def test_fog_flattens_the_frame(frames):
    assert frames["fog"].std() <= 0.6 * frames["summer"].std()
    assert frames["fog"].mean() > frames["summer"].mean()                  # light grey haze
    assert np.ptp(frames["fog"][:, 0], axis=-1).max() < 12                 # the sky row: grey haze
    look = look_for(Camera(48, 128), "fog")
    np.testing.assert_allclose(look.sky, np.broadcast_to(np.asarray(SEASONS["fog"]["haze"], float), look.sky.shape))


def test_dusk_is_dark_with_a_warm_horizon(frames):
    assert frames["dusk"].mean() <= 0.5 * frames["summer"].mean()
    horizon = SEASONS["dusk"]["sky_horizon"]
    assert horizon[0] > horizon[1] > 60 and horizon[0] > horizon[2]        # orange-pink
    top = SEASONS["dusk"]["sky_top"]
    assert top[2] > top[0] and max(top) < 80                               # dark blue zenith
    p = SEASONS["dusk"]
    s = SEASONS["summer"]
    assert p["line"][0] - p["road"][0] < 0.5 * (s["line"][0] - s["road"][0])   # dim lines


def test_autumn_verge_is_ochre(frames):
    def ochre(f):
        r, g, b = f[:, 24:, :, 0], f[:, 24:, :, 1], f[:, 24:, :, 2]          # the ground half
        return ((r > g + 10) & (g > b + 20)).mean()
    assert ochre(frames["autumn"]) > 0.25 and ochre(frames["summer"]) == 0
    assert np.abs(frames["autumn"] - frames["summer"]).mean() > 15
