"""Baselines beside the synapse models (docs/science.md §1): ``cfc`` (closed form, Hasani 2022) and a dense ``lstm``.

Both are discrete-time cells: :meth:`update` replaces the ODE solver. Shapes as in synbench.neurons.cells.
"""
from __future__ import annotations

import math
from typing import Any

import torch

from synbench.neurons.cells import CELLS, Cell, _cfg
from synbench.neurons.wirings import Wiring


@CELLS.register("cfc")
class CfC(Cell):
    """Closed-form continuous-time cell (Hasani 2022, ncps "default" mode, no backbone), masked by the wiring:
    x' = T(z1) (1 - S(z_a t + z_b)) + S(z_a t + z_b) T(z2), z_k = sum_j W^k_ji y_j + b^k_i, t = elapsed time (1)."""

    per_synapse, per_neuron = 4, 4
    discrete = True
    default_solver = None
    HEADS = ("ff1", "ff2", "time_a", "time_b")

    def __init__(self, wiring: Wiring, cfg: Any, generator: torch.Generator):
        super().__init__(wiring, cfg, generator)
        m, n = self.neurons, self.sensory
        a = math.sqrt(6.0 / (2 * m + n))   # xavier-uniform on the (n + m) -> m map, as ncps
        self._uniform("W", (m, 4 * m), -a, a)
        self._uniform("sensory_W", (n, 4 * m), -a, a)
        self._const("b", torch.zeros(4 * m))
        self.elapsed = float(_cfg(cfg, "elapsed_time", 1.0))

    def pre(self, u):
        return (u @ (self.sensory_W * self.sensory_mask.repeat(1, 4)) + self.b,)

    def update(self, x, pre_t):
        z = x @ (self.W * self.mask.repeat(1, 4)) + pre_t[0]
        z1, z2, za, zb = z.chunk(4, dim=-1)
        gate = torch.sigmoid(za * self.elapsed + zb)
        return torch.tanh(z1) * (1.0 - gate) + gate * torch.tanh(z2)


@CELLS.register("lstm")
class LSTM(Cell):
    """Dense LSTM baseline (ignores the wiring's sparsity). State [h, c] (B, 2m); every neuron's state = h."""

    per_synapse, per_neuron = 4, 4
    discrete = True
    default_solver = None

    def __init__(self, wiring: Wiring, cfg: Any, generator: torch.Generator):
        super().__init__(wiring, cfg, generator)
        m, n = self.neurons, self.sensory
        a = 1.0 / math.sqrt(m)   # torch.nn.LSTM's init range
        self._uniform("W", (m, 4 * m), -a, a)
        self._uniform("sensory_W", (n, 4 * m), -a, a)
        self._uniform("b", (4 * m,), -a, a)
        with torch.no_grad():   # forget-gate bias 1: remember by default
            self.b[m:2 * m] += 1.0

    def count_synapses(self, wiring: Wiring) -> int:
        return (self.neurons + self.sensory) * self.neurons

    def pre(self, u):
        return (u @ self.sensory_W + self.b,)

    def update(self, state, pre_t):
        m = self.neurons
        h, c = state[:, :m], state[:, m:]
        i, f, g, o = (pre_t[0] + h @ self.W).chunk(4, dim=-1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        return torch.cat([torch.sigmoid(o) * torch.tanh(c), c], dim=-1)
