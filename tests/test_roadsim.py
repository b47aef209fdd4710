"""roadsim world: roads against finite differences, camera against its own projection, vehicle and
expert against closed-form solutions, crash rule, closed-loop driving, seeding."""
import numpy as np
import pytest
from omegaconf import OmegaConf

from synbench.config import compose
from synbench.errors import UserError
from synbench.roadsim import Camera, Fleet, RoadPack, make_roads
from synbench.roadsim.expert import OUNoise
from synbench.roadsim.vehicle import arc_step, crashed, steer_step, steering_angle


@pytest.fixture(scope="module")
def rc():
    return compose(["experiment=smoke"]).roadsim


def with_(rc, **kv):
    c = OmegaConf.create(OmegaConf.to_container(rc, resolve=True))
    for k, v in kv.items():
        OmegaConf.update(c, k, v)
    return c


# ------------------------------------------------------------------------------------ roads
def test_curvature_labels_match_finite_differences_of_the_centreline(rc):
    for road in make_roads(rc, "train", 3, 7):
        x, y, ds = road.x, road.y, road.ds
        # heading of each chord, then curvature as the turn between neighbouring chords per metre
        chord = np.unwrap(np.arctan2(np.diff(y), np.diff(x)))
        kappa_fd = np.diff(chord) / ds                                  # at samples 1..M-2
        # kappa is linear between knots, where the chord turn is exact to O(ds^2 kappa^3); at a knot
        # (a kink of the profile) the difference averages the two slopes: |error| <= ds * max|kappa'|
        near_knot = np.min(np.abs(road.s[1:-1, None] - road.knots_s[None, :]), axis=1) < ds * 1.01
        err = np.abs(kappa_fd - road.kappa[1:-1])
        assert err[~near_knot].max() < 1e-7
        assert err[near_knot].max() < ds * rc.road.kappa_max * 2 / rc.road.ramp_m[0]
        assert np.abs(road.kappa).max() > 0.002                         # the roads do curve
        # heading label against the chord direction at mid-samples (exact chord angle = mid heading + O(ds^2 kappa'))
        mid = road.s[:-1] + ds / 2
        np.testing.assert_allclose(road.heading_at(mid), chord, atol=1e-5)


def test_point_and_pose_are_consistent_with_the_samples_and_projection(rc):
    road = make_roads(rc, "val", 1, 3)[0]
    x, y = road.point(road.s[::40])
    np.testing.assert_allclose(x, road.x[::40], atol=1e-9)
    np.testing.assert_allclose(y, road.y[::40], atol=1e-9)
    s = np.linspace(5, road.length - 5, 50)
    d = np.linspace(-3, 3, 50)
    px, py, _ = road.pose(s, d)
    pack = RoadPack.of([road] * 50)
    s2, d2 = pack.project(px, py, s + 0.7)
    np.testing.assert_allclose(s2, s, atol=2e-4)
    np.testing.assert_allclose(d2, d, atol=2e-4)
    # arc length between samples: chord lengths sum to the road length (to O(kappa^2 ds^3))
    assert np.hypot(np.diff(road.x), np.diff(road.y)).sum() == pytest.approx(road.length, rel=1e-6)


def test_road_sets_are_seeded_and_disjoint_across_splits(rc):
    a = make_roads(rc, "train", 4, 0)
    b = make_roads(rc, "train", 4, 0)
    assert all(np.array_equal(r.kappa, q.kappa) for r, q in zip(a, b))
    profiles = {tuple(np.round(r.knots_k, 12)) + tuple(r.knots_s) for split in ("train", "val", "test")
                for r in make_roads(rc, split, 6, 0)}
    assert len(profiles) == 18
    assert make_roads(rc, "train", 2, 0, start=2)[1].road_id == a[3].road_id
    np.testing.assert_array_equal(make_roads(rc, "train", 2, 0, start=2)[1].kappa, a[3].kappa)
    with pytest.raises(UserError, match="valid: train, val, test"):
        make_roads(rc, "holdout", 1, 0)


def test_roads_stay_a_graph_over_x(rc):
    """|heading| < 90 deg everywhere, so x grows along every road and it cannot cross itself."""
    lim = np.deg2rad(rc.road.max_heading_deg) + rc.road.kappa_max * rc.road.ramp_m[1] / 2
    for r in make_roads(rc, "test", 20, 1):
        assert np.abs(r.heading).max() <= lim + 1e-9 < np.pi / 2
        assert np.all(np.diff(r.x) > 0)


