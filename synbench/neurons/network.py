"""The sequence runner: affine input map -> cell + solver over time -> affine output map of the motor neurons.

``Network.forward(u)`` takes batch-first u (B, T, n) and returns (y (B, T, output), x (B, T, m) every
neuron's state after each frame, final state (B, state_size)). Input and output maps are elementwise
affine as in ncps (w_in = 1, b_in = 0; w_out = 1, b_out = 0 at init) and are counted apart from Table I.
"""
from __future__ import annotations

from typing import Any

import torch
from torch import nn

from synbench.errors import UserError
from synbench.neurons.cells import CELLS, Cell, _cfg
from synbench.neurons.solvers import SOLVERS
from synbench.neurons.wirings import Wiring, build_wiring


class Network(nn.Module):
    """A cell on a wiring, its solver, and the input/output maps. See the module docstring for shapes."""

    def __init__(self, cell: Cell, wiring: Wiring, model_cfg: Any, output_size: int = 1):
        super().__init__()
        self.cell, self.wiring = cell, wiring
        self.name = str(_cfg(model_cfg, "name", type(cell).__name__.lower()))
        self.neurons, self.sensory = wiring.neurons, wiring.sensory
        self.layers = wiring.layers
        if output_size != wiring.motor:
            raise UserError(f"output_size={output_size} but wiring {wiring.name} has {wiring.motor} motor neurons "
                            f"(set the wiring's motor count)")
        self.output_size = int(output_size)
        self.state_size = 2 * self.neurons if self.name == "lstm" else self.neurons
        solver = _cfg(model_cfg, "solver", cell.default_solver)
        if cell.discrete:
            self.solver_name, self.solver = None, None
        else:
            self.solver_name, self.solver = str(solver), SOLVERS.get(str(solver))
            if self.solver_name == "saturated_euler" and not hasattr(cell, "saturated"):
                SOLVERS.get("saturated_euler")(cell, None, None, 1.0, 0)   # raises the one-line UserError
        self.unfolds = int(_cfg(model_cfg, "ode_unfolds", 6))
        self.elapsed = float(_cfg(model_cfg, "elapsed_time", 1.0))
        self.state_clip = float(_cfg(model_cfg, "state_clip", 0.0))
        self.epsilon = float(_cfg(model_cfg, "epsilon", 1e-8))
        self.fast = bool(_cfg(model_cfg, "fast", True))
        if self.unfolds < 1:
            raise UserError(f"model.ode_unfolds={self.unfolds} must be >= 1")
        self.input_w = nn.Parameter(torch.ones(self.sensory))
        self.input_b = nn.Parameter(torch.zeros(self.sensory))
        self.output_w = nn.Parameter(torch.ones(self.output_size))
        self.output_b = nn.Parameter(torch.zeros(self.output_size))

    # ------------------------------------------------------------------------------------ api
    def initial_state(self, batch: int, device=None, dtype=None) -> torch.Tensor:
        """Zeros (B, state_size)."""
        p = self.input_w
        return torch.zeros(batch, self.state_size, device=device or p.device, dtype=dtype or p.dtype)

    def forward(self, u: torch.Tensor, state: torch.Tensor | None = None):
        """u (B, T, n) -> y (B, T, output_size), x (B, T, neurons), final state (B, state_size)."""
        if u.dim() != 3 or u.shape[-1] != self.sensory:
            raise ValueError(f"expected input (B, T, {self.sensory}), got {tuple(u.shape)}")
        B, T, _ = u.shape
        if state is None:
            state = self.initial_state(B, u.device, u.dtype)
        u = u * self.input_w + self.input_b
        xs = self._fast_sequence(u, state)
        if xs is None:
            xs = self._sequence(u, state)
        states = xs
        x = xs[..., : self.neurons]
        y = x[..., : self.output_size] * self.output_w + self.output_b
        return y, x, states[:, -1]

    def step(self, u_t: torch.Tensor, state: torch.Tensor | None = None):
        """u_t (B, n) -> y (B, output_size), x (B, neurons), new state (B, state_size)."""
        y, x, s = self.forward(u_t.unsqueeze(1), state)
        return y[:, 0], x[:, 0], s

    def _sequence(self, u: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        pre = self.cell.pre(u)                                   # tuple of (B, T, m)
        dt = self.elapsed / self.unfolds
        out = []
        for t in range(u.shape[1]):
            pre_t = tuple(p[:, t] for p in pre)
            if self.solver is None:
                state = self.cell.update(state, pre_t)
            else:
                state = self.solver(self.cell, state, pre_t, dt, self.unfolds, self.state_clip, self.epsilon)
            out.append(state)
        return torch.stack(out, dim=1)                           # (B, T, state_size)

    def _fast_sequence(self, u: torch.Tensor, state: torch.Tensor) -> torch.Tensor | None:
        """A fused sequence kernel (synbench.neurons.fast_math.KERNELS, where synbench.neurons.fast and fast_dense
        register theirs) for this cell and solver, if one applies
        (CPU, numba installed, ``model.fast``; a state clip only where the kernel takes it, never while
        torch.export traces, e.g. for ONNX: a numba call is opaque to it); None -> the generic torch path, the reference."""
        if not (self.fast and u.device.type == "cpu") or torch.compiler.is_exporting():
            return None
        from synbench.neurons import fast, fast_dense, fast_lrc  # noqa: F401 - importing them registers their kernels
        from synbench.neurons.fast_math import KERNELS, available
        kernel = KERNELS.get((self.name, self.solver_name))
        if kernel is None or not available() or (self.state_clip and not getattr(kernel, "clips", False)):
            return None
        clip = {"clip": self.state_clip} if self.state_clip else {}   # only kernels marked ``clips`` take it
        return kernel(self.cell, u, state, self.elapsed / self.unfolds, self.unfolds, self.epsilon, **clip)

    # --------------------------------------------------------------------------------- counts
    def counts(self) -> dict:
        """Table I counts from the wiring, plus the affine maps counted separately."""
        syn = self.cell.count_synapses(self.wiring)
        return {
            "neurons": self.neurons,
            "synapses": syn,
            "params": self.cell.per_synapse * syn + self.cell.per_neuron * self.neurons,
            "input_map_params": 2 * self.sensory,
            "output_map_params": 2 * self.output_size,
        }

    def apply_constraints(self) -> None:
        """Clamp mode: project positive parameters onto >= 0 after each optimiser step; no-op otherwise."""
        self.cell.apply_constraints()


def build_network(model_cfg: Any, wiring_cfg: Any, size: int, sensory_size: int = 64, output_size: int = 1,
                  seed: int = 0) -> Network:
    """Build the cell named by ``model_cfg.name`` on the wiring ``wiring_cfg.name`` (both from Hydra groups)."""
    name = str(_cfg(model_cfg, "name", None))
    cls = CELLS.get(name)
    wiring = build_wiring(wiring_cfg, size, sensory_size, seed)
    # a generator of its own: the same seed gives the same parameters whatever else used the global RNG
    gen = torch.Generator().manual_seed(int(seed) + 1_000_003)
    return Network(cls(wiring, model_cfg, gen), wiring, model_cfg, output_size)
