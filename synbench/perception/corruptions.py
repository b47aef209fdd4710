"""Camera corruptions of the stress test ("ImageNet-C for a car camera"), applied in the closed loop.

``make_corruption(family, level, seed, episodes)`` returns ``f(x)``: x float32 (B = episodes, 3, H, W) in
[0, 1] (any memory format) -> a float32 tensor of the same shape in [0, 1]. Row b is episode b of the
closed loop: its result depends only on (seed, b, level, frame b), never on the batch or the other rows.
Level 0 returns x itself (bit for bit) for every family; harm grows with the level (the tests check
the mean absolute change along every ladder).

Every ladder goes to failure: its top severity crashed (nearly) every episode of the networks probed
(five trained instances, seed 0, of the default preset; docs/science.md §5.9 has the measurement). The
blurs, contrast and exposure ladders go far past ImageNet-C's five severities, which none of the networks
noticed (0 crashes at ImageNet-C's severity 5 of defocus, motion, contrast, darkening and JPEG).
And every ladder starts below where they begin to crash, with rungs close enough to place a 50 % crossing: in the
default study of 645be57 every network crashed 0 % of its winter episodes at 1 EV of over-exposure and 100 % at
1.5 (hence quarter stops from 1 to 2.5), and 50-70 % at the dirt ladder's old first rung, 0.2 (hence 0.05, 0.1).

=============  ======================================  ============================  =========================
family         level (unit)                            default ladder                closed form
=============  ======================================  ============================  =========================
defocus_blur   disk radius, px at 224 px width         30, 60, 100, 150, 224         x * disk(r = level W/224)
motion_blur    line length, px at 224 px width         60, 120, 180, 240, 320        x * line(L = level W/224)
contrast       1 - c (contrast kept: c)                0.98, 0.99, 0.993, 0.995, 0.998 q8((x - m) c + m)
darken         exposure cut, EV stops                  5.5, 6, 6.5, 7, 8             q8(clip(x 2^-EV + n, 0, 1))
overexpose     exposure push, EV stops                 1, 1.25 ... 2.5 (by 1/4), 3  q8(clip(x 2^EV + n, 0, 1))
dirt           covered fraction of the image           0.05, 0.1, 0.2, 0.35 ... 0.8  x (1 - a) + dirt a
jpeg           100 - JPEG quality                      85, 90, 93, 96, 99            decode(encode(x, q))
=============  ======================================  ============================  =========================

* defocus_blur: depthwise convolution with the anti-aliased disk of radius r = level * W / 224 px
  (ImageNet-C's radii at its 224-px width, scaled to this frame): the weight of pixel (dx, dy) is the
  area of its unit cell inside the circle (exact in y, 64 midpoint samples in x), normalised to sum 1;
  replicate padding, so a constant frame stays constant. Computed by FFT (its cost does not grow with r).
* motion_blur: the camera yawing during the exposure: a centred horizontal box of length
  L = level * W / 224 px; the weight of tap dx is the length of [dx - 1/2, dx + 1/2] inside
  [-L/2, L/2], over L (anti-aliased ends); replicate padding.
* contrast: m is the mean of the row's image over its channels and pixels (ImageNet-C's c = 0.4, 0.3,
  0.2, 0.1, 0.05 are levels 0.6 ... 0.95), stored in 8 bits as the camera would (q8, below): the head
  standardises each frame, so without the 8-bit step a contrast cut would be invisible to it; level <= 1
  (1: a flat image of the mean).
* darken / overexpose: exposure times 2^(-EV) / 2^EV plus the sensor's read noise n ~ N(0, (1/255)^2) (one
  8-bit step, READ_NOISE_DN; per pixel and channel, a fresh frame at every control step from the episode's own
  stream, the same draws at every level), clipped to [0, 1] and stored in 8 bits as the camera would,
  q8(v) = round(255 v) / 255. Without the noise the darkening ladder was not monotone: at 8 EV only the lane
  markings keep one grey level above black, a cleaner picture after the head's standardisation than 7.5 EV's
  (summer: every episode crashed at 6.5 EV, few at 7 and 7.5); the noise floor makes each stop leave less of the
  road (the test measures the standardised frame's correlation with the clean one). Shot noise is left out: at
  the few steps of signal the darkened frames keep it stays below the read noise (about 0.3 step at 4 steps for
  40 photo-electrons a step). The summer road (~0.38) clips to white at log2(1 / 0.38) = 1.4 EV; at 1.5 EV 82 %
  of the channel values of a summer frame saturate, at 2.5 EV 97 % of its pixels are white; the ladder runs to
  3 EV, where the networks had all failed.
* dirt: opaque mud blobs on the lens, fixed per episode: soft-edged discs of colour (0.22, 0.20, 0.18),
  alpha a = max over blobs of clip(1/E + 1/2 - d / (E r), 0, 1) (E = 0.3: a linear edge ramp of width
  0.3 r centred on the radius r; d the distance to the blob's centre, px), radii log-uniform in
  [0.05, 0.25] x H, centres uniform over the frame. Coverage = mean of a over the pixels. Each episode
  draws one endless list of blobs (np.random.SeedSequence([seed, episode, 0xD1A7])); blobs are added in
  its order until the coverage reaches the level, the last one shrunk (radius and edge times s in
  (0, 1], s found by bisection) so that the coverage equals the level; so a larger level's blobs are a
  superset of a smaller level's (a nests pixel by pixel). Drawn on the first call, for its H and W, and
  reused on every later call (every control step). level <= 1 (1: all dirt).
* jpeg: each row as 8-bit RGB through cv2.imencode('.jpg', BGR, quality q = round(100 - level)) and
  cv2.imdecode (OpenCV's default 4:2:0 chroma subsampling); ImageNet-C's q = 25, 18, 15, 10, 7 are
  levels 75 ... 93; level <= 99.

The exposure families and dirt are random. All families run on the tensor's device (jpeg through the CPU). ImageNet-C's
pixelate is left out: on these small frames its harm is not monotone in the factor (an exact 2x2
block average, factor 0.5, changes a summer frame less than factor 0.6 does; integer blocks of 4 and 5
px tie), so a ladder of it would not read as increasing severity.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F

from synbench.errors import UserError

REFERENCE_WIDTH = 224            # ImageNet-C's image width: the blur levels are px at this width
DIRT_COLOUR = (0.22, 0.20, 0.18)
DIRT_RADII = (0.05, 0.25)        # blob radius range, fraction of the image height (log-uniform)
DIRT_EDGE = 0.3                  # width of the blob's edge ramp, fraction of its radius
DIRT_SEED = 0xD1A7               # the per-family constant of the dirt streams
READ_NOISE_DN = 1.0              # the sensor's read noise in the exposure families, std in 8-bit steps (1/255)
EXPOSURE_SEED = 0xE1F0           # the per-family constant of the read-noise streams
_DIRT_CHUNK = 64                 # blobs drawn per block of the episode's list
_DIRT_MAX_BLOBS = 1 << 16        # past this many blobs (coverage next to 1) the frame is all dirt


@dataclass(frozen=True)
class Family:
    name: str
    unit: str                      # what a level means, e.g. "disk radius, px at 224 px width"
    ladder: tuple[float, ...]      # the five default severities, increasing harm
    random: bool                   # whether it draws per-episode randomness
    doc: str                       # one line: what it models and the closed form


FAMILIES: dict[str, Family] = {f.name: f for f in (
    Family("defocus_blur", "disk radius, px at 224 px width (scaled by W/224)", (30.0, 60.0, 100.0, 150.0, 224.0), False,
           "out-of-focus lens: x conv anti-aliased normalised disk of radius level*W/224 px, replicate padding"),
    Family("motion_blur", "line length, px at 224 px width (scaled by W/224)", (60.0, 120.0, 180.0, 240.0, 320.0), False,
           "camera yawing in the exposure: x conv centred horizontal box of length level*W/224 px, anti-aliased ends"),
    Family("contrast", "1 - c, c the contrast kept", (0.98, 0.99, 0.993, 0.995, 0.998), False,
           "flat light: round(255 * ((x - m) * (1 - level) + m)) / 255, m the image's mean over channels and pixels"),
    Family("darken", "EV stops of under-exposure", (5.5, 6.0, 6.5, 7.0, 8.0), True,
           "under-exposure: round(255 * clip(x * 2**-level + n / 255, 0, 1)) / 255, n ~ N(0, 1) read noise per frame"),
    Family("overexpose", "EV stops of over-exposure", (1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 3.0), True,
           "over-exposure: round(255 * clip(x * 2**level + n / 255, 0, 1)) / 255, n ~ N(0, 1) read noise per frame"),
    Family("dirt", "covered fraction of the image (mean of the dirt alpha)", (0.05, 0.1, 0.2, 0.35, 0.5, 0.65, 0.8),
           True,
           "mud on the lens: x * (1 - a) + (0.22, 0.20, 0.18) * a, a nested soft discs fixed per episode, mean(a) = level"),
    Family("jpeg", "100 - JPEG quality", (85.0, 90.0, 93.0, 96.0, 99.0), False,
           "compression: OpenCV JPEG encode/decode of the 8-bit frame at quality round(100 - level)"),
)}

#: largest valid level per family (inclusive); the families not listed have none
_MAX_LEVEL = {"contrast": 1.0, "dirt": 1.0, "jpeg": 99.0}


def get_family(name: str) -> Family:
    """The Family called ``name``; an unknown name is a UserError listing the valid ones."""
    try:
        return FAMILIES[name]
    except (KeyError, TypeError):
        raise UserError(f"stress: unknown corruption {name!r}; valid: {', '.join(FAMILIES)}") from None


def check_level(name: str, level) -> float:
    """``level`` as a float, or a UserError when it is not a finite number >= 0 (and within the family's bound)."""
    get_family(name)
    try:
        v = float(level)
    except (TypeError, ValueError):
        raise UserError(f"stress: corruption {name} level {level!r} is not a number") from None
    if isinstance(level, bool) or not math.isfinite(v) or v < 0:
        raise UserError(f"stress: corruption {name} level {level!r} must be a finite number >= 0")
    top = _MAX_LEVEL.get(name)
    if top is not None and v > top:
        raise UserError(f"stress: corruption {name} level {level!r} must be <= {top:g} ({FAMILIES[name].unit})")
    return v


class Corruption:
    """``f(x)`` of :func:`make_corruption`; ``family``, ``level``, ``seed``, ``episodes`` say what it is."""

    def __init__(self, name: str, level: float, seed: int, episodes: int, op: Callable[[torch.Tensor], torch.Tensor]):
        self.family, self.level, self.seed, self.episodes, self.op = name, level, seed, episodes, op

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4 or x.shape[0] != self.episodes or x.shape[1] != 3:
            raise ValueError(f"corruption {self.family}: x is {tuple(x.shape)}, expected ({self.episodes}, 3, H, W) "
                             "(one row per episode)")
        if self.level == 0:
            return x
        return self.op(x)

    def __repr__(self) -> str:
        return f"Corruption({self.family!r}, level={self.level:g}, seed={self.seed}, episodes={self.episodes})"


def make_corruption(family: str, level: float, seed: int, episodes: int) -> Callable[[torch.Tensor], torch.Tensor]:
    """The corruption ``family`` at ``level`` for a closed loop of ``episodes`` rows seeded by ``seed``."""
    name = family
    v = check_level(name, level)      # an unknown family or a bad level: UserError
    seed, episodes = int(seed), int(episodes)
    if episodes < 1:
        raise ValueError(f"make_corruption: episodes must be >= 1, got {episodes}")
    op = _BUILDERS[name](v, seed, episodes)
    return Corruption(name, v, seed, episodes, op)


# ------------------------------------------------------------------------------------------ kernels
def disk_area(r: float, samples: int = 64) -> np.ndarray:
    """(2R+1, 2R+1) float64, R = ceil(r - 1/2): the area of each unit pixel cell (centred on integer
    offsets) inside the circle of radius r; exact in y, ``samples`` midpoints in x. Sums to ~ pi r^2."""
    r = float(r)
    R = max(0, math.ceil(r - 0.5))
    n = 2 * R + 1
    u = (np.arange(n * samples) + 0.5) / samples - R - 0.5        # x midpoints over all columns
    half = np.sqrt(np.maximum(r * r - u * u, 0.0))               # the chord's half height at each x
    lo = np.arange(n) - R - 0.5                                  # cell bottoms
    seg = np.clip(np.minimum(lo[:, None] + 1, half[None, :]) - np.maximum(lo[:, None], -half[None, :]), 0.0, 1.0)
    a = seg.reshape(n, n, samples).mean(axis=2)                  # (rows dy, columns dx)
    q = a[R:, R:]                                                # one quadrant, made exactly symmetric:
    q = 0.5 * (q + q.T)                                          # the disk's 8 symmetries hold bit for bit
    i = np.abs(np.arange(n) - R)
    return q[i[:, None], i[None, :]]


def disk_kernel(r: float) -> np.ndarray:
    """The normalised anti-aliased disk of radius r px (see :func:`disk_area`); [[1]] for r < 1/2."""
    a = disk_area(r)
    return a / a.sum() if a.sum() > 0 else np.ones((1, 1))


def line_kernel(length: float) -> np.ndarray:
    """(2R+1,) float64, R = ceil(L/2 - 1/2): tap dx's share of the centred box [-L/2, L/2]; [1] for L <= 1."""
    L = float(length)
    if L <= 1.0:
        return np.ones(1)
    half = L / 2
    R = math.ceil(half - 0.5)
    dx = np.arange(-R, R + 1, dtype=np.float64)
    w = np.clip(np.minimum(dx + 0.5, half) - np.maximum(dx - 0.5, -half), 0.0, 1.0)
    return w / w.sum()


def _smooth_size(n: int) -> int:
    """The smallest 2-3-5-smooth integer >= n (fast FFT lengths)."""
    while True:
        m = n
        for p in (2, 3, 5):
            while m % p == 0:
                m //= p
        if m == 1:
            return n
        n += 1


class _Defocus:
    def __init__(self, level: float):
        self.level = level
        self._cache: dict = {}

    def _plan(self, h: int, w: int, device, dtype):
        key = (h, w, str(device), dtype)
        hit = self._cache.get(key)
        if hit is None:
            k = disk_kernel(self.level * w / REFERENCE_WIDTH)
            R = (k.shape[0] - 1) // 2
            size = (_smooth_size(h + 2 * R), _smooth_size(w + 2 * R))
            # the kernel centred on the origin (wrapped), so output (i, j) of the padded frame is
            # sum k[dy, dx] P[i - dy, j - dx]; the disk is symmetric, so its spectrum is real
            pad = np.zeros(size)
            pad[:k.shape[0], :k.shape[1]] = k
            pad = np.roll(pad, (-R, -R), axis=(0, 1))
            spec = np.fft.rfft2(pad)
            assert np.abs(spec.imag).max() < 1e-9
            hit = self._cache[key] = (R, size, torch.as_tensor(spec.real, dtype=dtype, device=device))
        return hit

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        R, size, spec = self._plan(h, w, x.device, x.dtype)
        if R == 0:                            # radius < 1/2 px: the kernel is [[1]]
            return x.clone()
        p = F.pad(x.contiguous(), (R, R, R, R), mode="replicate")     # FFT round-off: ~1e-7 of the values
        y = torch.fft.irfft2(torch.fft.rfft2(p, s=size) * spec, s=size)[..., R:R + h, R:R + w]
        return y.clamp_(0.0, 1.0)


class _Motion:
    def __init__(self, level: float):
        self.level = level
        self._cache: dict = {}

    def _matrix(self, w: int, device, dtype) -> torch.Tensor:
        key = (w, str(device), dtype)
        hit = self._cache.get(key)
        if hit is None:
            k = line_kernel(self.level * w / REFERENCE_WIDTH)
            R = (len(k) - 1) // 2
            m = np.zeros((w, w))                      # out[j] = sum_j' x[j'] M[j', j]; replicate padding folded in
            cols = np.arange(w)
            for t, wt in enumerate(k):
                np.add.at(m, (np.clip(cols + t - R, 0, w - 1), cols), wt)
            hit = self._cache[key] = torch.as_tensor(m, dtype=dtype, device=device)
        return hit

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        w = x.shape[-1]
        y = x.contiguous().view(-1, w) @ self._matrix(w, x.device, x.dtype)
        return y.view(x.shape).clamp_(0.0, 1.0)


def _quantise(v: torch.Tensor) -> torch.Tensor:
    """8-bit storage: round(255 v) / 255 (v already in [0, 1])."""
    return v.mul(255.0).round_().div_(255.0)


# ------------------------------------------------------------------------------------------ dirt
def dirt_alpha(level: float, seed: int, episode: int, height: int, width: int) -> np.ndarray:
    """Episode ``episode``'s dirt alpha (height, width) float32 in [0, 1] at coverage ``level`` (its mean).

    See the module docstring: one list of blobs per (seed, episode), added in order until the mean alpha
    reaches ``level``, the last blob scaled by the smallest s on a 2^-40 grid that reaches it. Every
    operation is monotone in s and in the blobs added, so alpha(level') >= alpha(level) pixel by pixel for
    level' >= level."""
    h, w = int(height), int(width)
    if level <= 0:
        return np.zeros((h, w), np.float32)
    if level >= 1:
        return np.ones((h, w), np.float32)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(episode), DIRT_SEED]))
    target = float(level) * (h * w)
    cur = np.zeros((h, w))
    total = 0.0
    yc, xc = np.arange(h) + 0.5, np.arange(w) + 0.5
    c0 = 1.0 / DIRT_EDGE + 0.5
    lr0, lr1 = math.log(DIRT_RADII[0]), math.log(DIRT_RADII[1])
    for k in range(_DIRT_MAX_BLOBS):
        if k % _DIRT_CHUNK == 0:
            blobs = rng.random((_DIRT_CHUNK, 3))
        u, v, q = blobs[k % _DIRT_CHUNK]
        cx, cy, r = u * w, v * h, h * math.exp(lr0 + (lr1 - lr0) * q)
        reach = r * (1 + DIRT_EDGE / 2) + 1
        i0, i1 = max(0, int(cy - reach)), min(h, int(cy + reach) + 1)
        j0, j1 = max(0, int(cx - reach)), min(w, int(cx + reach) + 1)
        if i0 >= i1 or j0 >= j1:
            continue
        d = np.sqrt((yc[i0:i1, None] - cy) ** 2 + (xc[None, j0:j1] - cx) ** 2)
        box = cur[i0:i1, j0:j1]

        def alpha(s: float) -> np.ndarray:
            return np.clip(c0 - d / (s * (DIRT_EDGE * r)), 0.0, 1.0)

        def gain(a: np.ndarray) -> float:
            return float((np.maximum(box, a) - box).sum())

        full = alpha(1.0)
        if total + gain(full) < target:
            total += gain(full)
            np.maximum(box, full, out=box)
            continue
        lo, hi = 0.0, 1.0                      # total + gain(alpha(lo)) < target <= total + gain(alpha(hi))
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if total + gain(alpha(mid)) >= target:
                hi = mid
            else:
                lo = mid
        np.maximum(box, alpha(hi), out=box)
        return cur.astype(np.float32)
    return np.ones((h, w), np.float32)


