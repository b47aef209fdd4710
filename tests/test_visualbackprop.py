"""VisualBackprop against hand computations: written-out numbers for one layer, and a loop-by-loop
numpy re-derivation (own convolution, own bilinear resize, own scatter deconvolution) for a small
two-layer head with hand-set weights."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from synbench.errors import UserError
from synbench.perception.head import ConvHead
from synbench.perception.visualbackprop import VARIANTS, visualbackprop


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
    # batching does not mix rows: each frame alone gives the same mask
    for i in range(3):
        torch.testing.assert_close(visualbackprop(head, x[i:i + 1], variant)[0], m[i], rtol=0, atol=1e-6)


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
