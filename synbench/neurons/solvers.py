"""ODE solvers, separate from the cells (docs/science.md §1): one frame = ``unfolds`` sub-steps of dt = elapsed / unfolds.

Each solver takes a cell's conductance form cap x' = num(x) - den(x) x (see synbench.neurons.cells) and
advances x (B, m) by one frame. Registry names: fused, euler, rk4, saturated_euler.
"""
from __future__ import annotations

from typing import Callable

import torch

from synbench.errors import UserError
from synbench.registry import Registry

SOLVERS: Registry = Registry("solver")
Solver = Callable[..., torch.Tensor]


def _clip(x: torch.Tensor, clip: float) -> torch.Tensor:
    return x.clamp(-clip, clip) if clip and clip > 0 else x


@SOLVERS.register("fused")
def fused(cell, x, pre_t, dt: float, unfolds: int, clip: float = 0.0, eps: float = 1e-8) -> torch.Tensor:
    """Semi-implicit (fused) Euler, ncps's LTC solver: x <- (cap/dt x + num) / (cap/dt + den + eps).

    Implicit in the x_i that multiplies den, explicit in the presynaptic x_j: unconditionally stable for
    den >= 0 and exactly ncps's update for the ltc cell.
    """
    for _ in range(unfolds):
        num, den, cap = cell.parts(x, pre_t)
        c = cap / dt
        x = _clip((c * x + num) / (c + den + eps), clip)
    return x


@SOLVERS.register("euler")
def euler(cell, x, pre_t, dt: float, unfolds: int, clip: float = 0.0, eps: float = 1e-8) -> torch.Tensor:
    """Explicit Euler: x <- x + dt (num - den x) / cap. First order in dt."""
    for _ in range(unfolds):
        num, den, cap = cell.parts(x, pre_t)
        x = _clip(x + dt * (num - den * x) / cap, clip)
    return x


def _rhs(cell, x, pre_t):
    num, den, cap = cell.parts(x, pre_t)
    return (num - den * x) / cap


@SOLVERS.register("rk4")
def rk4(cell, x, pre_t, dt: float, unfolds: int, clip: float = 0.0, eps: float = 1e-8) -> torch.Tensor:
    """Classical 4th-order Runge-Kutta with the input held constant over the frame (zero-order hold)."""
    for _ in range(unfolds):
        k1 = _rhs(cell, x, pre_t)
        k2 = _rhs(cell, x + 0.5 * dt * k1, pre_t)
        k3 = _rhs(cell, x + 0.5 * dt * k2, pre_t)
        k4 = _rhs(cell, x + dt * k3, pre_t)
        x = _clip(x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4), clip)
    return x


@SOLVERS.register("saturated_euler")
def saturated_euler(cell, x, pre_t, dt: float, unfolds: int, clip: float = 0.0, eps: float = 1e-8) -> torch.Tensor:
    """The paper's commented-out idea for saturated cells: x <- (1 - S(f dt)) x + T(g dt) e_l."""
    if not hasattr(cell, "saturated"):
        raise UserError(f"model.solver=saturated_euler needs a saturated cell (sltc, sctrnn), not {type(cell).__name__.lower()}")
    for _ in range(unfolds):
        f, g, el = cell.saturated(x, pre_t)
        x = _clip((1.0 - torch.sigmoid(f * dt)) * x + torch.tanh(g * dt) * el, clip)
    return x
