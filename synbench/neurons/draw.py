"""Draw a wiring as a PNG: layers left to right (sensory, then the wiring's layers, motor last);
excitatory synapses solid green, inhibitory dashed red; neuron -> same-layer synapses as arcs."""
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
    from matplotlib.lines import Line2D
    from matplotlib.patches import FancyArrowPatch

    pos, labels = _positions(wiring)
    fig, ax = plt.subplots(figsize=(2.2 * len(labels) + 2, 7))
    many = wiring.synapses > 2000    # dense wirings: thinner, fainter lines so the picture stays readable
    lw, alpha = (0.15, 0.25) if many else (0.6, 0.6)
    j_idx, i_idx = np.nonzero(wiring.adjacency)
    for j, i in zip(j_idx, i_idx):
        pol = wiring.adjacency[j, i]
        (x0, y0), (x1, y1) = pos[int(j)], pos[int(i)]
        style = dict(color=EXCITATORY if pol > 0 else INHIBITORY, lw=lw, alpha=alpha,
                     linestyle="-" if pol > 0 else "--")
        if x0 == x1:   # same layer (recurrent or self): an arc to the right of the column
            rad = 0.6 if j != i else 2.0
            ax.add_patch(FancyArrowPatch((x0, y0), (x1, y1 + (0.01 if j == i else 0.0)),
                                         connectionstyle=f"arc3,rad={rad}", arrowstyle="-|>",
                                         mutation_scale=6, **style))
        else:
            ax.plot([x0, x1], [y0, y1], **style)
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
