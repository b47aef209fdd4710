"""VisualBackprop saliency masks of the conv head (docs/science.md §5), batched, through forward hooks.

Two variants, chosen by name from :data:`VARIANTS`:

``ncp2020`` (default; the NCP-2020 lineage code)
    levels = [standardised input, ReLU1 .. ReLU5]; each channel of each level is divided by its own
    spatial max (+1e-4) and the channels are averaged; starting at the deepest level, the mask is
    resized bilinearly to the next shallower level and multiplied into it; the product at input
    resolution is min-max scaled to [0, 1].
``original`` (Bojarski et al. 2016, arXiv:1611.05418)
    levels = [ReLU1 .. ReLU5] averaged over channels (no per-channel scaling); the deepest mean is
    scaled up by a transposed convolution with an all-ones kernel of that layer's kernel size,
    stride and padding, multiplied into the next shallower mean, and so on down to the input; the
    result is min-max scaled to [0, 1]. Its masks carry the deconvolution's checkerboard (a 5-wide
    kernel at stride 2 covers alternate pixels 3 and 2 times): that is the method, not a bug.

Absolute value (``absolute``, config key ``saliency.abs``): the paper's text takes |a| of the mask
once it reaches the input ("because the image standardization layer shifted the pixel values"); the
lineage code does not. ``absolute=True`` min-max scales |raw|, ``False`` (default, the lineage code)
raw itself. Only ``ncp2020`` has a signed raw mask (its level 0 is the standardised input); for
``original`` every level is a ReLU output, so both settings give the same map.

Bilinear resizing is ``F.interpolate(mode="bilinear", align_corners=False)``: half-pixel centres,
the same sampling as OpenCV's ``INTER_LINEAR`` and TensorFlow 2's ``tf.image.resize`` when
enlarging. Min-max scaling maps a constant mask to all zeros (nothing stands out).
"""
from __future__ import annotations

from typing import Callable

import torch
import torch.nn.functional as F
from torch import nn

from synbench.perception.noise import add_noise
from synbench.registry import Registry

#: name -> fn(levels, convs, out_size) -> raw mask (B, H, W); ``levels`` as captured by :func:`capture_levels`
VARIANTS: Registry[Callable] = Registry("saliency variant")

EPS = 1e-4  # added to each channel's spatial max (ncp2020), so an all-zero channel stays zero


def conv_layers(head: nn.Module) -> list[nn.Conv2d]:
    """The head's Conv2d modules in forward order (each is followed by one of ``head.relus``)."""
    convs = [m for m in head.convs if isinstance(m, nn.Conv2d)]
    if len(convs) != len(head.relus):
        raise ValueError(f"conv head has {len(convs)} convolutions but {len(head.relus)} ReLUs")
    return convs


def capture_levels(head: nn.Module, x: torch.Tensor) -> list[torch.Tensor]:
    """Run ``head`` on x (B, 3, H, W) in [0, 1] and return [standardised input, ReLU1, ..., ReLUn].

    Level l has shape (B, C_l, H_l, W_l). Forward hooks read the activations, so the head's own
    forward (and any subclass of it) is what gets explained.
    """
    levels: list[torch.Tensor] = []
    hook = lambda _m, _inp, out: levels.append(out.detach())  # noqa: E731 - one-line collector
    handles = [head.standardize.register_forward_hook(hook)]
    handles += [r.register_forward_hook(hook) for r in head.relus]
    try:
        with torch.no_grad():
            head(x)
    finally:
        for h in handles:
            h.remove()
    if len(levels) != 1 + len(head.relus):
        raise RuntimeError(f"expected {1 + len(head.relus)} hooked levels, got {len(levels)} "
                           "(ReLU modules reused inside the head?)")
    return levels


@VARIANTS.register("ncp2020")
def _ncp2020(levels: list[torch.Tensor], convs: list[nn.Conv2d], out_size: tuple[int, int]) -> torch.Tensor:
    means = []
    for a in levels:                                           # a (B, C, h, w)
        peak = a.amax(dim=(2, 3), keepdim=True)                # (B, C, 1, 1) per-channel spatial max
        means.append((a / (peak + EPS)).mean(dim=1, keepdim=True))   # (B, 1, h, w)
    mask = means[-1]
    for m in reversed(means[:-1]):
        mask = m * F.interpolate(mask, size=m.shape[-2:], mode="bilinear", align_corners=False)
    if tuple(mask.shape[-2:]) != tuple(out_size):               # level 0 is the input itself
        raise RuntimeError(f"mask size {tuple(mask.shape[-2:])} != input size {tuple(out_size)}")
    return mask[:, 0]


