"""Photometric augmentation against hand-computed pixels and Python's colorsys (reference HSV)."""
import colorsys

import numpy as np
import pytest
from numba import njit
from omegaconf import OmegaConf

from synbench.data.augment import (Factors, adjust_brightness, adjust_contrast, adjust_saturation,
                                   augment_episode, sequence_starts)

PCFG = OmegaConf.create({"brightness": 0.4, "contrast": [0.6, 1.4], "saturation": [0.6, 1.4]})


def test_brightness_adds_and_clips():
    x = np.array([[[[0.1, 0.5, 0.9]]]])
    np.testing.assert_allclose(adjust_brightness(x, 0.2), [[[[0.3, 0.7, 1.0]]]])
    np.testing.assert_allclose(adjust_brightness(x, -0.3), [[[[0.0, 0.2, 0.6]]]])


def test_contrast_per_channel_mean_by_hand():
    # one 1x2 image: channel means R 0.3, G 0.5, B 0.6
    x = np.array([[[0.2, 0.4, 0.6], [0.4, 0.6, 0.6]]])
    out = adjust_contrast(x, 1.5)
    # (x - mean) * 1.5 + mean: R 0.3 -+ 0.15, G 0.5 -+ 0.15, B unchanged
    np.testing.assert_allclose(out, [[[0.15, 0.35, 0.6], [0.45, 0.65, 0.6]]])


def test_saturation_hand_pixel():
    # (0.8, 0.4, 0.2): V 0.8, S 0.75; factor 0.5 -> S' 0.375: x' = 0.8 - (0.8 - x) * 0.5
    x = np.array([[[0.8, 0.4, 0.2]]])
    np.testing.assert_allclose(adjust_saturation(x, 0.5), [[[0.8, 0.6, 0.5]]])
    # factor 2: S' = min(1.5, 1) = 1 -> ratio 4/3: (0.8, 0.2667, 0.0)
    np.testing.assert_allclose(adjust_saturation(x, 2.0), [[[0.8, 0.8 - 0.4 * 4 / 3, 0.0]]], atol=1e-12)


@pytest.mark.parametrize("factor", [0.0, 0.6, 1.0, 1.4, 3.0])
def test_saturation_matches_colorsys(factor):
    rng = np.random.default_rng(0)
    x = rng.random((1, 40, 1, 3))
    x[0, 0, 0] = [0.5, 0.5, 0.5]      # grey
    x[0, 1, 0] = [0.0, 0.0, 0.0]      # black
    ref = np.empty_like(x)
    for i in range(40):
        h, s, v = colorsys.rgb_to_hsv(*x[0, i, 0])
        ref[0, i, 0] = colorsys.hsv_to_rgb(h, min(max(s * factor, 0.0), 1.0), v)
    np.testing.assert_allclose(adjust_saturation(x, factor), ref, atol=1e-12)


def test_order_brightness_contrast_saturation():
    x = np.array([[[0.2, 0.4, 0.6], [0.4, 0.6, 0.6]]])
    f = Factors(brightness=0.1, contrast=1.5, saturation=0.5)
    np.testing.assert_allclose(f.apply(x), adjust_saturation(adjust_contrast(adjust_brightness(x, 0.1), 1.5), 0.5))


def test_same_factors_within_sequence_and_seeded():
    rng = np.random.default_rng(1)
    frame = rng.integers(0, 256, (1, 6, 8, 3), dtype=np.uint8)
    images = np.repeat(frame, 70, axis=0)           # identical frames: equal outputs iff equal factors
    out, factors = augment_episode(images, 32, PCFG, seed=3, episode=0)
    assert list(sequence_starts(70, 32)) == [0, 32, 64] and len(factors) == 3
    for a, b in [(0, 32), (32, 64), (64, 70)]:
        assert (out[a:b] == out[a]).all()
    assert not (out[0] == out[32]).all()
    # hand check of one pixel through the stored factors
    f = factors[1]
    ref = np.rint(f.apply(images[32:33].astype(np.float32) / 255.0) * 255).astype(np.uint8)
    assert np.array_equal(out[32:33], ref)
    for fac in factors:
        assert -0.4 <= fac.brightness <= 0.4 and 0.6 <= fac.contrast <= 1.4 and 0.6 <= fac.saturation <= 1.4
    out2, _ = augment_episode(images, 32, PCFG, seed=3, episode=0)
    out3, _ = augment_episode(images, 32, PCFG, seed=4, episode=0)
    assert np.array_equal(out, out2) and not np.array_equal(out, out3)


