"""The liquid resistance-capacitance cell (LRC; Farsang, Neubauer, Grosu, arXiv 2403.08791), on a wiring.

Equations (docs/science.md §1.3, as the authors' ``classification/lrc_cell.py`` computes them); x~ the mapped
input (B, n), v the state (B, m), r_ji = S(sigma_ji (v_j - mu_ji)) and s_ki = S(sigma^s_ki (x~_k - mu^s_ki)):

    g_i = g_l,i + sum_j h_ji r_ji + sum_k h^s_ki s_ki
    f_i = g_l,i + sum_j w_ji r_ji + sum_k w^s_ki s_ki          (forget gate; without it: S(f_i) -> tau_i)
    v'_i = -S(f_i) v_i + v_l,i tanh(g_i)
    explicit: v <- v + eps v'        hybrid: v <- (v + eps v_l tanh g) / (1 + eps S(f))

per unfold, dt' = elapsed_time / ode_unfolds, with the elastance eps (B, m) from z = [x~, v] W_e + b_e:
``interp`` dt'; ``asymmetric`` S(z) dt'; ``symmetric`` (S(z + delta) - S(z - delta)) dt'.

The sensory terms are computed once per frame. On a wiring every synapse parameter (h, w, sigma, mu and
their sensory twins) acts only where the wiring has a synapse; the elastance map W_e too (its rows are the
sources [x~; v], its columns the targets), so that an NCP LRC has no information path its wiring lacks
(decision D36; the authors' matrices are dense, which is this with the fully connected wiring).
Positivity (g_l, w, w^s, tau, delta >= 0): ``model.constraint``, clamp after each step by default as the
authors' NonNeg constraint.
"""
from __future__ import annotations

import math
from typing import Any

import torch

from synbench.errors import UserError
from synbench.neurons.cells import CELLS, Cell, _cfg, _sig_act
from synbench.neurons.wirings import Wiring

ELASTANCES = ("interp", "asymmetric", "symmetric")
UPDATES = ("explicit", "hybrid")


def _orthogonal(shape: tuple[int, int], generator: torch.Generator) -> torch.Tensor:
    """A (semi-)orthogonal matrix of ``shape`` (Keras' Orthogonal initializer's distribution: the Q of a QR of a
    standard normal matrix, its columns' signs set by R's diagonal)."""
    rows, cols = shape
    a = torch.randn(max(rows, cols), min(rows, cols), generator=generator, dtype=torch.float64)
    q, r = torch.linalg.qr(a)
    q = q * torch.sign(torch.diagonal(r))
    return q if rows >= cols else q.T


