"""Wirings: which synapses exist and their polarity (docs/science.md §2).

A :class:`Wiring` holds one signed adjacency matrix over sources ``y = [x, u]`` (the ``neurons`` state
entries first, then the ``sensory`` features) and target neurons:
``adjacency[j, i]`` in {-1, 0, +1} is the synapse j -> i (+1 excitatory, -1 inhibitory).
Neuron order puts the motor neurons first (they are the first state entries, the policy's output).

Everything is drawn from ``numpy.random.RandomState(seed)`` so that the same seed gives the same
adjacency whichever cell is put on it (a 2x2 comparison changes one factor at a time).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
import pandas as pd

from synbench.errors import UserError
from synbench.registry import Registry

WIRINGS: Registry = Registry("wiring")


@dataclass
class Wiring:
    """A signed synapse mask.

    adjacency: int8 (neurons + sensory, neurons); rows are sources [x_0..x_{m-1}, u_0..u_{n-1}].
    layers: neuron indices per layer, ordered input side -> output side, ending with "motor".
    """

    name: str
    neurons: int
    sensory: int
    adjacency: np.ndarray
    layers: dict[str, list[int]]
    seed: int = 0
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def motor(self) -> int:
        return len(self.layers["motor"])

    @property
    def recurrent(self) -> np.ndarray:
        """(neurons, neurons) int8 block: neuron -> neuron synapses."""
        return self.adjacency[: self.neurons]

    @property
    def sensory_block(self) -> np.ndarray:
        """(sensory, neurons) int8 block: sensory feature -> neuron synapses."""
        return self.adjacency[self.neurons:]

    @property
    def synapses(self) -> int:
        """Number of synapses (non-zero adjacency entries), the paper's Table I count."""
        return int(np.count_nonzero(self.adjacency))

    def layer_of(self, neuron: int) -> str:
        for name, idx in self.layers.items():
            if neuron in idx:
                return name
        raise IndexError(neuron)

    def to_frame(self) -> pd.DataFrame:
        """One row per synapse: src, dst (indices), src_kind (neuron|sensory), src_index, src_layer,
        dst_layer, polarity (+1/-1)."""
        j, i = np.nonzero(self.adjacency)
        is_sensory = j >= self.neurons
        return pd.DataFrame({
            "src": j.astype(np.int32),
            "dst": i.astype(np.int32),
            "src_kind": np.where(is_sensory, "sensory", "neuron"),
            "src_index": np.where(is_sensory, j - self.neurons, j).astype(np.int32),
            "src_layer": ["sensory" if s else self.layer_of(int(k)) for s, k in zip(is_sensory, j)],
            "dst_layer": [self.layer_of(int(k)) for k in i],
            "polarity": self.adjacency[j, i].astype(np.int8),
        })

    def meta(self) -> dict:
        return {"wiring": self.name, "neurons": self.neurons, "sensory": self.sensory, "seed": self.seed,
                "synapses": self.synapses, "layers": self.layers, "params": self.params}


def _get(cfg: Any, key: str, default: Any = None) -> Any:
    if cfg is None:
        return default
    if isinstance(cfg, Mapping):
        return cfg.get(key, default)
    return cfg.get(key, default) if hasattr(cfg, "get") else getattr(cfg, key, default)


#: polarity pools drawn from uniformly, as ncps does: its NCP draws choice([-1, 1]) (1/2 excitatory),
#: its FullyConnected and Random draw choice([-1, 1, 1]) (2/3 excitatory)
NCP_POLARITIES = np.array([-1, 1], dtype=np.int8)
DENSE_POLARITIES = np.array([-1, 1, 1], dtype=np.int8)


def _polarity(rng: np.random.RandomState, n: int, pool: np.ndarray = NCP_POLARITIES) -> np.ndarray:
    """(n,) int8 polarities drawn uniformly from ``pool`` (NCP_POLARITIES or DENSE_POLARITIES)."""
    return rng.choice(pool, size=n)


