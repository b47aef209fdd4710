"""Camera noise of the robustness tests (docs/science.md §5), seeded per episode so that clean and noisy runs
(simulate) and clean and noisy saliency maps (saliency) see the very same noise."""
from __future__ import annotations

import numpy as np
import torch

from synbench.perception.head import frames_to_tensor

try:  # a core dependency (pyproject); the torch path stands in where it does not import
    from numba import njit, prange
except ImportError:  # pragma: no cover - exercised where numba is absent
    njit = None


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


def _eps(like: torch.Tensor, generators: list[torch.Generator] | StepNoise | None) -> torch.Tensor:
    """The N(0, 1) draw shaped like ``like`` (B, 3, H, W): unseeded, the step's shared draw, or one stream per row."""
    if generators is None:
        return torch.randn_like(like)
    if isinstance(generators, StepNoise):
        return generators.draw(like)
    return _draw(like, generators)


def add_noise(x: torch.Tensor, std: float, generators: list[torch.Generator] | StepNoise | None = None) -> torch.Tensor:
    """x (B, 3, H, W) in [0, 1] plus N(0, std^2), clipped to [0, 1].

    With ``generators`` (one per batch row, or a :class:`StepNoise` of B episodes) every row draws from
    its own stream, so a row's noise is the same whatever the batch it is in. std == 0 returns x unchanged.
    """
    if std == 0:
        return x
    return (x + std * _eps(x, generators)).clamp_(0.0, 1.0)


def noisy_frames(frames, std: float = 0.0, generators: list[torch.Generator] | StepNoise | None = None,
                 device: torch.device | str | None = None) -> torch.Tensor:
    """uint8 RGB frames (B, H, W, 3) -> float32 (B, 3, H, W) in [0, 1] plus N(0, std^2), clipped to [0, 1]
    (channels-last in memory): ``add_noise(frames_to_tensor(frames, device), std, generators)`` bit for bit.

    For a numpy batch on the CPU with std > 0 and seeded streams, the noise is drawn as add_noise draws it
    and added in one numba pass over the frames (uint8 -> /255 -> + float32(std) * eps -> clip, the same
    float32 operations in the same order). torch's path makes three passes and adds an NCHW draw to a
    channels-last frame: at 125 frames of 78x200 it took 8-40 ms against ~3 ms (2 threads, measured).
    Elsewhere: the torch path."""
    if std == 0 or generators is None or njit is None or not isinstance(frames, np.ndarray) \
            or frames.dtype != np.uint8 or torch.device(device or "cpu").type != "cpu":
        return add_noise(frames_to_tensor(frames, device=device), float(std), generators)
    b, h, w, c = frames.shape
    like = torch.empty((b, c, h, w))            # only its shape and dtype are read: no pass over memory
    out = np.empty(frames.shape, np.float32)
    _unit_plus_noise(np.ascontiguousarray(frames), _eps(like, generators).contiguous().numpy(), np.float32(std), out)
    return torch.from_numpy(out).permute(0, 3, 1, 2)


if njit is not None:
    @njit(parallel=True, cache=True)
    def _unit_plus_noise(u8, eps, std, out):  # pragma: no cover - compiled; checked against add_noise
        """out (B, H, W, C) = clip(u8 / 255 + std * eps (B, C, H, W), 0, 1), all in float32."""
        n, rows, cols, chans = u8.shape
        scale, lo, hi = np.float32(255.0), np.float32(0.0), np.float32(1.0)
        for b in prange(n):
            for r in range(rows):
                for ch in range(chans):
                    for col in range(cols):
                        v = np.float32(u8[b, r, col, ch]) / scale + std * eps[b, ch, r, col]
                        out[b, r, col, ch] = min(max(v, lo), hi)
