"""Draw a wiring as a PNG: layers left to right (sensory, then the wiring's layers, motor last);
excitatory synapses solid green, inhibitory dashed red; same-layer synapses as arcs right of the column,
self-connections as small loops."""
from __future__ import annotations

import os

import numpy as np

from synbench.io import atomic_path
from synbench.neurons.wirings import Wiring

EXCITATORY, INHIBITORY = "#1a9850", "#d73027"


def _positions(wiring: Wiring) -> tuple[dict[int, tuple[float, float]], list[tuple[str, float]]]:
    """Source row index -> (x, y); sensory rows are neurons + k. Also (layer name, x) for the labels."""
    cols = [("sensory", [wiring.neurons + k for k in range(wiring.sensory)])]
    cols += [(name, list(idx)) for name, idx in wiring.layers.items() if idx]
    pos, labels = {}, []
    for c, (name, idx) in enumerate(cols):
        ys = np.linspace(0.0, 1.0, len(idx) + 2)[1:-1]
        for r, y in zip(idx, ys[::-1]):
            pos[r] = (float(c), float(y))
        labels.append((name, float(c)))
    return pos, labels


def draw_wiring(wiring: Wiring, path: str | os.PathLike, title: str | None = None, dpi: int = 120) -> str:
    """Write the wiring diagram to ``path`` (PNG, atomically) and return the path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    pos, labels = _positions(wiring)
    fig, ax = plt.subplots(figsize=(2.2 * len(labels) + 2, 7))
    many = wiring.synapses > 2000    # dense wirings: thinner, fainter lines so the picture stays readable
    lw, alpha = (0.15, 0.25) if many else (0.6, 0.6)
    j_idx, i_idx = np.nonzero(wiring.adjacency)
    lines: dict[int, list] = {1: [], -1: []}    # one LineCollection per polarity: fast even for 8192 synapses
    tt = np.linspace(0.0, 1.0, 12)[:, None]
    for j, i in zip(j_idx, i_idx):
        pol = int(wiring.adjacency[j, i])
        p0, p1 = np.array(pos[int(j)]), np.array(pos[int(i)])
        if j == i:     # self-connection: a small loop right of the neuron
            ang = np.linspace(0, 2 * np.pi, 16)
            lines[pol].append(np.c_[p0[0] + 0.04 + 0.04 * np.cos(ang), p0[1] + 0.012 * np.sin(ang)])
        elif p0[0] == p1[0]:   # same layer (recurrent): a quadratic Bezier arc right of the column
            ctrl = np.array([p0[0] + 0.15 + 0.6 * abs(p1[1] - p0[1]), 0.5 * (p0[1] + p1[1])])
            lines[pol].append((1 - tt) ** 2 * p0 + 2 * (1 - tt) * tt * ctrl + tt ** 2 * p1)
        else:
            lines[pol].append(np.stack([p0, p1]))
    for pol, segs in lines.items():
        ax.add_collection(LineCollection(segs, colors=EXCITATORY if pol > 0 else INHIBITORY, linewidths=lw,
                                         alpha=alpha, linestyles="solid" if pol > 0 else "dashed"))
    for r, (x, y) in pos.items():
        sensory = r >= wiring.neurons
        ax.plot(x, y, "o", ms=3 if sensory else 9, color="#444444" if sensory else "#2c7fb8", zorder=3)
        if not sensory:
            ax.text(x + 0.06, y, str(r), fontsize=6, va="center", zorder=4)
    for name, x in labels:
        n = wiring.sensory if name == "sensory" else len(wiring.layers[name])
        ax.text(x, 1.03, f"{name} ({n})", ha="center", fontsize=10)
    ax.legend(handles=[Line2D([], [], color=EXCITATORY, lw=1.5, label="excitatory (+1)"),
                       Line2D([], [], color=INHIBITORY, lw=1.5, ls="--", label="inhibitory (-1)")],
              loc="lower center", bbox_to_anchor=(0.5, -0.08), ncol=2, frameon=False)
    ax.set_title(title or f"{wiring.name}: {wiring.neurons} neurons, {wiring.synapses} synapses (seed {wiring.seed})")
    ax.set_xlim(-0.5, len(labels) - 0.3)
    ax.set_ylim(-0.05, 1.08)
    ax.axis("off")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format="png")
    plt.close(fig)
    return str(path)