def _connect_fanout(rng: np.random.RandomState, n_src: int, n_dst: int, fanout: int) -> np.ndarray:
    """(n_src, n_dst) bool: each source feeds exactly ``fanout`` distinct targets, every target at least one.

    ncps adds extra synapses for targets left unreachable, which makes the count depend on the seed;
    here an unreachable target instead takes over one synapse of a target that has several, so every
    source keeps its fan-out and the total is always n_src * fanout.
    """
    if not 1 <= fanout <= n_dst:
        raise UserError(f"wiring: fan-out {fanout} must be between 1 and {n_dst} (targets)")
    if n_src * fanout < n_dst:
        raise UserError(f"wiring: {n_src} sources x fan-out {fanout} cannot reach all {n_dst} targets")
    m = np.zeros((n_src, n_dst), dtype=bool)
    for s in range(n_src):
        m[s, rng.choice(n_dst, size=fanout, replace=False)] = True
    for t in np.flatnonzero(~m.any(axis=0)):
        fanin = m.sum(axis=0)
        # sources that feed an over-served target and not yet t
        cand = [(s, d) for s in range(n_src) for d in np.flatnonzero(m[s]) if fanin[d] > 1 and not m[s, t]]
        s, d = cand[rng.randint(len(cand))]
        m[s, d], m[s, t] = False, True
    return m


def _connect_fanin(rng: np.random.RandomState, n_src: int, n_dst: int, fanin: int) -> np.ndarray:
    """(n_src, n_dst) bool: each target gets exactly ``fanin`` distinct sources."""
    if not 1 <= fanin <= n_src:
        raise UserError(f"wiring: motor fan-in {fanin} must be between 1 and {n_src} (command neurons)")
    m = np.zeros((n_src, n_dst), dtype=bool)
    for t in range(n_dst):
        m[rng.choice(n_src, size=fanin, replace=False), t] = True
    return m


# ------------------------------------------------------------------------------------- ncp
NCP_KEYS = ("inter", "command", "motor", "sensory_fanout", "inter_fanout", "recurrent_command", "motor_fanin")
#: docs/science.md §2 presets, used when the wiring config has no ``presets`` (e.g. a plain {"name": "ncp"} dict);
#: conf/wiring/ncp.yaml carries the same values
DEFAULT_PRESETS = {
    19: dict(inter=12, command=6, motor=1, sensory_fanout=6, inter_fanout=4, recurrent_command=6, motor_fanin=6),
    64: dict(inter=42, command=21, motor=1, sensory_fanout=20, inter_fanout=9, recurrent_command=21, motor_fanin=21),
}


def _ncp_preset(cfg: Any, size: int) -> dict:
    presets = _get(cfg, "presets", None) or DEFAULT_PRESETS
    keys = {str(k): k for k in presets}
    if str(size) not in keys:
        raise UserError(f"wiring ncp: no preset for size={size}; valid sizes: {', '.join(sorted(keys, key=int))}")
    p = {k: int(v) for k, v in dict(presets[keys[str(size)]]).items()}
    missing = [k for k in NCP_KEYS if k not in p]
    if missing:
        raise UserError(f"wiring ncp: preset {size} lacks keys {missing}")
    if p["inter"] + p["command"] + p["motor"] != size:
        raise UserError(f"wiring ncp: preset {size}: inter+command+motor = "
                        f"{p['inter'] + p['command'] + p['motor']} != size {size}")
    return p


