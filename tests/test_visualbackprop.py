"""VisualBackprop against hand computations: written-out numbers for one layer, and a loop-by-loop
numpy re-derivation (own convolution, own bilinear resize, own scatter deconvolution) for a small
two-layer head with hand-set weights."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from synbench.errors import UserError
from synbench.perception.head import ConvHead
from synbench.perception.visualbackprop import (EPS, VARIANTS, capture_levels, conv_layers, minmax, ones_deconv,
                                                 visualbackprop)


def _set(head: ConvHead, weights: list[np.ndarray], biases: list[np.ndarray]) -> ConvHead:
    convs = [m for m in head.convs if isinstance(m, torch.nn.Conv2d)]
    with torch.no_grad():
        for c, w, b in zip(convs, weights, biases):
            c.weight.copy_(torch.as_tensor(w, dtype=torch.float32))
            c.bias.copy_(torch.as_tensor(b, dtype=torch.float32))
    return head


# ------------------------------------------------------------------ written-out single-layer case
def _one_layer_head() -> ConvHead:
    """1 input channel, one 1x1 conv with two filters: f0 = x, f1 = -x + 0.5 (on the standardised x)."""
    head = ConvHead(input_size=(1, 4), layers=((2, 1, 1),), k=1, in_channels=1)
    return _set(head, [np.array([1.0, -1.0]).reshape(2, 1, 1, 1)], [np.array([0.0, 0.5])])


# mean 0.15, std 0.112 < 1/sqrt(4): the std is clamped to 0.5, so z = (x - 0.15) / 0.5 = [-.3, -.1, .1, .3]
X = torch.tensor([0.0, 0.1, 0.2, 0.3]).view(1, 1, 1, 4)
Z = np.array([-0.3, -0.1, 0.1, 0.3])


def test_original_one_layer_by_hand():
    # relu(z) = [0, 0, .1, .3], relu(-z + .5) = [.8, .6, .4, .2]; channel mean [.4, .3, .25, .25];
    # a 1x1 all-ones deconvolution is the identity; min-max -> [1, 1/3, 0, 0]
    expected = np.array([1.0, 1 / 3, 0.0, 0.0])
    got = visualbackprop(_one_layer_head(), X, "original")[0, 0].numpy()
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)


def test_ncp2020_one_layer_by_hand():
    z = Z
    level0 = z / (z.max() + 1e-4)                                   # one channel: z over its max
    f0, f1 = np.maximum(z, 0), np.maximum(-z + 0.5, 0)
    level1 = (f0 / (f0.max() + 1e-4) + f1 / (f1.max() + 1e-4)) / 2  # same size: resize is the identity
    raw = level0 * level1
    expected = (raw - raw.min()) / (raw.max() - raw.min())
    got = visualbackprop(_one_layer_head(), X, "ncp2020")[0, 0].numpy()
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)


def test_ncp2020_absolute_one_layer_by_hand():
    """saliency.abs=true: the paper's |a| at the input, then min-max; level 0 makes the raw mask signed."""
    z = Z
    f0, f1 = np.maximum(z, 0), np.maximum(-z + 0.5, 0)
    raw = z / (z.max() + 1e-4) * (f0 / (f0.max() + 1e-4) + f1 / (f1.max() + 1e-4)) / 2
    assert raw.min() < 0 < raw.max()
    a = np.abs(raw)
    expected = (a - a.min()) / (a.max() - a.min())
    got = visualbackprop(_one_layer_head(), X, "ncp2020", absolute=True)[0, 0].numpy()
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)
    assert not np.allclose(got, visualbackprop(_one_layer_head(), X, "ncp2020")[0, 0].numpy(), atol=1e-3)


