"""Neurons wing: synapse models (cells), ODE solvers, wirings and the sequence runner (docs/science.md §1-§2).

    from synbench.neurons import build_network, build_wiring, CELLS, WIRINGS, SOLVERS
    net = build_network(cfg.model, cfg.wiring, size=19, sensory_size=64, output_size=1, seed=0)
    y, x, state = net(u)          # u (B, T, 64) -> y (B, T, 1), x (B, T, 19), state (B, 19)
    net.counts()                  # Table I: neurons, synapses, params (+ input/output map params)

CELLS is complete once this package is imported: the cell modules, cells (the synapse models) and
baselines (cfc, lstm) and lrc, built on cells.Cell, register their classes when imported here.
"""
from synbench.neurons import baselines, lrc  # noqa: F401  (register cfc, lstm; lrc)
from synbench.neurons.cells import CELLS
from synbench.neurons.network import Network, build_network
from synbench.neurons.solvers import SOLVERS
from synbench.neurons.wirings import WIRINGS, Wiring, build_wiring

__all__ = ["build_network", "build_wiring", "CELLS", "WIRINGS", "SOLVERS", "Network", "Wiring"]
