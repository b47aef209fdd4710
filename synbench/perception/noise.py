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


class StepNoise:
    """The episode streams of a closed loop, shared by its noise groups.

    Every group's episode e draws from a stream seeded by (seed, e) alone, so at each step all groups
    draw the very same N(0, 1) frame; it is drawn once (E, 3, H, W) and each group scales it by its own
    std: the numbers of one generator per (group, episode), at 1/G of the cost. Call :meth:`next_step`
    before each step's first draw."""

    def __init__(self, seed: int, episodes: int, device: torch.device | str = "cpu"):
        self.generators = [episode_generator(seed, e, device=device) for e in range(int(episodes))]
        self._eps: torch.Tensor | None = None

    def next_step(self) -> None:
        self._eps = None

    def draw(self, like: torch.Tensor) -> torch.Tensor:
        """This step's N(0, 1) draw, shaped and typed like ``like`` (E, 3, H, W)."""
        if self._eps is None:
            self._eps = _draw(like, self.generators)
        if self._eps.shape != like.shape or self._eps.dtype != like.dtype:
            raise ValueError(f"noise drawn as {tuple(self._eps.shape)} {self._eps.dtype}, asked for "
                             f"{tuple(like.shape)} {like.dtype} in the same step")
        return self._eps


def _draw(x: torch.Tensor, generators: list[torch.Generator]) -> torch.Tensor:
    return torch.stack([torch.randn(x.shape[1:], generator=g, device=x.device, dtype=x.dtype) for g in generators])


def add_noise(x: torch.Tensor, std: float, generators: list[torch.Generator] | StepNoise | None = None) -> torch.Tensor:
    """x (B, 3, H, W) in [0, 1] plus N(0, std^2), clipped to [0, 1].

    With ``generators`` (one per batch row, or a :class:`StepNoise` of B episodes) every row draws from
    its own stream, so a row's noise is the same whatever the batch it is in. std == 0 returns x unchanged.
    """
    if std == 0:
        return x
    if generators is None:
        eps = torch.randn_like(x)
    elif isinstance(generators, StepNoise):
        eps = generators.draw(x)
    else:
        eps = _draw(x, generators)
    return (x + std * eps).clamp_(0.0, 1.0)
