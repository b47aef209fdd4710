"""The privileged expert (and recovery controller): curvature feed-forward plus lateral/heading feedback.

kappa = kappa_road(s + v * preview) - k1 (e_d - wander) - k2 e_psi + noise, with k1 = (omega / v)^2
and k2 = 2 zeta omega / v: for small errors e_d' = v e_psi and e_psi' = v (kappa - kappa_road), so the
lateral error obeys e_d'' + 2 zeta omega e_d' + omega^2 e_d = 0 (natural frequency omega, damping
zeta, independent of speed). The preview compensates the steering lag. Human-like imperfection: two
Ornstein-Uhlenbeck processes per car, on the command (noise_kappa, 1/m) and on the target lateral
position inside the lane (wander_m, m), both with correlation time noise_tau_s, drawn from the car's
own seeded stream so that a car's noise does not depend on the batch it is in.
"""
from __future__ import annotations

import numpy as np


def feedback_gains(speed: np.ndarray, omega: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """(k1 in 1/m^2, k2 in 1/m) for speed (m/s)."""
    return (omega / speed) ** 2, 2 * zeta * omega / speed


def expert_command(kappa_ahead: np.ndarray, lateral: np.ndarray, heading_error: np.ndarray,
                   speed: np.ndarray, omega: float, zeta: float, wander: np.ndarray | float = 0.0,
                   noise: np.ndarray | float = 0.0) -> np.ndarray:
    """Commanded curvature, 1/m. lateral: offset from the reference path (m, + left); heading_error (rad)."""
    k1, k2 = feedback_gains(speed, omega, zeta)
    return kappa_ahead - k1 * (lateral - wander) - k2 * heading_error + noise


class OUNoise:
    """Per-car Ornstein-Uhlenbeck processes (stationary std ``std``, correlation time ``tau`` s).

    Car n draws from np.random.default_rng(SeedSequence([seed, episodes[n], 0xE7])) only, and draws
    the same numbers whatever ``std`` is, so clean and noisy experts share their streams.
    """

    def __init__(self, seed: int, episodes: np.ndarray, dims: int, dt: float, tau: float):
        self.rngs = [np.random.default_rng(np.random.SeedSequence([int(seed), int(e), 0xE7])) for e in episodes]
        self.a = float(np.exp(-dt / tau)) if tau > 0 else 0.0
        self.value = self._draw(dims)          # unit-variance state (N, dims), stationary from t = 0
        self.dims = dims

    def _draw(self, dims: int) -> np.ndarray:
        return np.stack([g.standard_normal(dims) for g in self.rngs])

    def advance(self, mask: np.ndarray | None = None) -> None:
        """One dt step for the cars in ``mask`` (all if None); every car still draws, to stay in sync."""
        new = self.a * self.value + np.sqrt(1 - self.a ** 2) * self._draw(self.dims)
        self.value = new if mask is None else np.where(mask[:, None], new, self.value)
