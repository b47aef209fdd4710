"""Photometric augmentation with TensorFlow's semantics (docs/science.md §4), one set of factors per sequence.

On float images in [0, 1], shape (..., H, W, 3):
- brightness (tf.image.adjust_brightness): x + delta, delta ~ U[-0.4, 0.4];
- contrast (tf.image.adjust_contrast): (x - mean_c) * f + mean_c, mean_c the per-image,
  per-channel mean over H and W, f ~ U[0.6, 1.4];
- saturation (tf.image.adjust_saturation): RGB -> HSV, S <- clip(S * f, 0, 1), HSV -> RGB, f ~ U[0.6, 1.4].
Applied in that order; the result is clipped to [0, 1] after each step, because HSV is only
defined on [0, 1] (TF leaves the range to the caller).

Saturation without the HSV round trip: with V = max_c x_c and S = (V - min_c x_c) / V, every
channel is x_c = V (1 - S w_c) with w_c in [0, 1] fixed by the hue alone, so changing S to S'
gives x'_c = V - (V - x_c) S' / S exactly (grey pixels, S = 0, stay as they are).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit, prange


def adjust_brightness(x: np.ndarray, delta: float) -> np.ndarray:
    return np.clip(x + delta, 0.0, 1.0)


def adjust_contrast(x: np.ndarray, factor: float) -> np.ndarray:
    mean = x.mean(axis=(-3, -2), keepdims=True)          # per image, per channel
    return np.clip((x - mean) * factor + mean, 0.0, 1.0)


def adjust_saturation(x: np.ndarray, factor: float) -> np.ndarray:
    v = x.max(axis=-1, keepdims=True)
    m = x.min(axis=-1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(v > 0, (v - m) / v, 0.0)
        s_new = np.clip(s * factor, 0.0, 1.0)
        ratio = np.where(s > 0, s_new / s, 1.0)
    return np.clip(v - (v - x) * ratio, 0.0, 1.0)


@dataclass(frozen=True)
class Factors:
    """One draw of the three photometric factors."""
    brightness: float   # additive delta on [0, 1] pixels
    contrast: float     # contrast factor
    saturation: float   # saturation factor

    def apply(self, x: np.ndarray) -> np.ndarray:
        """float (..., H, W, 3) in [0, 1] -> same shape, brightness then contrast then saturation."""
        return adjust_saturation(adjust_contrast(adjust_brightness(x, self.brightness), self.contrast),
                                 self.saturation)


def draw_factors(rng: np.random.Generator, pcfg: Any) -> Factors:
    """Factors from the ranges in cfg.augment.photometric (brightness +-max_delta, [lo, hi] factors)."""
    b = float(pcfg.brightness)
    return Factors(brightness=float(rng.uniform(-b, b)),
                   contrast=float(rng.uniform(*[float(v) for v in pcfg.contrast])),
                   saturation=float(rng.uniform(*[float(v) for v in pcfg.saturation])))


def sequence_starts(n_frames: int, seq_len: int) -> np.ndarray:
    """First frame of each sequence: consecutive chunks of seq_len frames (the last may be shorter)."""
    return np.arange(0, n_frames, max(int(seq_len), 1))


def augment_episode(images: np.ndarray, seq_len: int, pcfg: Any, seed: int, episode: int) -> tuple[np.ndarray, list[Factors]]:
    """uint8 (T, H, W, 3) of one episode -> augmented uint8 (T, H, W, 3) and the factors per sequence.

    The generator is seeded from (seed, episode), so one episode's draws do not depend on the
    others; every frame of a sequence gets the same factors, as in the paper's training.
    """
    rng = np.random.default_rng([int(seed), int(episode), 7])
    out = np.empty_like(images)
    factors = []
    for start in sequence_starts(len(images), seq_len):
        f = draw_factors(rng, pcfg)
        chunk = images[start:start + seq_len].astype(np.float32) / 255.0
        out[start:start + seq_len] = np.rint(f.apply(chunk) * 255.0).astype(np.uint8)
        factors.append(f)
    return out, factors


@njit(parallel=True, cache=True)
def _photometric_kernel(src, fac, out):
    """src uint8 (N, H, W, 3), fac float32 (N, 3) (brightness, contrast, saturation per image),
    out float32 (N, H, W, 3): ``Factors.apply`` of src / 255 in two passes over each image.

    Pass 1 reads a 256-entry table of each image's brightened values and sums each channel in float64, in pixel
    order; pass 2 does contrast and saturation per pixel in straight-line code (selects, no branches) that LLVM
    vectorises. The float32 / float64 steps are those of the per-pixel scalar loop this replaced, bit for bit
    (tests/test_augment.py keeps that loop as the reference): 4x faster on one thread at 48 x 128.
    """
    n, h, w, _ = src.shape
    m = h * w
    for i in prange(n):
        b, c, f = fac[i, 0], fac[i, 1], fac[i, 2]
        lut = np.empty(256, np.float32)
        for u in range(256):
            lut[u] = min(max(np.float32(u) / np.float32(255.0) + b, 0.0), 1.0)
        s = src[i].reshape(m * 3)
        o = out[i].reshape(m * 3)
        s0 = s1 = s2 = 0.0
        for p in range(m):
            v0, v1, v2 = lut[s[3 * p]], lut[s[3 * p + 1]], lut[s[3 * p + 2]]
            o[3 * p], o[3 * p + 1], o[3 * p + 2] = v0, v1, v2
            s0 += np.float64(v0)
            s1 += np.float64(v1)
            s2 += np.float64(v2)
        m0, m1, m2 = np.float32(s0 / m), np.float32(s1 / m), np.float32(s2 / m)
        for p in range(m):
            a0 = np.float64(min(max((o[3 * p] - m0) * c + m0, 0.0), 1.0))          # contrast, float32
            a1 = np.float64(min(max((o[3 * p + 1] - m1) * c + m1, 0.0), 1.0))
            a2 = np.float64(min(max((o[3 * p + 2] - m2) * c + m2, 0.0), 1.0))
            hi = max(max(max(0.0, a0), a1), a2)                                     # saturation, float64
            lo = min(min(min(1.0, a0), a1), a2)
            sat = (hi - lo) / hi if hi > 0 else 0.0
            ratio = min(max(sat * f, 0.0), 1.0) / sat if sat > 0 else 1.0
            o[3 * p] = min(max(hi - (hi - a0) * ratio, 0.0), 1.0)
            o[3 * p + 1] = min(max(hi - (hi - a1) * ratio, 0.0), 1.0)
            o[3 * p + 2] = min(max(hi - (hi - a2) * ratio, 0.0), 1.0)


def photometric_batch(frames: np.ndarray, rng: np.random.Generator, pcfg: Any) -> np.ndarray:
    """uint8 frames (B, T, H, W, 3) -> float32 (B, T, H, W, 3) in [0, 1], with one draw of
    ``draw_factors`` per sequence (row b), the same for its T frames; equals ``Factors.apply``."""
    f = [draw_factors(rng, pcfg) for _ in range(frames.shape[0])]
    fac = np.repeat(np.array([[a.brightness, a.contrast, a.saturation] for a in f], np.float32), frames.shape[1], 0)
    flat = np.ascontiguousarray(frames).reshape(-1, *frames.shape[2:])
    out = np.empty(flat.shape, np.float32)
    _photometric_kernel(flat, fac, out)
    return out.reshape(frames.shape)