# ------------------------------------------------------------------------------------ camera
def test_camera_ground_points_project_back_onto_their_pixels():
    cam = Camera(30, 80, hfov_deg=60.0, pitch_deg=5.0, height_m=1.5)
    k, rays = cam.intrinsics(), cam.rays
    th = k["pitch_rad"]
    # car frame (X fwd, Y left, Z up) -> camera frame (right, down, forward), pitched down by th
    X, Y, Z = rays.gx, rays.gy, -k["height_m"] * np.ones_like(rays.gx)
    right, down0 = -Y, -Z
    fwd = np.cos(th) * X + np.sin(th) * down0
    down = -np.sin(th) * X + np.cos(th) * down0
    u = k["fx"] * right / fwd + k["cx"]
    v = k["fy"] * down / fwd + k["cy"]
    ground = np.flatnonzero(rays.ground_index >= 0)
    np.testing.assert_allclose(u, ground % cam.width + 0.5, atol=1e-9)
    np.testing.assert_allclose(v, ground // cam.width + 0.5, atol=1e-9)
    horizon = k["cy"] - k["fy"] * np.tan(th)                 # rows above it see the sky
    rows = ground // cam.width
    assert rows.min() + 0.5 > horizon and (rows.min() - 0.5) < horizon + 1.0


# ------------------------------------------------------------------------------------ vehicle
def test_arc_step_follows_the_exact_circle():
    k, r = 0.02, 50.0
    x, y, yaw = np.zeros(3), np.zeros(3), np.zeros(3)
    kap = np.array([k, -k, 0.0])
    for _ in range(100):                                       # 100 steps of length 2*pi*r/100
        x, y, yaw = arc_step(x, y, yaw, kap, np.full(3, 2 * np.pi * r / 100))
    np.testing.assert_allclose(x[:2], 0.0, atol=1e-9)          # a full circle comes home
    np.testing.assert_allclose(y[:2], 0.0, atol=1e-9)
    assert x[2] == pytest.approx(2 * np.pi * r) and y[2] == 0
    x, y, _ = arc_step(np.zeros(1), np.zeros(1), np.zeros(1), np.array([k]), np.array([30.0]))
    assert x[0] == pytest.approx(np.sin(k * 30) / k) and y[0] == pytest.approx((1 - np.cos(k * 30)) / k)


def test_arc_step_gives_scalars_the_floats_of_arrays():
    """data.gpl drives one car with Python floats, roadsim and sim.replay batches of arrays: one function, same floats."""
    x, y, yaw, kappa = np.random.default_rng(0).uniform(-1, 1, (4, 200)) * [[500], [500], [10], [0.05]]
    dist = np.full(200, 1.3)
    batch = arc_step(x, y, yaw, kappa, dist)
    one = np.array([arc_step(*map(float, row)) for row in zip(x, y, yaw, kappa, dist)]).T
    np.testing.assert_array_equal(one, np.array(batch))


def test_steering_lag_is_exact_first_order_and_alpha_formula():
    d = np.zeros(1)
    target = np.arctan(2.78 * 0.01)
    for n in range(1, 6):
        d = steer_step(d, np.array([0.01]), 0.05, 2.78, 0.75, 0.2)
        assert d[0] == pytest.approx(target * (1 - np.exp(-n * 0.05 / 0.2)), rel=1e-12)
    assert steer_step(np.zeros(1), np.array([10.0]), 0.1, 2.78, 0.75, 0.0)[0] == 0.75   # clipped, no lag
    assert steering_angle(np.array([0.01]), 2.78, 14.7)[0] == pytest.approx(14.7 * np.arctan(0.0278))


def test_crash_rule_thresholds():
    lat = np.array([1.99, 2.01, 0.0, 0.0, -2.01])
    he = np.array([0.0, 0.0, np.pi / 10 - 1e-6, np.pi / 10 + 1e-6, 0.0])
    np.testing.assert_array_equal(crashed(lat, he, 4.0, np.pi / 10), [False, True, False, True, True])


# ------------------------------------------------------------------------------------ expert and fleet
def test_expert_error_dynamics_are_the_designed_damped_oscillator(rc):
    """No lag, no noise, straight road: e_d'' + 2 zeta omega e_d' + omega^2 e_d = 0 from e_d(0) = 0.4 m."""
    c = with_(rc, **{"dt": 0.005, "car.steer_tau_s": 0.0, "car.speed_spread": 0.0, "expert.noise_kappa": 0.0,
                     "expert.wander_m": 0.0, "expert.preview_s": 0.0, "road.p_straight": 1.0, "road.lead_in_m": 300.0})
    road = make_roads(c, "train", 1, 0)[0]
    assert np.abs(road.kappa).max() == 0
    f = Fleet([road], Camera.from_cfg(c.camera), c, "summer", 0)
    f.reset(lateral=0.4)
    w, z = float(c.expert.omega), float(c.expert.zeta)
    wd = w * np.sqrt(1 - z * z)
    t, got = [], []
    for _ in range(1200):
        f.step(f.expert())
        st = f.state()
        t.append(st["t"][0])
        got.append(st["lateral_offset"][0])
    t = np.array(t)
    want = 0.4 * np.exp(-z * w * t) * (np.cos(wd * t) + z * w / wd * np.sin(wd * t))
    np.testing.assert_allclose(got, want, atol=0.006)   # small-angle and O(dt) discretisation effects


def test_expert_drives_every_test_road_and_constant_steering_crashes(rc):
    c = with_(rc, **{"road.length_m": 700.0})
    roads = make_roads(c, "test", 30, 0)
    f = Fleet(roads, Camera.from_cfg(c.camera), c, "winter", 0)
    f.reset(lateral=np.linspace(-0.5, 0.5, 30), yaw=np.linspace(-0.05, 0.05, 30))
    worst = 0.0
    while not f.state()["at_end"].any():
        f.step(f.expert())
        worst = max(worst, np.abs(f.state()["lateral_offset"]).max())
    st = f.state()
    assert not st["crashed"].any() and st["distance"].min() > 500
    assert worst < 0.8
    for k in (0.0, 0.01, -0.01):
        f.reset()
        for _ in range(400):
            f.step(np.full(30, k))
        assert f.state()["crashed"].all(), k


def test_crashed_cars_freeze(rc):
    roads = make_roads(rc, "test", 2, 0)
    f = Fleet(roads, Camera.from_cfg(rc.camera), rc, "summer", 0)
    for _ in range(60):
        f.step(np.array([0.05, f.expert()[1]]))
    st = f.state()
    assert st["crashed"][0] and not st["crashed"][1]
    f.step(np.array([0.05, 0.0]))
    st2 = f.state()
    assert st2["x"][0] == st["x"][0] and st2["t"][0] == st["t"][0] and st2["t"][1] > st["t"][1]


def test_same_seed_same_world_and_noise_streams_per_episode(rc):
    roads = make_roads(rc, "test", 5, 0)
    cam = Camera.from_cfg(rc.camera)
    runs = []
    for seed in (0, 0, 1):
        f = Fleet(roads, cam, rc, "summer", seed)
        for _ in range(20):
            f.step(f.expert())
        runs.append((f.observe(), f.state()))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert all(np.array_equal(runs[0][1][k], runs[1][1][k]) for k in runs[0][1])
    assert not np.array_equal(runs[0][1]["x"], runs[2][1]["x"])
    # episode 3's stream does not depend on the batch it is in
    alone = Fleet([roads[3]], cam, rc, "summer", 0, episodes=[3])
    full = Fleet(roads, cam, rc, "summer", 0)
    for _ in range(15):
        alone.step(alone.expert())
        full.step(full.expert())
    assert alone.state()["x"][0] == full.state()["x"][3]


def test_ou_noise_is_stationary_with_unit_variance():
    ou = OUNoise(0, np.arange(400), 2, dt=0.1, tau=0.5)
    vals = []
    for _ in range(300):
        ou.advance()
        vals.append(ou.value.copy())
    v = np.stack(vals)                                     # (300, 400, 2)
    assert v.std() == pytest.approx(1.0, abs=0.03)
    lag1 = np.mean(v[1:] * v[:-1])
    assert lag1 == pytest.approx(np.exp(-0.1 / 0.5), abs=0.03)