def test_training_batch_augmentation_equals_the_reference_ops():
    """photometric_batch (the training loop's fused kernel) = Factors.apply per sequence, the same
    factors for every frame of a sequence, drawn in order from the generator."""
    from omegaconf import OmegaConf

    from synbench.data.augment import draw_factors, photometric_batch

    p = OmegaConf.create({"brightness": 0.4, "contrast": [0.6, 1.4], "saturation": [0.6, 1.4]})
    x = np.random.default_rng(1).integers(0, 256, (4, 3, 9, 11, 3), dtype=np.uint8)
    x[0, 0, :2] = 0          # black and grey pixels: the S = 0 branches
    x[1, 1, :2] = 128
    got = photometric_batch(x, np.random.default_rng(5), p)
    rng = np.random.default_rng(5)
    for b in range(4):
        f = draw_factors(rng, p)
        np.testing.assert_allclose(got[b], f.apply(x[b].astype(np.float32) / 255.0), atol=2e-6)
    assert got.dtype == np.float32 and got.min() >= 0 and got.max() <= 1


@njit(cache=False)
def _scalar_photometric(src, fac, out):
    """The per-pixel scalar loop the training kernel replaced (its float32 / float64 steps are the reference)."""
    n, h, w, _ = src.shape
    for i in range(n):
        b, c, f = fac[i, 0], fac[i, 1], fac[i, 2]
        sums = np.zeros(3, np.float64)
        for y in range(h):
            for x in range(w):
                for k in range(3):
                    v = min(max(np.float32(src[i, y, x, k]) / np.float32(255.0) + b, 0.0), 1.0)
                    out[i, y, x, k] = v
                    sums[k] += v
        mean = (sums / (h * w)).astype(np.float32)
        for y in range(h):
            for x in range(w):
                hi, lo = np.float32(0.0), np.float32(1.0)
                for k in range(3):
                    v = min(max((out[i, y, x, k] - mean[k]) * c + mean[k], 0.0), 1.0)
                    out[i, y, x, k] = v
                    hi, lo = max(hi, v), min(lo, v)
                sat = (hi - lo) / hi if hi > 0 else np.float32(0.0)
                ratio = min(max(sat * f, 0.0), 1.0) / sat if sat > 0 else np.float32(1.0)
                for k in range(3):
                    out[i, y, x, k] = min(max(hi - (hi - out[i, y, x, k]) * ratio, 0.0), 1.0)


def test_the_training_kernel_gives_the_scalar_loops_bits():
    """Same float32 bits as the scalar loop on random, black, grey and clipped images, at both frame sizes."""
    from synbench.data.augment import _photometric_kernel

    rng = np.random.default_rng(0)
    for h, w in ((48, 128), (78, 200)):
        src = rng.integers(0, 256, (40, h, w, 3), dtype=np.uint8)
        src[:4] = 128
        src[4:8] = 0
        src[8:12, ..., 1] = src[8:12, ..., 0]
        fac = np.stack([rng.uniform(-0.4, 0.4, 40), rng.uniform(0.6, 1.4, 40), rng.uniform(0.6, 1.4, 40)], 1)
        fac = fac.astype(np.float32)
        fac[12:16, 0], fac[16:20, 0] = 0.4, -0.4        # brightness at both ends: clipped values
        want, got = np.empty(src.shape, np.float32), np.empty(src.shape, np.float32)
        _scalar_photometric(src, fac, want)
        _photometric_kernel(src, fac, got)
        assert np.array_equal(want.view(np.uint32), got.view(np.uint32))
