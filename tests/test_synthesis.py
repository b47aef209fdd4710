"""Ground-plane view synthesis against exact renders of the same offsets.

The reference is an independent ray caster (each pixel's ray intersected with the ground, then
shaded by a world-fixed pattern with lane lines) — not the homography algebra under test — and,
where the roadsim wing's ``render_views`` exists, roadsim's own exact renders.
"""
import numpy as np
import pytest

from synbench.data.synthesis import ground_homography, horizon_row, synthesize_view, view_margin

H, W = 66, 200
INTR = {"fx": 115.0, "fy": 115.0, "cx": W / 2, "cy": H / 2, "height_m": 1.4, "pitch_rad": 0.06}
LINES = (-1.75, 1.75, 5.25)       # lane-line centres, m, lateral (Y) in the recorded vehicle frame
LINE_W = 0.3                      # m


def ground_points(intr, lateral, yaw, h=H, w=W):
    """World (recorded-vehicle-frame) ground point (X, Y) per pixel for a camera at (0, lateral, yaw)."""
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)      # pixel centres (roadsim convention)
    a = (u - intr["cx"]) / intr["fx"]
    b = (v - intr["cy"]) / intr["fy"]
    th = intr["pitch_rad"]
    fwd, left, down = np.cos(th) - b * np.sin(th), -a, np.sin(th) + b * np.cos(th)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(down > 1e-9, intr["height_m"] / down, np.nan)
    x_loc, y_loc = t * fwd, t * left
    c, s = np.cos(yaw), np.sin(yaw)
    return c * x_loc - s * y_loc, lateral + s * x_loc + c * y_loc


def render(intr, lateral, yaw, ss=4):
    """Exact render (ray cast, ss x ss supersampled so thin far lines are not aliased): grey road,
    white lane lines, a dark transverse stripe every 5 m, flat sky."""
    big = {**intr, "fx": intr["fx"] * ss, "fy": intr["fy"] * ss, "cx": intr["cx"] * ss, "cy": intr["cy"] * ss}
    X, Y = ground_points(big, lateral, yaw, H * ss, W * ss)
    val = np.full(X.shape, 200.0)                       # sky
    ground = np.isfinite(X) & (X < 80)
    g = np.full(X.shape, 90.0)
    for c in LINES:
        g[np.abs(Y - c) < LINE_W / 2] = 240.0
    g[(np.mod(X, 5.0) < 0.5) & (np.abs(Y) < 6)] = 30.0
    val[ground] = g[ground]
    img = val.reshape(H, ss, W, ss).mean(axis=(1, 3))
    return np.repeat(np.rint(img)[..., None], 3, axis=2).astype(np.uint8)


def source_inside(lateral, yaw, intr=INTR, h=H, w=W):
    """(h, w) bool: target pixels whose ground point is inside the recorded frame (not border fill)."""
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    src = np.linalg.inv(ground_homography(intr, lateral, yaw)) @ np.stack([u.ravel(), v.ravel(), np.ones(h * w)])
    x, y = src[0] / src[2], src[1] / src[2]
    return ((x >= 0.5) & (x <= w - 0.5) & (y >= 0.5) & (y <= h - 0.5)).reshape(h, w)


def line_centres(exact, other, row, inside=None, bright=165, base=90):
    """Sub-pixel centres (brightness centroids above ``base``) of each bright run (lane line) of
    ``exact`` along ``row``, paired with the centroid of ``other`` in the same window.

    Runs near the frame border are skipped: their true centre is not in the picture.
    """
    w = exact.shape[1]
    on_row = exact[row, :, 0] > bright
    pairs, start = [], None
    for j in range(w + 1):
        on = j < w and on_row[j]
        if on and start is None:
            start = j
        if not on and start is not None:
            lo, hi = start - 3, j + 3
            if lo > 0 and hi < w and (inside is None or inside[row, lo:hi].all()):
                cols = np.arange(lo, hi)
                wa = np.clip(exact[row, lo:hi, 0].astype(float) - base, 0, None)
                wb = np.clip(other[row, lo:hi, 0].astype(float) - base, 0, None)
                if wb.sum() > 0:
                    pairs.append(((cols * wa).sum() / wa.sum(), (cols * wb).sum() / wb.sum()))
            start = None
    return np.array(pairs).reshape(-1, 2)


@pytest.mark.parametrize("lateral, yaw", [(0.5, 0.0), (-0.8, 0.0), (0.0, 0.05), (0.6, -0.08), (-1.0, 0.1)])
def test_lane_lines_within_one_pixel_of_exact_render(lateral, yaw):
    src = render(INTR, 0.0, 0.0)
    exact = render(INTR, lateral, yaw)
    synth = synthesize_view(src[None], INTR, np.array([lateral]), np.array([yaw]))[0]
    rows = range(int(horizon_row(INTR)) + 8, H)      # the road below the far field
    inside = source_inside(lateral, yaw)
    err = np.concatenate([np.abs(np.diff(line_centres(exact, synth, r, inside), axis=1)).ravel() for r in rows])
    assert len(err) > 20
    # resampling the recorded frame blurs where a line crosses a stripe: a few rows reach ~1.3 px
    assert np.median(err) <= 0.35 and np.quantile(err, 0.95) <= 1.0 and err.max() <= 1.5, np.sort(err)[-5:]
    # road pixels as a whole: the two images agree almost everywhere below the horizon
    below = slice(int(horizon_row(INTR)) + 8, H)
    diff = np.abs(exact[below].astype(int) - synth[below].astype(int))[..., 0]
    assert np.mean(diff[inside[below]] > 60) < 0.03


