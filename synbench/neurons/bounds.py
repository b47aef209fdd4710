"""The interval every neuron's state stays in, per cell, at the cell's current parameters.

The policy's output is an affine map of the motor neurons' states, so this interval fixes how far
the output can reach. ``state_bound(net)`` -> (lo (m,), hi (m,)) float64 numpy arrays; each
bound is an invariant of the cell's ODE (and of its solver) from the zero start state:

- ltc: cap x' = g_l (v_l - x) + sum_j w_j S_j (E_j - x) with g_l, w S >= 0, so x' points into the
  convex hull of {v_l, E_j of the incoming synapses} (and the start 0); the fused solver's update
  (cap/dt x + num) / (cap/dt + den) is a convex combination of x and of that hull too.
- ctrnn: x' = -x / tau + tanh(.), so |x| <= tau (Euler keeps it while dt <= tau), and the state clip.
- sltc, sctrnn: x' = -S(f) x + T(g) e_l with f >= 0 (non-negative conductances), so S(f) >= 1/2
  and |x| <= 2 |e_l| (explicit Euler keeps it while dt <= 1).
- lrc: v' = -d v + v_l tanh(g), stepped v <- v + eps v' with eps in (0, dt'] (the elastance). With the forget
  gate d = S(f), f >= 0 (non-negative g_l, w), so d in [1/2, 1): |v| <= |v_l| max(2, dt' / (2 - dt')) is kept
  while dt' < 2 (the hybrid update (v + eps v_l T) / (1 + eps d) keeps |v| <= 2 |v_l| for any dt'). Without
  it d = tau: |v| <= |v_l| max(1 / tau, dt' / (2 - dt' tau)) while dt' tau < 2, else (tau = 0) no interval
  and the nominal [-1, 1].
- lstm, cfc: the state is a (gated) tanh: |x| < 1.
- eec, mixed: gap junctions pull a neuron toward its presynaptic inputs, which are unbounded head
  features; there is no invariant interval, and the nominal [-1, 1] (the other cells' scale) is used.
"""
from __future__ import annotations

import numpy as np
import torch

from synbench.errors import UserError

#: cells whose state has no invariant interval: the nominal one is used
NOMINAL = ("eec", "mixed")


def _hull_ltc(cell) -> tuple[np.ndarray, np.ndarray]:
    vleak = cell.vleak.detach().double().numpy()
    lo, hi = np.minimum(vleak, 0.0), np.maximum(vleak, 0.0)
    for erev, mask in ((cell.erev, cell.mask), (cell.sensory_erev, cell.sensory_mask)):
        e, m = erev.detach().double().numpy(), mask.detach().numpy() > 0
        lo = np.minimum(lo, np.where(m, e, np.inf).min(axis=0))
        hi = np.maximum(hi, np.where(m, e, -np.inf).max(axis=0))
    return lo, hi


def _lrc(cell) -> tuple[np.ndarray, np.ndarray]:
    vl, dt = cell.vleak.detach().abs().double().numpy(), float(cell.dt)
    if cell.forget_gate:
        k = 2.0 if cell.update_rule == "hybrid" else (max(2.0, dt / (2.0 - dt)) if dt < 2 else np.inf)
        r = k * vl
    else:
        tau = cell.pos(cell.tau).detach().double().numpy()
        with np.errstate(divide="ignore"):
            r = np.where(dt * tau < 2, vl * np.maximum(1.0 / tau, dt / (2.0 - dt * tau)), np.inf)
    r = np.where(np.isfinite(r), r, 1.0)       # no invariant interval: the nominal one
    return -r, r


@torch.no_grad()
def state_bound(net) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) float64 (neurons,): every neuron's state stays in [lo, hi] (see the module docstring)."""
    name, cell, m = net.name, net.cell, int(net.neurons)
    if name == "ltc":
        lo, hi = _hull_ltc(cell)
    elif name == "ctrnn":
        tau = torch.nn.functional.softplus(cell.tau).double().numpy()
        lo, hi = -tau, tau
    elif name in ("sltc", "sctrnn"):
        r = 2.0 * cell.vleak.detach().abs().double().numpy()
        lo, hi = -r, r
    elif name == "lrc":
        lo, hi = _lrc(cell)
    elif name in ("lstm", "cfc") or name in NOMINAL:
        lo, hi = -np.ones(m), np.ones(m)
    else:
        raise UserError(f"model {name!r} has no state bound (add it to synbench/neurons/bounds.py)")
    clip = float(getattr(net, "state_clip", 0.0) or 0.0)
    if clip > 0:
        lo, hi = np.maximum(lo, -clip), np.minimum(hi, clip)
    return lo, hi


def motor_bound(net) -> tuple[float, float]:
    """(lo, hi) of the first motor neuron's state (the policy's output neuron)."""
    lo, hi = state_bound(net)
    return float(lo[0]), float(hi[0])