@WIRINGS.register("ncp")
def ncp(cfg: Any, size: int, sensory: int, seed: int) -> Wiring:
    """Neural Circuit Policy: sensory -> inter -> command (recurrent) -> motor.

    Neuron indices: motor [0, M), command [M, M+C), inter [M+C, size) (ncps order).
    Recurrent command synapses are drawn *without* replacement, so the count never depends on the seed.
    """
    p = _ncp_preset(cfg, size)
    n_i, n_c, n_m = p["inter"], p["command"], p["motor"]
    motor = list(range(n_m))
    command = list(range(n_m, n_m + n_c))
    inter = list(range(n_m + n_c, size))
    rng = np.random.RandomState(seed)
    adj = np.zeros((size + sensory, size), dtype=np.int8)

    def put(rows: list[int], cols: list[int], mask: np.ndarray) -> None:
        j, i = np.nonzero(mask)
        adj[np.asarray(rows)[j], np.asarray(cols)[i]] = _polarity(rng, len(j))

    put([size + k for k in range(sensory)], inter, _connect_fanout(rng, sensory, n_i, p["sensory_fanout"]))
    put(inter, command, _connect_fanout(rng, n_i, n_c, p["inter_fanout"]))
    n_rec = p["recurrent_command"]
    if not 0 <= n_rec <= n_c * n_c:
        raise UserError(f"wiring ncp: recurrent_command={n_rec} must be in [0, {n_c * n_c}]")
    rec = np.zeros(n_c * n_c, dtype=bool)
    rec[rng.choice(n_c * n_c, size=n_rec, replace=False)] = True
    put(command, command, rec.reshape(n_c, n_c))
    put(command, motor, _connect_fanin(rng, n_c, n_m, p["motor_fanin"]))
    return Wiring("ncp", size, sensory, adj, {"inter": inter, "command": command, "motor": motor}, seed, p)


# ----------------------------------------------------------------------------------- fully
@WIRINGS.register("fully")
def fully(cfg: Any, size: int, sensory: int, seed: int) -> Wiring:
    """All-to-all: every neuron and every sensory feature feeds every neuron (self-connections optional).

    Polarity is +1 with odds 2/3, as ncps's FullyConnected draws it."""
    motor = int(_get(cfg, "motor", 1))
    adj = _polarity(np.random.RandomState(seed), (size + sensory) * size,
                    DENSE_POLARITIES).reshape(size + sensory, size)
    if not bool(_get(cfg, "self_connections", True)):
        adj[np.arange(size), np.arange(size)] = 0
    return Wiring("fully", size, sensory, adj,
                  {"all": list(range(motor, size)), "motor": list(range(motor))}, seed,
                  {"motor": motor, "self_connections": bool(_get(cfg, "self_connections", True))})


# ---------------------------------------------------------------------------------- random
@WIRINGS.register("random")
def random_(cfg: Any, size: int, sensory: int, seed: int) -> Wiring:
    """Exactly round(density * candidates) synapses drawn without replacement among all candidates;
    polarity +1 with odds 2/3, as ncps's Random draws it."""
    motor = int(_get(cfg, "motor", 1))
    density = float(_get(cfg, "density", 0.25))
    self_conn = bool(_get(cfg, "self_connections", True))
    if not 0.0 < density <= 1.0:
        raise UserError(f"wiring random: density={density} must be in (0, 1]")
    cand = np.ones((size + sensory, size), dtype=bool)
    if not self_conn:
        cand[np.arange(size), np.arange(size)] = False
    flat = np.flatnonzero(cand)
    rng = np.random.RandomState(seed)
    k = int(round(density * len(flat)))
    chosen = rng.choice(flat, size=k, replace=False)
    adj = np.zeros(cand.size, dtype=np.int8)
    adj[chosen] = _polarity(rng, k, DENSE_POLARITIES)
    return Wiring("random", size, sensory, adj.reshape(cand.shape),
                  {"all": list(range(motor, size)), "motor": list(range(motor))}, seed,
                  {"motor": motor, "density": density, "self_connections": self_conn})


def build_wiring(wiring_cfg: Any, size: int, sensory_size: int = 64, seed: int = 0) -> Wiring:
    """Build the wiring named by ``wiring_cfg.name`` with ``size`` neurons and ``sensory_size`` inputs."""
    name = str(_get(wiring_cfg, "name"))
    if int(size) < 1 or int(sensory_size) < 1:
        raise UserError(f"wiring {name}: size={size} and sensory_size={sensory_size} must be >= 1")
    w = WIRINGS.get(name)(wiring_cfg, int(size), int(sensory_size), int(seed))
    if w.motor > w.neurons:
        raise UserError(f"wiring {name}: motor={w.motor} exceeds size={size}")
    return w
