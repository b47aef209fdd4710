"""ConvHead (docs/science.md §3) against an independent reference: numpy standardisation, explicit zero
padding by k//2 (the head's documented "same": TF's output sizes, symmetric pads) with F.conv2d in
float64, and a per-filter Dense written as a loop."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from synbench.perception.head import DEFAULT_LAYERS, ConvHead, frames_to_tensor, standardize


def reference_head(head: ConvHead, x: torch.Tensor) -> torch.Tensor:
    """The head's math spelled out, float64, from its own parameters."""
    x = x.double()
    flat = x.reshape(len(x), -1).numpy()
    mean = flat.mean(axis=1)
    std = np.maximum(flat.std(axis=1), 1.0 / np.sqrt(flat.shape[1]))
    z = (x - torch.from_numpy(mean).view(-1, 1, 1, 1)) / torch.from_numpy(std).view(-1, 1, 1, 1)
    convs = [m for m in head.convs if isinstance(m, torch.nn.Conv2d)]
    for conv in convs:
        k, s = conv.kernel_size[0], conv.stride[0]
        z = F.relu(F.conv2d(F.pad(z, [k // 2] * 4), conv.weight.double(), conv.bias.double(), stride=s))
    b, f = z.shape[:2]
    out = torch.zeros(b, f, head.k, dtype=torch.float64)
    w, bias = head.dense.weight.double(), head.dense.bias.double()
    for i in range(f):
        out[:, i] = F.relu(z[:, i].reshape(b, -1) @ w[i] + bias[i])
    return out.reshape(b, -1)


@pytest.mark.parametrize("size", [(78, 200), (33, 64)])
@pytest.mark.parametrize("layout", [torch.contiguous_format, torch.channels_last])
def test_head_matches_reference(size, layout):
    torch.manual_seed(0)
    head = ConvHead(input_size=size).eval()
    x = torch.rand(3, 3, *size)
    with torch.no_grad():
        got = head.to(memory_format=layout)(x.contiguous(memory_format=layout)).double()
        want = reference_head(head, x)
    assert got.shape == (3, 64)
    assert (want > 0).any(), "ReLU killed everything: the comparison would be vacuous"
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5)


def test_output_sizes_are_tf_same():
    head = ConvHead(input_size=(78, 200))
    h, w = 78, 200
    for _, _, s in DEFAULT_LAYERS:
        h, w = math.ceil(h / s), math.ceil(w / s)
    assert head.map_shape == (8, h, w) == (8, 10, 25)
    assert head.out_features == 64


def test_standardize_analytic():
    # a constant image has std 0: clamped to 1/sqrt(N), so the result is exactly 0
    x = torch.full((1, 3, 4, 5), 0.3)
    assert torch.equal(standardize(x), torch.zeros_like(x))
    # two-valued image: half a, half b -> mean (a+b)/2, std |a-b|/2, values exactly +-1
    x = torch.zeros(2, 1, 10, 10)   # N = 100: 1/sqrt(N) = 0.1 < std = 0.3, no clamp
    x[:, :, :5] = 0.2
    x[:, :, 5:] = 0.8
    z = standardize(x)
    torch.testing.assert_close(z[:, :, :5], -torch.ones(2, 1, 5, 10))
    torch.testing.assert_close(z[:, :, 5:], torch.ones(2, 1, 5, 10))


def test_standardize_keeps_layout_and_values():
    x = torch.rand(4, 3, 10, 12)
    cl = x.contiguous(memory_format=torch.channels_last)
    z = standardize(cl)
    assert z.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(z, standardize(x), rtol=0, atol=1e-6)


def test_structure_visualbackprop_hooks_on():
    head = ConvHead(input_size=(33, 64))
    kinds = [type(m).__name__ for m in head.convs]
    assert kinds == ["Conv2d", "ReLU"] * 5
    assert len(head.relus) == 5 and hasattr(head, "standardize") and hasattr(head, "dense")
    assert not any(getattr(r, "inplace", False) for r in head.relus)  # hooks see each layer's own output


def test_frames_to_tensor_is_nhwc_in_memory():
    frames = np.random.default_rng(0).integers(0, 256, (2, 6, 7, 3), dtype=np.uint8)
    t = frames_to_tensor(frames)
    assert t.shape == (2, 3, 6, 7)
    assert t.is_contiguous(memory_format=torch.channels_last)
    np.testing.assert_allclose(t.permute(0, 2, 3, 1).numpy(), frames / 255.0, rtol=0, atol=1e-7)


def test_wrong_size_names_both():
    head = ConvHead(input_size=(33, 64))
    with pytest.raises(ValueError, match=r"\(32, 64\).*\(33, 64\)"):
        head(torch.rand(1, 3, 32, 64))