def test_zero_offset_is_identity_and_homography_is_identity():
    src = render(INTR, 0.0, 0.0)
    assert np.array_equal(synthesize_view(src[None], INTR, np.zeros(1), np.zeros(1))[0], src)
    np.testing.assert_allclose(ground_homography(INTR, 0.0, 0.0), np.eye(3), atol=1e-12)


def test_homography_maps_a_ground_point_exactly():
    """A ground point's pixel in the source camera maps to its pixel in the offset camera."""
    lateral, yaw = 0.7, 0.04
    Xs, Ys = ground_points(INTR, 0.0, 0.0)
    Xt, Yt = ground_points(INTR, lateral, yaw)
    Hm = ground_homography(INTR, lateral, yaw)
    r, c = 50, 120
    p = Hm @ np.array([c + 0.5, r + 0.5, 1.0])
    p = p[:2] / p[2] - 0.5
    # the target pixel p sees the same world point (nearest-pixel check)
    rr, cc = int(round(p[1])), int(round(p[0]))
    assert abs(Xt[rr, cc] - Xs[r, c]) < 0.5 and abs(Yt[rr, cc] - Ys[r, c]) < 0.05


def test_batch_shapes_and_bad_input():
    src = np.stack([render(INTR, 0.0, 0.0)] * 3)
    out = synthesize_view(src, INTR, np.array([0.0, 0.3, -0.3]), np.array([0.0, 0.0, 0.02]))
    assert out.shape == src.shape and out.dtype == np.uint8
    with pytest.raises(ValueError):
        synthesize_view(src.astype(np.float32), INTR, np.zeros(3), np.zeros(3))


@pytest.mark.parametrize("lateral, yaw", [(0.5, 0.03), (-0.8, -0.05), (0.0, 0.08), (1.0, 0.0)])
def test_against_roadsim_render_views(lateral, yaw):
    """roadsim's exact renders of the offset pose vs the synthesised view: lane lines within ~1 px."""
    from tests.fixtures_recordings import roadsim_views_pair
    exact, synth = roadsim_views_pair(lateral=lateral, yaw=yaw, size=(66, 200))
    exact, synth = exact[0], synth[0]
    h, w = exact.shape[:2]
    from synbench.config import compose
    from synbench.roadsim import Camera
    intr = Camera.from_cfg(compose(["roadsim.camera.height=66", "roadsim.camera.width=200"]).roadsim.camera).intrinsics()
    inside = source_inside(lateral, yaw, intr, h, w)
    rows = range(int(horizon_row(intr)) + 6, h)
    err = np.concatenate([np.abs(np.diff(line_centres(exact, synth, r, inside, bright=160, base=110), axis=1)).ravel()
                          for r in rows])
    assert len(err) > 10
    assert np.median(err) <= 0.35 and np.quantile(err, 0.95) <= 1.0, np.sort(err)[-5:]
    # the road as a whole (asphalt, verge, lines) agrees where the recorded frame has the content
    below = slice(int(horizon_row(intr)) + 6, h)
    diff = np.abs(exact[below].astype(int) - synth[below].astype(int)).max(axis=-1)
    assert np.mean(diff[inside[below]] > 40) < 0.03


def project(intr, X, Y):
    """Pixel (u, v) of ground point (X forward, Y left) m in the camera at the origin (ground_points' inverse)."""
    th, h = intr["pitch_rad"], intr["height_m"]
    z = X * np.cos(th) + h * np.sin(th)                  # depth along the optical axis
    return intr["cx"] + intr["fx"] * (-Y / z), intr["cy"] + intr["fy"] * ((-X * np.sin(th) + h * np.cos(th)) / z)


def test_view_margin_covers_every_offset_view_and_no_more():
    """With the margin around the recorded frame, every ground pixel of a view within the cover lands inside
    the wider recorded camera (ray cast, independent of the homography algebra); one pixel less does not."""
    lat, yaw = 1.2, 0.1
    mv, mh = view_margin(INTR, H, W, lat, yaw)
    # a lateral offset alone moves the bottom row fx * lat / depth px, depth = h / (y cos p + sin p)
    y = (H - 0.5 - INTR["cy"]) / INTR["fy"]
    depth = INTR["height_m"] / (y * np.cos(INTR["pitch_rad"]) + np.sin(INTR["pitch_rad"]))
    assert view_margin(INTR, H, W, lat, 0.0)[1] == int(np.ceil(INTR["fx"] * lat / depth - 0.5))
    worst = 0.0
    below = np.arange(H) + 0.5 > horizon_row(INTR) + 1.0
    for a in (-lat, lat):
        for b in (-yaw, yaw):
            X, Y = ground_points(INTR, a, b)
            u, v = project(INTR, X[below], Y[below])
            worst = max(worst, -u.min(), u.max() - W, v.max() - H)
            assert (u >= -mh).all() and (u <= W + mh).all() and (v <= H + mv).all()
    assert mh - 1 < worst <= mh
