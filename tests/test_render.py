"""roadsim renderer: shapes, numba == numpy bit for bit, the road where the geometry says, seasons
differ as the paper's do; the `render` stage writes its two PNGs."""
import numpy as np
import pytest
from omegaconf import OmegaConf

from synbench.config import compose
from synbench.errors import UserError
from synbench.roadsim import Camera, Fleet, make_roads, render_views
from synbench.roadsim.render import backend_name, numba
from tests.conftest import run_cli


@pytest.fixture(scope="module")
def rc():
    return compose(["experiment=smoke"]).roadsim


def poses(roads, s, d, dyaw=0.0):
    p = np.array([r.pose(si, di) for r, si, di in zip(roads, s, d)])
    return p[:, 0], p[:, 1], p[:, 2] + dyaw


def test_shapes_dtypes_and_batched_equals_one_by_one(rc):
    cam = Camera(24, 64)
    roads = make_roads(rc, "test", 3, 0)
    x, y, yaw = poses(roads, [40.0, 120.0, 250.0], [-1.75, 0.5, -3.0])
    batch = render_views(roads, cam, x, y, yaw, "summer", rc)
    assert batch.shape == (3, 24, 64, 3) and batch.dtype == np.uint8
    for n in range(3):
        one = render_views(roads[n:n + 1], cam, x[n:n + 1], y[n:n + 1], yaw[n:n + 1], "summer", rc)
        np.testing.assert_array_equal(one[0], batch[n])


@pytest.mark.parametrize("season", ["summer", "winter"])
def test_numba_is_bit_identical_to_numpy(rc, season):
    cam = Camera(30, 72, hfov_deg=70.0, pitch_deg=4.0)
    roads = make_roads(rc, "val", 6, 2)
    rng = np.random.default_rng(0)
    s = rng.uniform(5, 380, 6)
    d = rng.uniform(-8, 8, 6)                           # on the road, on the verge, far off
    x, y, yaw = poses(roads, s, d, rng.uniform(-0.6, 0.6, 6))
    a = render_views(roads, cam, x, y, yaw, season, rc, backend="numpy")
    b = render_views(roads, cam, x, y, yaw, season, rc, backend="numba")
    np.testing.assert_array_equal(a, b)