@CELLS.register("lrc")
class LRC(Cell):
    """LRC (module docstring). State v (B, m); ``update`` advances one frame of ``ode_unfolds`` sub-steps."""

    discrete = True      # its own update: the elastance scales each sub-step, which no generic solver has
    default_solver = None

    def __init__(self, wiring: Wiring, cfg: Any, generator: torch.Generator):
        super().__init__(wiring, cfg, generator)
        m, n = self.neurons, self.sensory
        self.elastance = str(_cfg(cfg, "elastance", "interp"))
        self.forget_gate = bool(_cfg(cfg, "forget_gate", True))
        self.update_rule = str(_cfg(cfg, "update", "explicit"))
        self.unfolds = int(_cfg(cfg, "ode_unfolds", 3))
        self.dt = float(_cfg(cfg, "elapsed_time", 3.0)) / self.unfolds   # D39: 3 of the authors' dt 1 a frame
        if self.elastance not in ELASTANCES:
            raise UserError(f"model.elastance={self.elastance!r} is not valid; valid: {', '.join(ELASTANCES)}")
        if self.update_rule not in UPDATES:
            raise UserError(f"model.update={self.update_rule!r} is not valid; valid: {', '.join(UPDATES)}")
        if self.update_rule == "hybrid" and not self.forget_gate:
            raise UserError("model.update=hybrid needs model.forget_gate=true (the hybrid update divides by 1 + eps S(f))")
        self._conductance("gleak", (m,), 0.001, 1.0)
        self._uniform("vleak", (m,), -0.2, 0.2)
        for p, rows in (("", m), ("sensory_", n)):
            self._uniform(p + "sigma", (rows, m), 3.0, 8.0)
            self._uniform(p + "mu", (rows, m), 0.3, 0.8)
            self._const(p + "h", _orthogonal((rows, m), generator))
            if self.forget_gate:
                self._conductance(p + "w", (rows, m), 0.001, 1.0)
        positive = ["gleak"] + (["w", "sensory_w"] if self.forget_gate else ["tau"])
        if not self.forget_gate:
            self._conductance("tau", (m,), 1.0, 1.0)
        if self.elastance != "interp":
            a = math.sqrt(6.0 / (n + 2 * m))     # glorot-uniform on the (n + m) -> m map, as Keras' Dense
            self._uniform("elastance_w", (n + m, m), -a, a)
            self._const("elastance_b", torch.zeros(m))
            self.register_buffer("elastance_mask", torch.cat([self.sensory_mask, self.mask]), persistent=False)
        if self.elastance == "symmetric":
            self._conductance("delta", (m,), 1.0, 1.0)
            positive.append("delta")
        self.positive_names = tuple(positive)
        # Table I counts: sigma, mu, h (+ w) (+ W_e) per synapse; g_l, v_l (+ tau) (+ b_e) (+ delta) per neuron
        self.per_synapse = 3 + int(self.forget_gate) + int(self.elastance != "interp")
        self.per_neuron = 2 + int(not self.forget_gate) + int(self.elastance != "interp") + int(self.elastance == "symmetric")

    def pre(self, u: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """u (B, T, n) mapped input -> (H^s (B, T, m), W^s (B, T, m) or zeros, u): the sensory sums once per frame."""
        s = _sig_act(u, self.sensory_mu, self.sensory_sigma) * self.sensory_mask      # (B, T, n, m)
        hs = (s * self.sensory_h).sum(-2)
        ws = (s * self.pos(self.sensory_w)).sum(-2) if self.forget_gate else torch.zeros_like(hs)
        gl = self.pos(self.gleak)
        self._eff = {"h": self.h * self.mask, "gl": gl}
        if self.forget_gate:
            self._eff["w"] = self.pos(self.w) * self.mask
        else:
            self._eff["rate"] = self.pos(self.tau)
        if self.elastance != "interp":
            self._eff["we"] = self.elastance_w * self.elastance_mask
        return hs + gl, ws + gl, u

    def _eps(self, u: torch.Tensor, v: torch.Tensor) -> torch.Tensor | float:
        """The elastance (B, m) (or the scalar dt' for interp) at input u (B, n) and state v (B, m)."""
        if self.elastance == "interp":
            return self.dt
        z = torch.cat([u, v], dim=-1) @ self._eff["we"] + self.elastance_b
        if self.elastance == "asymmetric":
            return torch.sigmoid(z) * self.dt
        d = self.pos(self.delta)
        return (torch.sigmoid(z + d) - torch.sigmoid(z - d)) * self.dt

    def update(self, v: torch.Tensor, pre_t: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """v (B, m), pre_t (g's and f's state-free parts (B, m), mapped input (B, n)) -> v after one frame."""
        g0, f0, u = pre_t
        e = self._eff
        for _ in range(self.unfolds):
            eps = self._eps(u, v)
            r = _sig_act(v, self.mu, self.sigma)                                   # (B, m, m)
            drive = self.vleak * torch.tanh(g0 + (r * e["h"]).sum(1))
            decay = torch.sigmoid(f0 + (r * e["w"]).sum(1)) if self.forget_gate else e["rate"]
            if self.update_rule == "hybrid":
                v = (v + eps * drive) / (1.0 + eps * decay)
            else:
                v = v + eps * (drive - decay * v)
        return v
