"""Synapse models (docs/science.md §1), each on a wiring's mask, with the solver kept outside the cell.

Shapes: m neurons, n sensory features, B batch, T steps. Sources are y = [x, u].
A continuous-time cell writes its ODE in conductance form,

    cap_i * dx_i/dt = num_i(x, u) - den_i(x, u) * x_i,

and returns ``(num, den, cap)`` from :meth:`parts` so that every solver (fused semi-implicit, euler,
rk4) works on every cell. Terms that depend only on u are computed once for the whole sequence by
:meth:`pre` (B, T, ...) -> tuple of (B, T, m) tensors, so the per-step work is the recurrent part only.
Discrete cells (cfc, lstm) implement :meth:`update` instead.

Per-synapse parameters are stored dense, recurrent (m, m) and sensory (n, m) with rows = source and
columns = target (ncps layout, so its parameters can be copied in); a fixed mask from the wiring zeroes
absent synapses, so they get neither effect nor gradient. Counts come from the wiring (Table I).
"""
from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from synbench.errors import UserError
from synbench.neurons.wirings import Wiring
from synbench.registry import Registry

CELLS: Registry = Registry("model")
CONSTRAINTS = ("softplus", "clamp")


def _cfg(cfg: Any, key: str, default: Any) -> Any:
    v = cfg.get(key, default) if hasattr(cfg, "get") else default
    return default if v is None else v


