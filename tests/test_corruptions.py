"""Camera corruptions of the stress test (synbench.perception.corruptions) against their closed forms:
level 0 is the identity, each family does what its formula says, harm grows along every ladder, a row's
result depends only on its own episode, and the per-episode dirt is drawn once and nested over levels."""
import math

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from synbench.config import compose
from synbench.errors import UserError
from synbench.perception.corruptions import (DIRT_COLOUR, FAMILIES, READ_NOISE_DN, REFERENCE_WIDTH, disk_area,
                                             disk_kernel, dirt_alpha, exposure_generator, line_kernel,
                                             make_corruption)
from synbench.perception.head import standardize
from synbench.roadsim import Camera, make_roads, render_views

NAMES = list(FAMILIES)
E = 4


def textured(b=E, h=48, w=128, seed=0, channels_last=True) -> torch.Tensor:
    """A deterministic textured batch in [0, 1]: smooth blobs, fine grain and hard vertical edges."""
    g = torch.Generator().manual_seed(seed)
    smooth = F.interpolate(torch.rand(b, 3, h // 8, w // 8, generator=g), size=(h, w), mode="bilinear",
                           align_corners=False)
    grain = torch.rand(b, 3, h, w, generator=g)
    edges = ((torch.arange(w) // 9) % 2).float().view(1, 1, 1, w)
    x = (0.45 * smooth + 0.25 * grain + 0.3 * edges).clamp(0, 1)
    x = torch.round(x * 255) / 255                                   # 8-bit frames, as the camera gives
    return x.contiguous(memory_format=torch.channels_last) if channels_last else x.contiguous()


@pytest.fixture(scope="module")
def tex():
    return textured()


# ------------------------------------------------------------------------------------------ every family
def test_registry():
    assert NAMES == ["defocus_blur", "motion_blur", "contrast", "darken", "overexpose", "dirt", "jpeg"]
    for name, fam in FAMILIES.items():
        assert fam.name == name and fam.unit and fam.doc and "\n" not in fam.doc
        assert len(fam.ladder) >= 5 and all(0 < a < b for a, b in zip(fam.ladder, fam.ladder[1:]))
        assert fam.random == (name in ("darken", "overexpose", "dirt"))


@pytest.mark.parametrize("name", NAMES)
def test_level_zero_is_the_identity(name, tex):
    f = make_corruption(name, 0, seed=3, episodes=E)
    y = f(tex)
    assert y is tex or torch.equal(y, tex)
    x = torch.rand(E, 3, 30, 70)
    assert torch.equal(make_corruption(name, 0.0, 1, E)(x), x)


@pytest.mark.parametrize("name", NAMES)
def test_shape_dtype_range_and_memory_format(name, tex):
    plain = tex.contiguous()
    for level in FAMILIES[name].ladder:
        f = make_corruption(name, level, seed=0, episodes=E)
        y = f(tex)
        assert y.shape == tex.shape and y.dtype == torch.float32
        assert torch.isfinite(y).all() and y.min() >= 0 and y.max() <= 1
        assert not torch.equal(y, tex)
        again = make_corruption(name, level, seed=0, episodes=E)(plain)   # a fresh build: the same draws
        torch.testing.assert_close(again, y, atol=1e-6, rtol=0)           # channels-last or not: the same values
    with pytest.raises(ValueError, match="one row per episode"):
        make_corruption(name, FAMILIES[name].ladder[0], 0, E)(tex[:2])


@pytest.mark.parametrize("name", NAMES)
def test_deterministic_and_a_row_depends_only_on_its_episode(name, tex):
    level = FAMILIES[name].ladder[2]
    y = make_corruption(name, level, seed=5, episodes=E)(tex)
    assert torch.equal(make_corruption(name, level, seed=5, episodes=E)(tex), y)   # a fresh build, the same bits
    for b in range(E):
        # episode b on its own (first b+1 rows of a smaller batch; other rows replaced): the same row
        other = torch.rand(b + 1, 3, *tex.shape[-2:])
        other[b] = tex[b]
        yb = make_corruption(name, level, seed=5, episodes=b + 1)(other)[b]
        torch.testing.assert_close(yb, y[b], atol=1e-6, rtol=0)
        if FAMILIES[name].random:
            assert torch.equal(yb, y[b])


def test_a_different_seed_changes_the_dirt(tex):
    a = make_corruption("dirt", 0.2, seed=0, episodes=E)(tex)
    b = make_corruption("dirt", 0.2, seed=1, episodes=E)(tex)
    assert all(not torch.equal(a[i], b[i]) for i in range(E))
    assert not torch.equal(a[0], a[1])                             # episodes differ from each other too


@pytest.mark.parametrize("name", NAMES)
def test_harm_grows_along_the_ladder(name, tex):
    """Along every ladder the frame moves further from the clean one; a blur's change saturates once its
    kernel spans the frame, so for the blurs the harm is the detail lost: the mean |horizontal gradient|
    falls at every step."""
    ys = [make_corruption(name, lv, seed=2, episodes=E)(tex) for lv in (0.0,) + FAMILIES[name].ladder]
    if name.endswith("_blur"):
        detail = [float((y[..., 1:] - y[..., :-1]).abs().mean()) for y in ys]
        assert all(b < a for a, b in zip(detail, detail[1:])), detail
        return
    mad = [float((y - tex).abs().mean()) for y in ys]
    assert mad[0] == 0 and all(b >= a for a, b in zip(mad, mad[1:])), mad


# ------------------------------------------------------------------------------------------ errors
def test_unknown_family_and_bad_levels_are_user_errors():
    with pytest.raises(UserError, match="unknown corruption 'fog'; valid: defocus_blur, motion_blur, contrast, "
                                        "darken, overexpose, dirt, jpeg"):
        make_corruption("fog", 1.0, 0, E)
    for bad in (-0.1, float("nan"), float("inf"), "much"):
        with pytest.raises(UserError, match="level"):
            make_corruption("contrast", bad, 0, E)
    for name, bad in (("contrast", 1.5), ("dirt", 1.01), ("jpeg", 100)):
        with pytest.raises(UserError, match="must be <="):
            make_corruption(name, bad, 0, E)


# ------------------------------------------------------------------------------------------ blurs
def impulse(h, w, value=1.0):
    x = torch.zeros(1, 3, h, w)
    x[..., h // 2, w // 2] = value
    return x


@pytest.mark.parametrize("name", ["defocus_blur", "motion_blur"])
def test_blur_keeps_a_constant_frame_constant(name):
    for h, w in ((48, 128), (78, 200)):
        x = torch.full((2, 3, h, w), 0.37)
        x[1] = 0.81
        for level in FAMILIES[name].ladder:
            y = make_corruption(name, level, 0, 2)(x)
            # float32 sums of up to ~200 weights: rounding within 200 * 2**-24 * 0.81 < 1e-5
            assert (y - x).abs().max() <= 1e-5, (name, level)


def test_disk_kernel_is_the_anti_aliased_disk():
    for r in (0.8, 1.71, 2.5, 4.57, 10.0):
        a = disk_area(r)
        assert abs(a.sum() - math.pi * r * r) < 2e-3 * math.pi * r * r        # cell areas add up to pi r^2
        assert a.max() <= 1 + 1e-12 and a[a.shape[0] // 2, a.shape[1] // 2] == 1.0
        R = a.shape[0] // 2
        dy, dx = np.mgrid[-R:R + 1, -R:R + 1]
        near = np.maximum(np.abs(dx) - 0.5, 0) ** 2 + np.maximum(np.abs(dy) - 0.5, 0) ** 2
        far = (np.abs(dx) + 0.5) ** 2 + (np.abs(dy) + 0.5) ** 2
        assert np.all(a[near >= r * r] == 0) and np.allclose(a[far <= r * r], 1)   # cells out / in
        k = disk_kernel(r)
        assert abs(k.sum() - 1) < 1e-12
        np.testing.assert_array_equal(k, k[::-1]), np.testing.assert_array_equal(k, k.T)
    assert disk_kernel(0.3).shape == (1, 1)


def test_defocus_spreads_an_impulse_over_the_disk():
    h, w = REFERENCE_WIDTH, REFERENCE_WIDTH              # at 224 px width the level is the radius in px
    for level in (3.0, 6.5) + tuple(v for v in FAMILIES["defocus_blur"].ladder if 2 * v + 3 < w):  # disks that fit
        y = make_corruption("defocus_blur", level, 0, 1)(impulse(h, w))[0, 0].double().numpy()
        k = disk_kernel(level)
        R = k.shape[0] // 2
        ref = np.zeros((h, w))
        ref[h // 2 - R:h // 2 + R + 1, w // 2 - R:w // 2 + R + 1] = k
        np.testing.assert_allclose(y, ref, atol=1e-7)
        assert abs(y.sum() - 1) < 1e-5
        area = y.sum() / y.max()                        # spread over pi r^2 pixels of full weight
        assert abs(area - math.pi * level ** 2) <= 2e-3 * math.pi * level ** 2, (level, area)
        iy, ix = np.nonzero(y > 1e-7)                   # and only over the cells the circle touches
        assert np.all(np.hypot(iy - h // 2, ix - w // 2) < level + math.sqrt(0.5))
        c = y[h // 2 - R - 1:h // 2 + R + 2, w // 2 - R - 1:w // 2 + R + 2]   # centred window: symmetric
        np.testing.assert_allclose(c, c[::-1], atol=1e-7), np.testing.assert_allclose(c, c[:, ::-1], atol=1e-7)
        np.testing.assert_allclose(c, c.T, atol=1e-7)


def test_defocus_radius_scales_with_the_width():
    y = make_corruption("defocus_blur", 8.0, 0, 1)(impulse(48, 128))[0, 0].double().numpy()
    k = disk_kernel(8.0 * 128 / REFERENCE_WIDTH)
    R = k.shape[0] // 2
    np.testing.assert_allclose(y[24 - R:24 + R + 1, 64 - R:64 + R + 1], k, atol=1e-7)


def test_line_kernel_closed_form():
    for L in (1.5, 3.43, 6.0, 9.14, 19.43):
        k = line_kernel(L)
        R = len(k) // 2
        assert R == math.ceil(L / 2 - 0.5) and abs(k.sum() - 1) < 1e-12
        np.testing.assert_allclose(k[1:-1], 1 / L)                           # full taps
        np.testing.assert_allclose(k[[0, -1]], (L / 2 - (R - 0.5)) / L)     # anti-aliased ends
        assert abs(k.sum() / k.max() - L) < 1e-9                              # the line is L px long
    assert line_kernel(0.7).tolist() == [1.0]


def test_motion_blur_draws_an_impulse_as_a_horizontal_line():
    h, w = 40, REFERENCE_WIDTH
    for level in (6.0, 34.0) + tuple(v for v in FAMILIES["motion_blur"].ladder if v + 3 < w):   # lines that fit
        y = make_corruption("motion_blur", level, 0, 1)(impulse(h, w, 0.8))[0].double().numpy()
        row = y[:, h // 2]
        off = np.delete(y, h // 2, axis=1)
        assert np.all(off == 0)                                              # nothing off the row
        assert abs(row.sum(axis=1) - 0.8).max() < 1e-6                        # the impulse's value, spread
        k = line_kernel(level)
        R = len(k) // 2
        np.testing.assert_allclose(row[0, w // 2 - R:w // 2 + R + 1], 0.8 * k, atol=1e-7)
        assert np.count_nonzero(row[0]) == 2 * R + 1
        assert abs(row[0].sum() / row[0].max() - level) < 1e-4              # length L px at 224 px width


# ------------------------------------------------------------------------------------------ photometric
def test_contrast_keeps_the_mean_and_scales_the_std_then_stores_8_bits():
    x = 0.25 + 0.5 * textured(3, seed=1)                 # in [0.25, 0.75]: nothing clips
    x[1] = x[1] * 0.6                                    # rows with their own means
    xd = x.double()
    for level in FAMILIES["contrast"].ladder:
        y = make_corruption("contrast", level, 0, 3)(x).double()
        m = xd.mean(dim=(1, 2, 3), keepdim=True)
        exact = (xd - m) * (1 - level) + m                # the closed form before 8-bit storage
        assert torch.all((y * 255 - (y * 255).round()).abs() < 1e-3)            # stored in 8 bits
        assert torch.all((y - exact).abs() <= 0.5 / 255 + 1e-6)                 # rounded to the nearest level
        for b in range(3):
            assert abs(y[b].mean() - xd[b].mean()) < 0.5 / 255
            if level <= 0.9:                             # quantisation noise small against the kept spread
                assert abs(y[b].std() / xd[b].std() - (1 - level)) < 0.02
    flat = make_corruption("contrast", 1.0, 0, 3)(x)
    assert torch.allclose(flat, (x.mean(dim=(1, 2, 3), keepdim=True) * 255).round().div(255).expand_as(x), atol=1e-6)


def exposure_closed_form(x, stops, seed, calls=1):
    """The exposure families' formula with the noise drawn from their streams (float64): the last of ``calls`` frames."""
    gens = [exposure_generator(seed, e) for e in range(x.shape[0])]
    for _ in range(calls):
        n = torch.stack([torch.randn(x.shape[1:], generator=g) for g in gens]).double()
    return torch.round((x.double() * 2.0 ** stops + READ_NOISE_DN / 255 * n).clamp(0, 1) * 255) / 255


@pytest.mark.parametrize("name, sign", [("darken", -1), ("overexpose", 1)])
def test_exposure_is_gain_plus_read_noise_in_8_bits(name, sign, tex):
    x = tex.clone()
    x[:, :, :5] = 1.0                                                        # already white rows
    for ev in FAMILIES[name].ladder:
        f = make_corruption(name, ev, 3, E)
        for calls in (1, 2, 3):                                              # a fresh noise frame at every call
            y = f(x).double()
            diff = (y - exposure_closed_form(x, sign * ev, 3, calls)).abs()
            assert diff.max() <= 1 / 255 + 1e-7 and (diff > 1e-7).float().mean() < 1e-3   # float32 at a .5 step
            q = y * 255
            assert (q - q.round()).abs().max() < 1e-4                       # stored in 8 bits
    y = make_corruption("overexpose", 1.0, 3, E)(x)
    assert torch.all(y[:, :, :5] == 1.0)                                     # white stays white (by 255 sigmas)


def test_read_noise_is_one_step_of_eight_bits_and_shared_across_levels():
    x = torch.full((2, 3, 48, 128), 0.5)
    y = make_corruption("darken", 1.0, 0, 2)(x) * 255                         # 63.75 DN: never clipped
    assert abs(float(y.mean()) - 63.75) < 0.02
    assert abs(float(y.std()) / math.sqrt(READ_NOISE_DN ** 2 + 1 / 12) - 1) < 0.03   # noise and rounding
    # every level of a ladder draws the same noise (a closed loop's groups differ by the exposure alone)
    a, b = (make_corruption("darken", ev, 0, 2)(x) * 255 for ev in (1.0, 2.0))
    assert float(torch.corrcoef(torch.stack([a.flatten(), b.flatten()]))[0, 1]) > 0.85


def test_darkening_leaves_less_of_the_road_at_every_step():
    """What the head sees of a dark frame is its standardisation: its correlation with the clean frame's must
    fall at every half stop. Without the read noise it did not: at 8 EV only the lane markings keep one grey
    level above black, a cleaner picture than 7.5 EV's, and the closed loop crashed less at 8 than at 6.5 EV."""
    rc = compose(["experiment=smoke"]).roadsim
    roads = make_roads(rc, "test", 12, 0)
    rng = np.random.default_rng(0)
    p = np.array([r.pose(s, d) for r, s, d in zip(roads, rng.uniform(5, 380, 12), rng.uniform(-1, 1, 12))])
    for season in ("summer", "winter"):
        x = render_views(roads, Camera(48, 128), p[:, 0], p[:, 1], p[:, 2], season, rc)
        x = torch.from_numpy(x).permute(0, 3, 1, 2).float() / 255
        z = standardize(x)
        corr = [float((standardize(make_corruption("darken", ev, 0, 12)(x)) * z).mean())
                for ev in np.arange(4.0, 9.5, 0.5)]
        assert all(b < a for a, b in zip(corr, corr[1:])), (season, np.round(corr, 3))
        assert corr[-1] < 0.05                                               # 9 EV: next to nothing left


# ------------------------------------------------------------------------------------------ dirt
def test_dirt_covers_the_level_and_nests():
    for h, w in ((48, 128), (78, 200)):
        for episode in range(3):
            prev = np.zeros((h, w), np.float32)
            for level in sorted(set(FAMILIES["dirt"].ladder + (0.05, 0.7))):
                a = dirt_alpha(level, 11, episode, h, w)
                assert a.dtype == np.float32 and a.min() >= 0 and a.max() <= 1
                assert abs(a.mean() - level) <= 0.02 and abs(a.mean(dtype=np.float64) - level) < 1e-4
                assert np.all(a >= prev), (h, w, episode, level)           # a larger level adds dirt only
                assert (a == 1).mean() > 0.5 * level                        # opaque cores, soft edges
                prev = a
    assert np.all(dirt_alpha(1.0, 0, 0, 10, 20) == 1) and np.all(dirt_alpha(0.0, 0, 0, 10, 20) == 0)


def test_dirt_composite_and_its_state_is_reused():
    h, w = 48, 128
    f = make_corruption("dirt", 0.3, seed=4, episodes=E)
    x0 = torch.zeros(E, 3, h, w).contiguous(memory_format=torch.channels_last)
    y0 = f(x0)
    key = next(iter(f.op.state))
    a_first = f.op.state[key][0]
    x1 = textured(E, h, w, seed=9)
    y1 = f(x1)                                               # a later control step, other frames
    assert f.op.alpha(x1) is a_first and len(f.op.state) == 1
    a = torch.stack([torch.from_numpy(dirt_alpha(0.3, 4, e, h, w)) for e in range(E)])[:, None]
    assert torch.equal(a_first, a)
    colour = torch.tensor(DIRT_COLOUR).view(1, 3, 1, 1)
    torch.testing.assert_close(y0, colour * a.expand(-1, 3, -1, -1), atol=1e-7, rtol=0)
    torch.testing.assert_close(y1, x1 * (1 - a) + colour * a, atol=1e-6, rtol=0)
    full, clean = (a == 1).expand(-1, 3, -1, -1), (a == 0).expand(-1, 3, -1, -1)
    assert torch.equal(y1[full], colour.expand(E, 3, h, w)[full])   # covered pixels: the dirt colour
    assert torch.equal(y1[clean], x1[clean])                        # clean pixels: untouched
    ones = torch.ones(E, 3, h, w)                                   # the same alpha from another step
    torch.testing.assert_close(1 - (f(ones) - y0), a.expand(-1, 3, -1, -1), atol=1e-6, rtol=0)


# ------------------------------------------------------------------------------------------ jpeg
def psnr(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(10 * torch.log10(1 / ((a.double() - b.double()) ** 2).mean()))


def test_jpeg_is_a_cv2_round_trip_at_quality_100_minus_level(tex):
    for level in (75, 90):
        y = make_corruption("jpeg", level, 0, E)(tex)
        u8 = (tex * 255).round().to(torch.uint8).permute(0, 2, 3, 1).numpy()
        for b in range(E):
            ok, buf = cv2.imencode(".jpg", cv2.cvtColor(u8[b], cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 100 - level])
            ref = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
            assert ok and np.array_equal((y[b] * 255).round().to(torch.uint8).permute(1, 2, 0).numpy(), ref)


def test_jpeg_psnr_falls_along_the_ladder(tex):
    p = [psnr(make_corruption("jpeg", lv, 0, E)(tex), tex) for lv in FAMILIES["jpeg"].ladder]
    assert all(b < a for a, b in zip(p, p[1:])), p
