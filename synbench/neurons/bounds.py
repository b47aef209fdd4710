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