# ------------------------------------------------------------------ numpy re-derivation, two layers
def _np_conv_relu(x: np.ndarray, w: np.ndarray, b: np.ndarray, stride: int) -> np.ndarray:
    """x (C, H, W), w (F, C, k, k), zero padding k//2 -> relu output (F, ceil(H/s), ceil(W/s))."""
    f, c, k, _ = w.shape
    p = k // 2
    xp = np.pad(x, ((0, 0), (p, p), (p, p)))
    ho, wo = -(-x.shape[1] // stride), -(-x.shape[2] // stride)
    out = np.zeros((f, ho, wo))
    for o in range(f):
        for i in range(ho):
            for j in range(wo):
                out[o, i, j] = np.sum(xp[:, i * stride:i * stride + k, j * stride:j * stride + k] * w[o]) + b[o]
    return np.maximum(out, 0)


def _np_bilinear(m: np.ndarray, h: int, w: int) -> np.ndarray:
    """Half-pixel-centre bilinear resize of m (h0, w0) to (h, w), edge-clamped."""
    def axis(n_in, n_out):
        src = np.maximum((np.arange(n_out) + 0.5) * n_in / n_out - 0.5, 0)
        i0 = np.minimum(np.floor(src).astype(int), n_in - 1)
        i1 = np.minimum(i0 + 1, n_in - 1)
        return i0, i1, src - i0
    r0, r1, fr = axis(m.shape[0], h)
    c0, c1, fc = axis(m.shape[1], w)
    top = m[r0][:, c0] * (1 - fc) + m[r0][:, c1] * fc
    bot = m[r1][:, c0] * (1 - fc) + m[r1][:, c1] * fc
    return top * (1 - fr[:, None]) + bot * fr[:, None]


def _np_scatter_ones(m: np.ndarray, k: int, stride: int, h: int, w: int) -> np.ndarray:
    """Every cell (i, j) of m adds its value to the k x k input window it was computed from."""
    p = k // 2
    out = np.zeros((h + 2 * p + k, w + 2 * p + k))
    for i in range(m.shape[0]):
        for j in range(m.shape[1]):
            out[i * stride:i * stride + k, j * stride:j * stride + k] += m[i, j]
    return out[p:p + h, p:p + w]


def _np_standardize(x: np.ndarray) -> np.ndarray:
    return (x - x.mean()) / max(x.std(), 1 / math.sqrt(x.size))


LAYERS = ((3, 3, 2), (2, 3, 1), (2, 3, 2))


def _two_layer_case(seed: int = 3):
    rng = np.random.default_rng(seed)
    ws = [rng.normal(size=(3, 3, 3, 3)), rng.normal(size=(2, 3, 3, 3)), rng.normal(size=(2, 2, 3, 3))]
    bs = [rng.normal(size=3) * 0.1, rng.normal(size=2) * 0.1, rng.normal(size=2) * 0.1]
    head = _set(ConvHead(input_size=(7, 10), layers=LAYERS, k=2), ws, bs)
    x = rng.uniform(size=(2, 3, 7, 10))
    return head, x, ws, bs


def _np_levels(x, ws, bs):
    z = _np_standardize(x)
    levels, a = [z], z
    for (f, k, s), w, b in zip(LAYERS, ws, bs):
        a = _np_conv_relu(a, w, b, s)
        levels.append(a)
    return levels


def _mm(m):
    return (m - m.min()) / (m.max() - m.min())


def test_ncp2020_matches_numpy_hand_computation():
    head, x, ws, bs = _two_layer_case()
    got = visualbackprop(head, torch.as_tensor(x, dtype=torch.float32), "ncp2020").numpy()
    for b in range(x.shape[0]):
        levels = _np_levels(x[b], ws, bs)
        means = [(a / (a.max(axis=(1, 2), keepdims=True) + 1e-4)).mean(axis=0) for a in levels]
        mask = means[-1]
        for m in reversed(means[:-1]):
            mask = m * _np_bilinear(mask, *m.shape)
        np.testing.assert_allclose(got[b], _mm(mask), rtol=0, atol=2e-5)


def test_original_matches_numpy_hand_computation():
    head, x, ws, bs = _two_layer_case()
    got = visualbackprop(head, torch.as_tensor(x, dtype=torch.float32), "original").numpy()
    for b in range(x.shape[0]):
        levels = _np_levels(x[b], ws, bs)
        sizes = [a.shape[1:] for a in levels[:-1]]   # input size, then each ReLU map but the last
        mask = levels[-1].mean(axis=0)
        for i in range(len(LAYERS) - 1, -1, -1):
            mask = _np_scatter_ones(mask, LAYERS[i][1], LAYERS[i][2], *sizes[i])
            if i > 0:
                mask = mask * levels[i].mean(axis=0)
        np.testing.assert_allclose(got[b], _mm(mask), rtol=0, atol=2e-5)


# ------------------------------------------------------------------ float32 rounding: what a summation order may change
U = 2.0 ** -24   # float32 unit roundoff (round to nearest): every rounded op returns v (1 + d), |d| <= u
LAMBDA = 8.0     # tail factor: P(|a sum of independent mean-zero bounded errors| > LAMBDA x its std bound) <= 2 exp(-32)


def _sum_sd(n: int, abs_sum: torch.Tensor) -> torch.Tensor:
    """Std bound of the rounding error of a float32 sum (or dot product) of n terms whose |terms| add up
    to abs_sum, in any order, blocked or not, FMA or not. To first order the error is sum_k d_k s_k over
    the rounded products and partial sums s_k, each |s_k| <= abs_sum (the n - 1 partial sums, and the
    products with sum s_k^2 <= abs_sum^2); with independent mean-zero d_k, Var d_k <= u^2, its std is at
    most u sqrt(n) abs_sum (Higham & Mary, SIAM J. Sci. Comput. 41 (2019) A2815), against the worst
    case gamma_n abs_sum ~ n u abs_sum. Same units as abs_sum."""
    return U * math.sqrt(n) * abs_sum


def rounding_tolerance(head: ConvHead, x: torch.Tensor, variant: str = "ncp2020",
                       absolute: bool = False) -> torch.Tensor:
    """Per-pixel bound (B, H, W), in mask units ([0, 1]), on |mask_A - mask_B| for two float32 runs of
    :func:`visualbackprop` on frames x (B, 3, H, W) that differ only in the order their sums are taken:
    a frame alone or in a batch, thread counts, oneDNN's AVX2 or AVX-512 blocking. Computed from the
    magnitudes this computation sums (one float32 run of the head's own layers, re-summed in float64).

    Not Higham's worst case |error| <= gamma_n sum|a_i b_i|, gamma_n = n u / (1 - n u): carried through
    five convolutions it is multiplied by |W| at each (~10x a layer here) and reaches ~2e4 on a [0, 1]
    mask: true and useless. Instead each value gets a std s of its first-order rounding error, rounding
    errors independent and mean zero (:func:`_sum_sd`):
      - standardisation: var_mean accumulates in float64 on CPU (ATen's WelfordOps<float, double>), so
        mean and std are each within u of exact: s_z = (u |mean| + 2u |z| std) / std + 2u |z|;
      - convolution: s_out^2 = conv(s_in^2, W^2) + _sum_sd(C k k + 1, conv(|a|, |W|) + |b|)^2 -- the
        errors of distinct inputs taken as independent (they come from different sums; what they share
        upstream enters through weights of either sign), except the first conv's, whose input errors
        (standardisation's mean and std) are shared: conv(s_z, |W|); a ReLU passes s where its
        pre-activation is above -LAMBDA s, else 0;
      - shared errors (a channel's peak, the mask's min and max, both factors of a product, bilinear and
        all-ones-deconvolution neighbours) add linearly; each further rounding adds u |value|.
    The first-order error of a pixel is then a combination sum_j c_j d_j of independent roundings with
    u ||c|| <= s, so (Hoeffding) it exceeds LAMBDA s with probability <= 2 exp(-LAMBDA^2 / 2) = 2.5e-14;
    two runs, their roundings equal or independent, differ by at most LAMBDA sqrt(2) s. Loose -- 5e2 to
    1e4 x the differences seen on AVX2 (<= 7e-7) and AVX-512 (1.3e-6): near-dead channels, divided by
    their own small peak, are ill-conditioned and dominate -- yet below what a dropped channel or a
    swapped frame does (test_rounding_tolerance_catches_a_dropped_channel)."""
    convs = conv_layers(head)
    with torch.no_grad():                     # the levels from the head's own modules, not from the hooks under test
        levels = [head.standardize(x.float())]
        for conv in convs:
            levels.append(torch.relu(conv(levels[-1])))
    levels = [a.double() for a in levels]
    x64 = x.double()
    var, mean = torch.var_mean(x64, dim=tuple(range(1, x.dim())), correction=0, keepdim=True)
    std = var.sqrt().clamp_min(1.0 / x[0].numel() ** 0.5)
    z = levels[0]
    sds = [(U * mean.abs() + 2 * U * z.abs() * std) / std + 2 * U * z.abs()]
    for i, (conv, a) in enumerate(zip(convs, levels[:-1])):
        w, b = conv.weight.detach().double(), conv.bias.detach().double()
        args = (conv.stride, conv.padding)
        rnd = _sum_sd(w[0].numel() + 1, F.conv2d(a.abs(), w.abs(), b.abs(), *args))
        if i == 0:
            s = F.conv2d(sds[0], w.abs(), None, *args) + rnd
        else:
            s = (F.conv2d(sds[-1] ** 2, w ** 2, None, *args) + rnd ** 2).sqrt()
        pre = F.conv2d(a, w, b, *args)
        sds.append(torch.where(pre > -LAMBDA * s, s, torch.zeros_like(s)))
    if variant == "ncp2020":
        mask = s_mask = None
        for a, s in zip(reversed(levels), reversed(sds)):
            c = a.shape[1]
            den = a.amax(dim=(2, 3), keepdim=True) + EPS              # (B, C, 1, 1)
            q = a / den
            s_q = (s + q * s.amax(dim=(2, 3), keepdim=True)) / den + 2 * U * q
            m = q.mean(dim=1, keepdim=True)
            s_m = (s_q ** 2).sum(dim=1, keepdim=True).sqrt() / c + _sum_sd(c + 1, m)   # q >= 0: sum|q| / c = m
            if mask is None:
                mask, s_mask = m, s_m
                continue
            up = lambda t: F.interpolate(t, size=m.shape[-2:], mode="bilinear", align_corners=False)  # noqa: E731
            r, s_r = up(mask), up(s_mask) + _sum_sd(5, up(mask.abs()))
            mask, s_mask = m * r, m.abs() * s_r + r.abs() * s_m + 2 * U * (m * r).abs()
    elif variant == "original":
        relus, s_relus = levels[1:], sds[1:]
        sizes = [tuple(x.shape[-2:])] + [tuple(a.shape[-2:]) for a in relus[:-1]]
        c = relus[-1].shape[1]
        mask = relus[-1].mean(dim=1, keepdim=True)
        s_mask = (s_relus[-1] ** 2).sum(dim=1, keepdim=True).sqrt() / c + _sum_sd(c + 1, mask)
        for i in range(len(relus) - 1, -1, -1):
            k = convs[i].kernel_size[0] * convs[i].kernel_size[1]
            mask, s_mask = (ones_deconv(mask, convs[i], sizes[i]),
                            ones_deconv(s_mask, convs[i], sizes[i]) + _sum_sd(k, ones_deconv(mask.abs(), convs[i], sizes[i])))
            if i > 0:
                a, s, c = relus[i - 1], s_relus[i - 1], relus[i - 1].shape[1]
                m = a.mean(dim=1, keepdim=True)
                s_m = (s ** 2).sum(dim=1, keepdim=True).sqrt() / c + _sum_sd(c + 1, m)
                mask, s_mask = mask * m, m.abs() * s_mask + mask.abs() * s_m + 2 * U * (mask * m).abs()
    else:
        raise ValueError(f"no rounding model for variant {variant!r}")
    raw, s_raw = mask[:, 0], s_mask[:, 0]
    raw = raw.abs() if absolute else raw                          # |.| is 1-Lipschitz: s unchanged
    flat, s_flat = raw.flatten(1), s_raw.flatten(1)
    lo, span = flat.amin(1).view(-1, 1, 1), (flat.amax(1) - flat.amin(1)).view(-1, 1, 1)
    s_ext = s_flat.amax(1).view(-1, 1, 1)                         # min and max each move by at most this
    out = (raw - lo) / span
    s_out = (s_raw + s_ext) / span + out * 2 * s_ext / span + 3 * U * out
    return LAMBDA * math.sqrt(2) * s_out


def assert_within_rounding(got: torch.Tensor, want: torch.Tensor, tol: torch.Tensor, what: str) -> None:
    """|got - want| <= tol pixel by pixel (all (H, W), mask units); the message names the worst pixel."""
    err = (got.double() - want.double()).abs()
    ratio = err / tol
    worst = int(ratio.argmax())
    assert bool((err <= tol).all()), (f"{what}: {int((err > tol).sum())} of {err.numel()} pixels beyond float32 rounding; "
                                      f"worst |diff| {float(err.flatten()[worst]):.3g} vs bound {float(tol.flatten()[worst]):.3g}")


# ------------------------------------------------------------------ shape, range, batching, errors
@pytest.mark.parametrize("variant", ["ncp2020", "original"])
@pytest.mark.parametrize("size", [(78, 200), (33, 47)])
def test_masks_in_unit_range_and_input_size(variant, size):
    torch.manual_seed(0)
    head = ConvHead(input_size=size)
    x = torch.rand(3, 3, *size)
    m = visualbackprop(head, x, variant)
    assert m.shape == (3, *size) and m.dtype == torch.float32
    assert float(m.min()) == 0.0 and float(m.max()) == 1.0   # min-max scaled, non-constant maps
    # batching does not mix rows: each frame alone gives the same mask, up to the summation order
    # (batched and single convolutions take different kernels; see rounding_tolerance)
    tol = rounding_tolerance(head, x, variant)
    assert float(tol.max()) < 0.05                            # not vacuous: well below a mask's [0, 1] range
    for i in range(3):
        assert_within_rounding(visualbackprop(head, x[i:i + 1], variant)[0], m[i], tol[i], f"frame {i} alone")


@pytest.mark.parametrize("variant", ["ncp2020", "original"])
def test_rounding_tolerance_catches_a_dropped_channel(variant):
    """The bound above is loose, not vacuous: zeroing one live channel of any level in the batch, or
    swapping two frames, moves the mask beyond it."""
    torch.manual_seed(0)
    size = (33, 47)
    head = ConvHead(input_size=size)
    x = torch.rand(3, 3, *size)
    m, tol = visualbackprop(head, x, variant), rounding_tolerance(head, x, variant)
    levels = capture_levels(head, x)
    for lv in range(1, len(levels)):
        live = int(levels[lv][0].amax(dim=(1, 2)).argmax())          # frame 0's strongest channel there
        bad = [a.clone() for a in levels]
        bad[lv][0, live] = 0
        dropped = minmax(VARIANTS.get(variant)(bad, conv_layers(head), size))[0]
        with pytest.raises(AssertionError, match="beyond float32 rounding"):
            assert_within_rounding(dropped, m[0], tol[0], f"level {lv} channel {live} dropped")
    with pytest.raises(AssertionError, match="beyond float32 rounding"):
        assert_within_rounding(m[1], m[0], tol[0], "frame 1 for frame 0")


def test_constant_mask_is_zero_not_nan():
    head = ConvHead(input_size=(16, 16))
    m = visualbackprop(head, torch.full((1, 3, 16, 16), 0.5), "ncp2020")
    assert torch.isfinite(m).all() and float(m.abs().max()) == 0.0


def test_noise_is_seeded_per_row_and_changes_the_mask():
    torch.manual_seed(1)
    head = ConvHead(input_size=(30, 40))
    x = torch.rand(2, 3, 30, 40)
    gens = lambda: [torch.Generator().manual_seed(10 + i) for i in range(2)]  # noqa: E731
    a = visualbackprop(head, x, noise_std=0.1, generators=gens())
    b = visualbackprop(head, x, noise_std=0.1, generators=gens())
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert float((a - visualbackprop(head, x)).abs().max()) > 1e-3


def test_unknown_variant_lists_valid_names():
    with pytest.raises(UserError, match="ncp2020, original"):
        visualbackprop(ConvHead(input_size=(16, 16)), torch.rand(1, 3, 16, 16), "gradcam")
    assert VARIANTS.names() == ["ncp2020", "original"]


def test_hooks_are_removed():
    head = ConvHead(input_size=(16, 16))
    visualbackprop(head, torch.rand(1, 3, 16, 16))
    assert not head.standardize._forward_hooks and not any(r._forward_hooks for r in head.relus)