class Cell(nn.Module):
    """Base: parameters on a wiring; positivity by softplus (at run time) or by clamping (after a step)."""

    per_synapse = 0      # trainable scalars per synapse (Table I)
    per_neuron = 0       # trainable scalars per neuron (Table I)
    discrete = False     # True: update() replaces the ODE solver
    positive_names: tuple[str, ...] = ()   # parameters kept >= 0 (softplus or clamp)
    default_solver = "euler"

    def __init__(self, wiring: Wiring, cfg: Any, generator: torch.Generator):
        super().__init__()
        self.neurons, self.sensory = wiring.neurons, wiring.sensory
        self.constraint = str(_cfg(cfg, "constraint", "softplus"))
        if self.constraint not in CONSTRAINTS:
            raise UserError(f"model.constraint={self.constraint!r} is not valid; valid: {', '.join(CONSTRAINTS)}")
        self._gen = generator
        adj = torch.as_tensor(wiring.adjacency, dtype=torch.float32)
        # masks/polarity are rebuilt from the wiring (seed), never loaded from a state dict
        self.register_buffer("mask", adj[: self.neurons].abs(), persistent=False)
        self.register_buffer("sensory_mask", adj[self.neurons:].abs(), persistent=False)
        self.register_buffer("polarity", adj[: self.neurons], persistent=False)
        self.register_buffer("sensory_polarity", adj[self.neurons:], persistent=False)

    # -------------------------------------------------------------------------------- helpers
    def _uniform(self, name: str, shape: tuple[int, ...], lo: float, hi: float) -> None:
        t = torch.rand(shape, generator=self._gen, dtype=torch.float64) * (hi - lo) + lo
        self.register_parameter(name, nn.Parameter(t.float()))

    def _conductance(self, name: str, shape: tuple[int, ...], lo: float, hi: float,
                     fan_in: torch.Tensor | None = None) -> None:
        """A conductance whose *effective* value pos(p) starts U[lo, hi] (divided by the target's
        ``fan_in``, shape (shape[-1],), when given): stored as softplus^-1 of it in softplus mode."""
        c = torch.rand(shape, generator=self._gen, dtype=torch.float64) * (hi - lo) + lo
        if fan_in is not None:
            c = c / fan_in.clamp(min=1).double()
        raw = torch.log(torch.expm1(c)) if self.constraint == "softplus" else c
        self.register_parameter(name, nn.Parameter(raw.float()))

    def _const(self, name: str, value: torch.Tensor) -> None:
        self.register_parameter(name, nn.Parameter(value.float().clone()))

    def pos(self, p: torch.Tensor) -> torch.Tensor:
        return F.softplus(p) if self.constraint == "softplus" else p

    @torch.no_grad()
    def apply_constraints(self) -> None:
        """Clamp mode: project positive parameters onto >= 0 (ncps's ReLU); call after each optimiser step."""
        if self.constraint == "clamp":
            for name in self.positive_names:
                getattr(self, name).clamp_(min=0.0)

    def count_synapses(self, wiring: Wiring) -> int:
        return wiring.synapses

    def fan_in(self) -> torch.Tensor:
        """(m,) float: sources (neurons and sensory features) that reach each neuron."""
        return self.mask.sum(0) + self.sensory_mask.sum(0)

    # ------------------------------------------------------------------------------ interface
    def pre(self, u: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """u (B, T, n) mapped input -> per-neuron input terms, each (B, T, m) (or (B, T, k*m)).

        Also stores in ``self._eff`` the state-independent parameter products :meth:`parts` uses, so they
        are built once per sequence (in the same autograd graph) rather than once per unfold."""
        raise NotImplementedError

    def parts(self, x: torch.Tensor, pre_t: tuple[torch.Tensor, ...]):
        """x (B, m), pre_t terms (B, m) -> (num (B, m), den (B, m), cap (m,) or scalar)."""
        raise NotImplementedError


def _sig_act(v: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """S(sigma_ji (v_j - mu_ji)): v (..., J) -> (..., J, I)."""
    return torch.sigmoid(sigma * (v.unsqueeze(-1) - mu))


@CELLS.register("ltc")
class LTC(Cell):
    """Liquid time-constant cell (paper eq. 5): C x_i' = g_l(e_l - x_i) + sum_j w_ji S(sigma_ji(y_j - mu_ji)) (E_ji - x_i).

    Parameter names and init ranges are ncps's (docs/references.md); E starts at the wiring polarity (+-1).
    """

    per_synapse, per_neuron = 4, 3
    positive_names = ("w", "sensory_w", "gleak", "cm")
    default_solver = "fused"

    def __init__(self, wiring: Wiring, cfg: Any, generator: torch.Generator):
        super().__init__(wiring, cfg, generator)
        m, n = self.neurons, self.sensory
        self._uniform("gleak", (m,), 0.001, 1.0)
        self._uniform("vleak", (m,), -0.2, 0.2)
        self._uniform("cm", (m,), 0.4, 0.6)
        self._uniform("sigma", (m, m), 3.0, 8.0)
        self._uniform("mu", (m, m), 0.3, 0.8)
        self._uniform("w", (m, m), 0.001, 1.0)
        self._const("erev", self.polarity)
        self._uniform("sensory_sigma", (n, m), 3.0, 8.0)
        self._uniform("sensory_mu", (n, m), 0.3, 0.8)
        self._uniform("sensory_w", (n, m), 0.001, 1.0)
        self._const("sensory_erev", self.sensory_polarity)

    def pre(self, u):
        a = self.pos(self.sensory_w) * self.sensory_mask * _sig_act(u, self.sensory_mu, self.sensory_sigma)
        # state-independent factors, built once per sequence instead of once per unfold
        wm = self.pos(self.w) * self.mask
        gl = self.pos(self.gleak)
        self._eff = {"wm": wm, "wme": wm * self.erev, "gl": gl, "leak": gl * self.vleak, "cm": self.pos(self.cm)}
        return (a * self.sensory_erev).sum(-2), a.sum(-2)         # (B, T, m) each

    def parts(self, x, pre_t):
        e = self._eff
        s = _sig_act(x, self.mu, self.sigma)                      # (B, m, m)
        num = e["leak"] + (s * e["wme"]).sum(1) + pre_t[0]
        den = e["gl"] + (s * e["wm"]).sum(1) + pre_t[1]
        return num, den, e["cm"]


@CELLS.register("mixed")
class Mixed(LTC):
    """Chemical synapses plus Ohmic gap junctions on the same wiring: the LTC right-hand side plus
    sum_j g_ji (y_j - x_i), g >= 0. The gap term is linear in x_i, so the fused solver stays exact in form."""

    per_synapse, per_neuron = 5, 3
    positive_names = LTC.positive_names + ("gap", "sensory_gap")

    def __init__(self, wiring: Wiring, cfg: Any, generator: torch.Generator):
        super().__init__(wiring, cfg, generator)
        lo, hi = _cfg(cfg, "gap_init", [0.001, 0.1])
        self._uniform("gap", (self.neurons, self.neurons), lo, hi)
        self._uniform("sensory_gap", (self.sensory, self.neurons), lo, hi)

    def pre(self, u):
        num, den = super().pre(u)
        g = self.pos(self.sensory_gap) * self.sensory_mask
        gap = self.pos(self.gap) * self.mask
        self._eff["gap"] = gap
        # sum_j g_ji over all sources is state-independent: fold it into the sensory denominator term
        return num + u @ g, den + g.sum(0) + gap.sum(0)

    def parts(self, x, pre_t):
        num, den, cap = super().parts(x, pre_t)
        return num + x @ self._eff["gap"], den, cap


@CELLS.register("eec")
class EEC(Cell):
    """Plain electrical synapses (paper eq. 2): x_i' = g_l(e_l - x_i) + sum_j g_ji (y_j - x_i), g >= 0. Linear in (x, u)."""

    per_synapse, per_neuron = 1, 2
    positive_names = ("g", "sensory_g", "gleak")
    default_solver = "fused"

    def __init__(self, wiring: Wiring, cfg: Any, generator: torch.Generator):
        super().__init__(wiring, cfg, generator)
        m, n = self.neurons, self.sensory
        lo, hi = _cfg(cfg, "gap_init", [0.001, 0.1])
        self._uniform("gleak", (m,), 0.001, 1.0)
        self._uniform("vleak", (m,), -0.2, 0.2)
        self._uniform("g", (m, m), lo, hi)
        self._uniform("sensory_g", (n, m), lo, hi)

    def pre(self, u):
        g = self.pos(self.sensory_g) * self.sensory_mask
        gm = self.pos(self.g) * self.mask
        gl = self.pos(self.gleak)
        self._eff = {"g": gm}
        # every term but x @ g is state-independent: leak and conductance sums go into the per-step terms
        return gl * self.vleak + u @ g, (gl + gm.sum(0) + g.sum(0)).expand(u.shape[:-1] + (self.neurons,))

    def parts(self, x, pre_t):
        return x @ self._eff["g"] + pre_t[0], pre_t[1], 1.0


def _symmetric_init(cell: Cell, name: str, shape: tuple[int, ...], fan_in: torch.Tensor) -> None:
    """Weight ~ U[-a, a], a = sqrt(3 / fan_in): zero mean and unit variance of the summed input.

    Electrical weights have no reversal potential, so the wiring's polarity (ncps draws it for
    chemical synapses: 2/3 excitatory in fully/random) does not set their sign; a biased sign would
    start every tanh of a fully-connected CT-RNN saturated (docs/decisions-fidelity.md)."""
    u = torch.rand(shape, generator=cell._gen, dtype=torch.float64) * 2.0 - 1.0
    cell._const(name, u * torch.sqrt(3.0 / fan_in.clamp(min=1).double()))


@CELLS.register("ctrnn")
class CTRNN(Cell):
    """Electrical CT-RNN (2020 NCP baseline): x_i' = -x_i / tau_i + tanh(sum_j W_ji y_j + b_i), tau = softplus(raw) > 0."""

    per_synapse, per_neuron = 1, 2
    default_solver = "euler"

    def __init__(self, wiring: Wiring, cfg: Any, generator: torch.Generator):
        super().__init__(wiring, cfg, generator)
        fan_in = self.fan_in()
        _symmetric_init(self, "W", tuple(self.polarity.shape), fan_in)
        _symmetric_init(self, "sensory_W", tuple(self.sensory_polarity.shape), fan_in)
        self._const("b", torch.zeros(self.neurons))
        # tau stays softplus in both constraint modes: tau = 0 would divide by zero
        self._const("tau", torch.full((self.neurons,), math.log(math.e - 1.0)))   # softplus^-1(1): tau = 1

    def pre(self, u):
        self._eff = {"W": self.W * self.mask, "rate": 1.0 / F.softplus(self.tau)}   # once per sequence
        return (u @ (self.sensory_W * self.sensory_mask) + self.b,)

    def parts(self, x, pre_t):
        return torch.tanh(x @ self._eff["W"] + pre_t[0]), self._eff["rate"], 1.0


class Saturated(Cell):
    """x_i' = -S(f_i) x_i + T(g_i) e_l,i; subclasses give f, g. saturated_euler uses f, g directly.

    Conductances (paper: in [0, 1]) are kept >= 0 by ``constraint``; their effective values start
    g_l ~ U[0.001, 1] and g_ji ~ U[0.001, 1] / fan_in_i, so that f_i = g_l + sum_j g_ji <= 2 and S(f_i)
    does not start saturated (with 32-83 inputs of order 1 it is 1 to float64 precision: no gradient).
    """

    default_solver = "euler"

    def saturated(self, x, pre_t):
        raise NotImplementedError

    def parts(self, x, pre_t):
        f, g, el = self.saturated(x, pre_t)
        return torch.tanh(g) * el, torch.sigmoid(f), 1.0


@CELLS.register("sctrnn")
class SCTRNN(Saturated):
    """Saturated electrical (paper eq. 4): x_i' = -S(g_l + sum_j g_ji) x_i + T(g_l + sum_j h_ji y_j) e_l,i.

    g, g_l are conductances (see :class:`Saturated`); h = g / e_l is signed (sign from the wiring), e_l free.
    """

    per_synapse, per_neuron = 2, 2
    positive_names = ("g", "sensory_g", "gleak")

    def __init__(self, wiring: Wiring, cfg: Any, generator: torch.Generator):
        super().__init__(wiring, cfg, generator)
        m, n, fan_in = self.neurons, self.sensory, self.fan_in()
        self._conductance("gleak", (m,), 0.001, 1.0)
        self._uniform("vleak", (m,), -1.0, 1.0)
        self._conductance("g", (m, m), 0.001, 1.0, fan_in)
        self._conductance("sensory_g", (n, m), 0.001, 1.0, fan_in)
        _symmetric_init(self, "h", tuple(self.polarity.shape), fan_in)
        _symmetric_init(self, "sensory_h", tuple(self.sensory_polarity.shape), fan_in)

    def pre(self, u):
        gl = self.pos(self.gleak)
        # sum_j g_ji does not depend on the state: it is one constant per neuron
        gsum = (self.pos(self.g) * self.mask).sum(0) + (self.pos(self.sensory_g) * self.sensory_mask).sum(0)
        self._eff = {"h": self.h * self.mask}
        return (gl + u @ (self.sensory_h * self.sensory_mask),
                (gl + gsum).expand(u.shape[:-1] + (self.neurons,)))

    def saturated(self, x, pre_t):
        return pre_t[1], x @ self._eff["h"] + pre_t[0], self.vleak


@CELLS.register("sltc")
class SLTC(Saturated):
    """Saturated chemical (paper eq. 6): f_i = g_l + sum w_ji S_ji, g_i = g_l + sum h_ji S_ji, S_ji = S(sigma_ji(y_j - mu_ji)).

    w (the paper's g_ji) and g_l are conductances (see :class:`Saturated`); h is signed, e_l free.
    """

    per_synapse, per_neuron = 4, 2
    positive_names = ("w", "sensory_w", "gleak")

    def __init__(self, wiring: Wiring, cfg: Any, generator: torch.Generator):
        super().__init__(wiring, cfg, generator)
        m, n, fan_in = self.neurons, self.sensory, self.fan_in()
        for p, rows in (("", m), ("sensory_", n)):
            self._conductance(p + "w", (rows, m), 0.001, 1.0, fan_in)
            self._uniform(p + "sigma", (rows, m), 3.0, 8.0)
            self._uniform(p + "mu", (rows, m), 0.3, 0.8)
            pol = self.polarity if not p else self.sensory_polarity
            self._const(p + "h", pol.double() * torch.rand(pol.shape, generator=generator, dtype=torch.float64))
        self._conductance("gleak", (m,), 0.001, 1.0)
        self._uniform("vleak", (m,), -1.0, 1.0)

    def pre(self, u):
        s = _sig_act(u, self.sensory_mu, self.sensory_sigma) * self.sensory_mask
        gl = self.pos(self.gleak)
        self._eff = {"w": self.pos(self.w) * self.mask, "h": self.h * self.mask}
        return gl + (s * self.pos(self.sensory_w)).sum(-2), gl + (s * self.sensory_h).sum(-2)

    def saturated(self, x, pre_t):
        s = _sig_act(x, self.mu, self.sigma)
        return (s * self._eff["w"]).sum(1) + pre_t[0], (s * self._eff["h"]).sum(1) + pre_t[1], self.vleak
