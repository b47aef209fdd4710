"""Camera noise of the robustness tests (docs/science.md §5), seeded per episode so that clean and noisy runs
(simulate) and clean and noisy saliency maps (saliency) see the very same noise."""
from __future__ import annotations

import numpy as np
import torch


def noise_std(level: float, parameter: str = "std") -> float:
    """The Gaussian's standard deviation for a noise ``level``: the level itself (``std``, the
    lineage's reading) or its square root (``variance``, the paper's literal text)."""
    if parameter == "std":
        return float(level)
    if parameter == "variance":
        return float(level) ** 0.5
    raise ValueError(f"noise.parameter must be std or variance, got {parameter!r}")


def episode_generator(seed: int, episode: int, device: torch.device | str = "cpu") -> torch.Generator:
    """The noise stream of one episode: depends only on (seed, episode), never on the noise level."""
    g = torch.Generator(device=device)
    g.manual_seed(int(np.random.SeedSequence([int(seed), int(episode), 0x5EED]).generate_state(1)[0]))
    return g


def add_noise(x: torch.Tensor, std: float, generators: list[torch.Generator] | None = None) -> torch.Tensor:
    """x (B, 3, H, W) in [0, 1] plus N(0, std^2), clipped to [0, 1].

    With ``generators`` (one per batch row) every row draws from its own stream, so a row's noise is
    the same whatever the batch it is in. std == 0 returns x unchanged.
    """
    if std == 0:
        return x
    if generators is None:
        eps = torch.randn_like(x)
    else:
        eps = torch.stack([torch.randn(x.shape[1:], generator=g, device=x.device, dtype=x.dtype) for g in generators])
    return (x + std * eps).clamp_(0.0, 1.0)