def test_road_and_verge_are_where_the_geometry_puts_them(rc):
    """Car in its lane on the straight lead-in: the pixel seeing the lane centre 8 m ahead is asphalt,
    the one seeing a point 8 m right of the car is verge (green in summer, snow in winter)."""
    cam = Camera(48, 128)
    road = make_roads(rc, "train", 1, 0)[0]
    x, y, yaw = poses([road], [2.0], [-1.75])
    rays = cam.rays

    def pixel_of(X, Y):
        k = np.argmin((rays.gx - X) ** 2 + (rays.gy - Y) ** 2)
        p = int(np.flatnonzero(rays.ground_index == k)[0])
        return divmod(p, cam.width)

    lane, verge = pixel_of(8.0, 0.0), pixel_of(8.0, -8.0)
    sky = (0, cam.width // 2)
    img = {s: render_views([road], cam, x, y, yaw, s, rc)[0].astype(int) for s in ("summer", "winter")}
    for s in img:
        r, g, b = img[s][lane]
        assert max(r, g, b) - min(r, g, b) < 20 and 50 < g < 150, (s, img[s][lane])   # grey asphalt
    r, g, b = img["summer"][verge]
    assert g > r + 20 and g > b + 20                                                # green grass
    assert img["winter"][verge].min() > 180                                         # snow
    # left/right: 3.5 m left of the car is the other lane (asphalt), 3.5 m right is past the edge
    left, right = img["summer"][pixel_of(8.0, 3.5)], img["summer"][pixel_of(8.0, -3.5)]
    assert np.ptp(left) < 20 and right[1] > right[0] + 20
    assert pixel_of(8.0, 3.5)[1] < cam.width / 2 < pixel_of(8.0, -3.5)[1]             # left is left in the image
    assert img["summer"][sky][2] > img["summer"][sky][0] + 40                       # blue summer sky
    assert np.ptp(img["winter"][sky]) < 25                                          # grey overcast sky


def test_summer_and_winter_differ(rc):
    roads = make_roads(rc, "test", 8, 0)
    cam = Camera.from_cfg(rc.camera)
    frames = {}
    for season in ("summer", "winter"):
        f = Fleet(roads, cam, rc, season, 0)
        for _ in range(10):
            f.step(f.expert())
        frames[season] = f.observe().astype(float)
    diff = np.abs(frames["summer"] - frames["winter"]).mean()
    assert diff > 30
    lower = slice(cam.height // 2, None)                 # the ground half: snow is brighter than grass
    assert frames["winter"][:, lower].mean() > frames["summer"][:, lower].mean() + 30


def test_backend_names(rc):
    assert backend_name("numpy") == "numpy"
    assert backend_name("auto") == ("numba" if numba is not None else "numpy")
    with pytest.raises(UserError, match="valid: auto, numba, numpy"):
        backend_name("opengl")


def test_render_stage_writes_contact_sheet_and_birdseye(root):
    r = run_cli("render", "experiment=smoke", f"root={root}", "roadsim.preview.columns=2",
                "roadsim.preview.steps=120", "--json")
    assert r.returncode == 0, r.stderr
    import json
    out = json.loads(r.stdout.strip().splitlines()[-1])
    import matplotlib.image as mpimg
    sheet = mpimg.imread(out["contact_sheet"])
    bev = mpimg.imread(out["birdseye"])
    assert sheet.ndim == 3 and sheet.shape[1] > sheet.shape[0] and bev.ndim == 3
    assert out["expert_crashed"] is False and out["straight_wheel_crash_step"] is not None
    r2 = run_cli("render", "experiment=smoke", f"root={root}")
    assert r2.returncode == 2 and "overwrite" in r2.stderr


def test_render_stage_bad_size_is_user_error(root):
    r = run_cli("render", f"root={root}", "roadsim.camera.height=4")
    assert r.returncode == 2 and "roadsim.camera" in r.stderr
    assert not (root / "results").exists() or not any((root / "results").rglob("*.png"))


def test_unknown_season_is_user_error(rc):
    roads = make_roads(rc, "test", 1, 0)
    with pytest.raises(UserError, match="valid: summer, winter"):
        Fleet(roads, Camera(16, 40), OmegaConf.create(OmegaConf.to_container(rc)), "spring", 0)


# ------------------------------------------------------------------------------ the fast numba kernel
def _scene(rc, cam, season, n, seed):
    """n cars at random poses on their roads (on the lane, on the verge, far off, turned), rendered by
    the given backend; returns a function backend -> frames."""
    roads = make_roads(rc, "test", n, seed)
    rng = np.random.default_rng(seed)
    x, y, yaw = poses(roads, rng.uniform(5, 600, n), rng.uniform(-9, 9, n), rng.uniform(-0.7, 0.7, n))
    return lambda backend: render_views(roads, cam, x, y, yaw, season, rc, backend=backend)


@pytest.fixture
def numba_threads():
    """Restores numba's thread count after a test that changes it."""
    before = numba.get_num_threads()
    yield numba.config.NUMBA_NUM_THREADS
    numba.set_num_threads(before)


@pytest.mark.skipif(numba is None, reason="numba is not installed")
@pytest.mark.parametrize("season", ["summer", "winter"])
def test_numba_equals_numpy_at_the_paper_resolution(rc, season):
    """78x200, 9 cars: the size where float32 texture arithmetic once made numpy differ in a few pixels."""
    render = _scene(rc, Camera(78, 200), season, 9, 5)
    np.testing.assert_array_equal(render("numba"), render("numpy"))


@pytest.mark.skipif(numba is None, reason="numba is not installed")
@pytest.mark.parametrize("season,n,seed", [("summer", 1, 0), ("winter", 1, 1), ("summer", 7, 2), ("winter", 13, 3),
                                           ("summer", 32, 4)])
def test_parallel_equals_serial_and_the_old_kernel(rc, numba_threads, season, n, seed):
    """Any thread count gives the same bits as one thread, and as the previous (v1) numba kernel; batch
    sizes 1, odd and not a multiple of the rows per task."""
    from synbench.roadsim import render as R
    cam = Camera(48, 128)
    render = _scene(rc, cam, season, n, seed)
    numba.set_num_threads(1)
    serial = render("numba")
    for t in sorted({2, numba_threads}):
        numba.set_num_threads(t)
        np.testing.assert_array_equal(render("numba"), serial)
    np.testing.assert_array_equal(render("numpy"), serial)
    roads = make_roads(rc, "test", n, seed)
    rng = np.random.default_rng(seed)
    x, y, yaw = poses(roads, rng.uniform(5, 600, n), rng.uniform(-9, 9, n), rng.uniform(-0.7, 0.7, n))
    f = Fleet(roads, cam, rc, season, 0)
    f.x, f.y, f.yaw = x, y, yaw
    f._frenet(f.pack.nearest_s(x, y))
    out_v1 = np.empty((n, cam.height * cam.width, 3), np.uint8)
    R._render_numba_v1(out_v1, cam.width, cam.rays, f.look, f.pack, f.geom, *(np.ascontiguousarray(v, np.float64)
                       for v in (f.x, f.y, f.yaw, f.s)))
    np.testing.assert_array_equal(out_v1.reshape(f.observe().shape), f.observe())


@pytest.mark.skipif(numba is None, reason="numba is not installed")
def test_odd_cameras_and_sky_only_rows(rc):
    """A camera pitched up (rows of sky only, tree line across the frame) and a wide one looking down."""
    for cam in (Camera(20, 33, hfov_deg=120.0, pitch_deg=-3.0), Camera(17, 41, hfov_deg=30.0, pitch_deg=20.0)):
        render = _scene(rc, cam, "winter", 3, 7)
        np.testing.assert_array_equal(render("numba"), render("numpy"))


def test_observe_a_slice_of_the_cars_equals_those_rows(rc):
    roads = make_roads(rc, "test", 7, 0)
    f = Fleet(roads, Camera(24, 64), rc, "winter", 0)
    for _ in range(5):
        f.step(f.expert())
    full = f.observe()
    for sl in (slice(0, 3), slice(3, 7), slice(6, 7)):
        np.testing.assert_array_equal(f.observe(sl), full[sl])