class _Dirt:
    """The dirt of E episodes: alpha (E, 1, H, W) drawn on the first call for its H and W (and device),
    kept with the composite's factors 1 - a and colour * a for every later call."""

    def __init__(self, level: float, seed: int, episodes: int):
        self.level, self.seed, self.episodes = level, seed, episodes
        self.state: dict = {}                  # (H, W, device, dtype) -> (alpha, 1 - alpha, colour * alpha)

    def _state(self, x: torch.Tensor):
        h, w = x.shape[-2:]
        key = (h, w, str(x.device), x.dtype)
        hit = self.state.get(key)
        if hit is None:
            a = np.stack([dirt_alpha(self.level, self.seed, e, h, w) for e in range(self.episodes)])[:, None]
            a = torch.as_tensor(a, device=x.device).to(x.dtype)
            colour = torch.tensor(DIRT_COLOUR, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
            fmt = torch.channels_last if x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous() \
                else torch.contiguous_format
            keep = (1.0 - a).expand(-1, 3, -1, -1).contiguous(memory_format=fmt)
            hit = self.state[key] = (a, keep, (colour * a).contiguous(memory_format=fmt))
        return hit

    def alpha(self, x: torch.Tensor) -> torch.Tensor:
        """The (E, 1, H, W) alpha used on frames shaped like x."""
        return self._state(x)[0]

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        _, keep, add = self._state(x)
        return torch.addcmul(add, x, keep).clamp_(0.0, 1.0)


# ------------------------------------------------------------------------------------------ the others
def _contrast(level: float):
    c = 1.0 - level

    def op(x: torch.Tensor) -> torch.Tensor:
        m = x.mean(dim=(1, 2, 3), keepdim=True)
        return _quantise(((x - m) * c + m).clamp_(0.0, 1.0))
    return op


def exposure_generator(seed: int, episode: int, device: torch.device | str = "cpu") -> torch.Generator:
    """The read-noise stream of one episode of the exposure families: depends only on (seed, episode)."""
    g = torch.Generator(device=device)
    g.manual_seed(int(np.random.SeedSequence([int(seed), int(episode), EXPOSURE_SEED]).generate_state(1)[0]))
    return g


class _Exposure:
    """The sensor at an exposure of 2^stops: q8(clip(x 2^stops + (READ_NOISE_DN / 255) n, 0, 1)), n ~ N(0, 1) per
    pixel and channel, a fresh (3, H, W) draw per call (per control step) from episode e's own stream
    (:func:`exposure_generator`), created on the first call for its device."""

    def __init__(self, stops: float, seed: int, episodes: int):
        self.gain, self.seed, self.episodes = 2.0 ** stops, seed, episodes
        self.generators: dict = {}             # device -> one generator per episode

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        gens = self.generators.get(x.device)
        if gens is None:
            gens = self.generators[x.device] = [exposure_generator(self.seed, e, x.device) for e in range(self.episodes)]
        n = torch.stack([torch.randn(x.shape[1:], generator=g, device=x.device, dtype=x.dtype) for g in gens])
        return _quantise((x * self.gain).add_(n, alpha=READ_NOISE_DN / 255.0).clamp_(0.0, 1.0))


def _jpeg(level: float):
    import cv2

    q = max(0, min(100, int(round(100.0 - level))))
    params = [int(cv2.IMWRITE_JPEG_QUALITY), q]

    def op(x: torch.Tensor) -> torch.Tensor:
        u8 = x.detach().mul(255.0).round_().clamp_(0, 255).to(torch.uint8).permute(0, 2, 3, 1).cpu().numpy()
        out = np.empty_like(u8)
        for b in range(u8.shape[0]):
            ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(u8[b, :, :, ::-1]), params)
            if not ok:
                raise RuntimeError("cv2.imencode failed")
            out[b] = cv2.imdecode(buf, cv2.IMREAD_COLOR)[:, :, ::-1]
        return torch.from_numpy(out).to(x.device).permute(0, 3, 1, 2).to(x.dtype).div_(255.0)
    return op


_BUILDERS: dict[str, Callable] = {
    "defocus_blur": lambda v, seed, e: _Defocus(v),
    "motion_blur": lambda v, seed, e: _Motion(v),
    "contrast": lambda v, seed, e: _contrast(v),
    "darken": lambda v, seed, e: _Exposure(-v, seed, e),
    "overexpose": lambda v, seed, e: _Exposure(v, seed, e),
    "dirt": lambda v, seed, e: _Dirt(v, seed, e),
    "jpeg": lambda v, seed, e: _jpeg(v),
}
assert list(_BUILDERS) == list(FAMILIES)
