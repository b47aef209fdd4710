"""The 2020 NCP-lineage convolutional head (docs/science.md §3).

Input: float frames (B, 3, H, W) in [0, 1] (noise, if any, is added before this). Per-image
standardisation, five same-padded ReLU convolutions (24,5,2) (36,5,2) (48,3,2) (64,3,1) (8,3,1),
then each of the last layer's filters gets its own Dense(k, ReLU) over its flattened map, giving
``filters[-1] * k`` sensory features (8 x 8 = 64 by default).

"same" padding is symmetric k//2, which gives TensorFlow's output sizes ceil(in/stride) for the odd
kernels used here (TF pads one pixel less on the left where the total is odd).
"""
from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

#: (filters, kernel, stride) of the five convolutions
DEFAULT_LAYERS: tuple[tuple[int, int, int], ...] = ((24, 5, 2), (36, 5, 2), (48, 3, 2), (64, 3, 1), (8, 3, 1))


def standardize(x: torch.Tensor) -> torch.Tensor:
    """Per-image standardisation: (x - mean) / max(std, 1/sqrt(N)) over all N = C*H*W values of each
    image (population std, TensorFlow's per_image_standardization). x (B, C, H, W) -> same shape;
    moments in float32 even under autocast."""
    n = x[0].numel()
    # one pass for both moments, reduced over (C, H, W) in place: flatten(1) would copy a
    # channels_last tensor, and the result keeps the input's memory layout
    dims = tuple(range(1, x.dim()))
    var, mean = torch.var_mean(x.float(), dim=dims, correction=0, keepdim=True)
    std = var.sqrt().clamp_min(1.0 / n ** 0.5)
    return (x - mean) / std


class Standardize(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return standardize(x)


class PerFilterDense(nn.Module):
    """One Dense(k, ReLU) per filter: (B, F, h, w) -> (B, F*k); weight (F, h*w, k), bias (F, k)."""

    def __init__(self, filters: int, map_size: int, k: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(filters, map_size, k))
        self.bias = nn.Parameter(torch.zeros(filters, k))
        bound = (6.0 / (map_size + k)) ** 0.5  # Glorot uniform per filter, as Keras' Dense
        nn.init.uniform_(self.weight, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, f = x.shape[:2]
        # one (B, h*w) @ (h*w, k) matmul per filter, batched over F. The explicit contiguous
        # (F, B, h*w) copy matters: from a channels_last map, einsum handed bmm an operand with
        # stride F along h*w, and the strided bmm took 15 % of a train step (6x the copy's cost).
        flat = x.reshape(b, f, -1).transpose(0, 1).contiguous()    # (F, B, h*w)
        y = torch.baddbmm(self.bias.unsqueeze(1), flat, self.weight)  # (F, B, k)
        return torch.relu(y).transpose(0, 1).reshape(b, -1)         # (B, F*k)


class ConvHead(nn.Module):
    """Frames (B, 3, H, W) in [0,1] -> sensory features (B, filters[-1] * k).

    ``self.convs`` is a Sequential of Conv2d/ReLU pairs; VisualBackprop hooks the ReLUs
    (``self.relus``) and the standardised input (``self.standardize``).
    """

    def __init__(self, input_size: Sequence[int] = (78, 200), layers: Sequence[Sequence[int]] = DEFAULT_LAYERS,
                 k: int = 8, in_channels: int = 3):
        super().__init__()
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.layers = tuple(tuple(int(v) for v in l) for l in layers)
        self.k = int(k)
        self.standardize = Standardize()
        mods: list[nn.Module] = []
        c, h, w = in_channels, *self.input_size
        for filters, kernel, stride in self.layers:
            mods += [nn.Conv2d(c, filters, kernel, stride, padding=kernel // 2), nn.ReLU()]
            c, h, w = filters, -(-h // stride), -(-w // stride)
        self.convs = nn.Sequential(*mods)
        self.map_shape = (c, h, w)
        self.dense = PerFilterDense(c, h * w, self.k)
        self.out_features = c * self.k

    @property
    def relus(self) -> list[nn.Module]:
        return [m for m in self.convs if isinstance(m, nn.ReLU)]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if tuple(x.shape[-2:]) != self.input_size:
            raise ValueError(f"frame size {tuple(x.shape[-2:])} does not match the head's input size {self.input_size}")
        return self.dense(self.convs(self.standardize(x)))


def frames_to_tensor(frames, device=None) -> torch.Tensor:
    """uint8 RGB frames (B, H, W, 3) (numpy or torch) -> float (B, 3, H, W) in [0, 1]."""
    t = torch.as_tensor(frames, device=device)
    return t.permute(0, 3, 1, 2).float().div_(255.0)