@VARIANTS.register("original")
def _original(levels: list[torch.Tensor], convs: list[nn.Conv2d], out_size: tuple[int, int]) -> torch.Tensor:
    relus = levels[1:]                                          # the standardised input is not a level here
    sizes = [tuple(out_size)] + [tuple(a.shape[-2:]) for a in relus[:-1]]   # target size of each deconv
    mask = relus[-1].mean(dim=1, keepdim=True)                  # (B, 1, h_L, w_L)
    for i in range(len(relus) - 1, -1, -1):
        mask = ones_deconv(mask, convs[i], sizes[i])
        if i > 0:
            mask = mask * relus[i - 1].mean(dim=1, keepdim=True)
    return mask[:, 0]


def ones_deconv(mask: torch.Tensor, conv: nn.Conv2d, size: tuple[int, int]) -> torch.Tensor:
    """Transposed convolution of mask (B, 1, h, w) with an all-ones kernel of ``conv``'s kernel size,
    stride and padding, zero bias, to exactly ``size`` (H, W) (output_padding absorbs the rounding of
    the forward convolution's ceil(in / stride) output)."""
    kh, kw = conv.kernel_size
    sh, sw = conv.stride
    ph, pw = conv.padding if isinstance(conv.padding, tuple) else (0, 0)
    if conv.dilation != (1, 1) or conv.groups != 1:
        raise ValueError("VisualBackprop 'original' supports undilated, ungrouped convolutions only")
    full = ((mask.shape[-2] - 1) * sh - 2 * ph + kh, (mask.shape[-1] - 1) * sw - 2 * pw + kw)
    extra = (size[0] - full[0], size[1] - full[1])
    if not (0 <= extra[0] < max(sh, 1) and 0 <= extra[1] < max(sw, 1)):
        raise ValueError(f"cannot deconvolve {tuple(mask.shape[-2:])} to {size} with kernel {conv.kernel_size}, "
                         f"stride {conv.stride}, padding {conv.padding}")
    ones = torch.ones(1, 1, kh, kw, dtype=mask.dtype, device=mask.device)
    return F.conv_transpose2d(mask, ones, stride=(sh, sw), padding=(ph, pw), output_padding=extra)


def minmax(mask: torch.Tensor) -> torch.Tensor:
    """Scale each map of mask (B, H, W) to [0, 1]; a constant map becomes all zeros."""
    flat = mask.flatten(1)
    lo = flat.amin(dim=1).view(-1, 1, 1)
    span = (flat.amax(dim=1).view(-1, 1, 1) - lo)
    return torch.where(span > 0, (mask - lo) / span.clamp_min(torch.finfo(mask.dtype).tiny), torch.zeros_like(mask))


def raw_mask(head: nn.Module, x: torch.Tensor, variant: str = "ncp2020", noise_std: float = 0.0,
             generators: list[torch.Generator] | None = None) -> torch.Tensor:
    """The mask before scaling: float32 (B, H, W), signed for ``ncp2020``; arguments as :func:`visualbackprop`."""
    fn = VARIANTS.get(variant)
    x = add_noise(x.float(), float(noise_std), generators)
    levels = [a.float() for a in capture_levels(head, x)]
    return fn(levels, conv_layers(head), tuple(x.shape[-2:]))


def scale(raw: torch.Tensor, absolute: bool = False) -> torch.Tensor:
    """raw (B, H, W) -> min-max scaled to [0, 1], of |raw| when ``absolute`` (the paper's text)."""
    return minmax(raw.abs() if absolute else raw)


def visualbackprop(head: nn.Module, x: torch.Tensor, variant: str = "ncp2020", noise_std: float = 0.0,
                   generators: list[torch.Generator] | None = None, absolute: bool = False) -> torch.Tensor:
    """Saliency masks of ``head`` for frames x (B, 3, H, W) float in [0, 1].

    ``noise_std`` > 0 adds camera noise first (:func:`synbench.perception.noise.add_noise`, one
    generator per row for reproducible noise); ``absolute`` takes |mask| before scaling (module doc).
    Returns float32 (B, H, W) in [0, 1] on x's device.
    The head's weights and training mode are left as they were (it runs under ``no_grad``).
    """
    return scale(raw_mask(head, x, variant, noise_std, generators), absolute)
