"""wiring stage: build a network, print its Table I counts, draw its wiring (PNG) and export the adjacency (Parquet).

``synbench wiring model=ltc wiring=ncp size=19`` -> results/figures/wiring-ltc-ncp19.png and
wiring-ltc-ncp19.parquet (one row per synapse). ``synbench wiring --table`` prints the paper's Table I
computed from the five networks' objects beside the paper's numbers.
"""
from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf
from rich import box
from rich.table import Table

from synbench import console
from synbench.config import CONF_DIR
from synbench.io import provenance, write_parquet
from synbench.neurons import build_network
from synbench.networks import network_id
from synbench.neurons.draw import draw_wiring
from synbench.report import paper

SENSORY = 64     # perception head features (docs/science.md §3: 8 filters x Dense(8))


def _group(group: str, name: str) -> DictConfig:
    return OmegaConf.load(CONF_DIR / group / f"{name}.yaml")


def table1(seed: int = 0) -> list[dict]:
    """Rows of Table I computed from freshly built networks (counts from their wirings)."""
    rows = []
    for rid, (nid, (model, wiring, size)) in enumerate(paper.NETWORKS.items(), 1):   # the paper's row order
        p_syn, p_par = paper.TABLE1[nid]["synapses"], paper.TABLE1[nid]["params"]
        net = build_network(_group("model", model), _group("wiring", wiring), size, SENSORY, 1, seed)
        c = net.counts()
        rows.append({"id": rid, "model": model, "wiring": wiring, **c,
                     "paper_synapses": p_syn, "paper_params": p_par,
                     "match": c["synapses"] == p_syn and c["params"] == p_par})
    return rows


def _print_rows(rows: list[dict], title: str, paper: bool) -> None:
    t = Table(title=title, box=box.SIMPLE_HEAD, show_edge=False, padding=0)   # fits 80 columns
    cols = ["model", "wiring", "neurons", "synapses", "params", "input_map_params", "output_map_params"]
    short = {"input_map_params": "in map", "output_map_params": "out map", "paper_synapses": "paper syn",
             "paper_params": "paper par", "match": "ok"}
    for c in (["id"] if paper else []) + cols + (["paper_synapses", "paper_params", "match"] if paper else []):
        t.add_column(short.get(c, c), justify="left" if c in ("model", "wiring") else "right", no_wrap=True,
                     min_width=len(short.get(c, c)))
    for r in rows:
        t.add_row(*[str(r[c]) for c in (["id"] if paper else []) + cols +
                    (["paper_synapses", "paper_params", "match"] if paper else [])])
    console.out.print(t)


def run(cfg: DictConfig) -> dict:
    if cfg.cli.table:
        rows = table1(int(cfg.seed))
        _print_rows(rows, "Table I (counts from the wiring; affine input/output maps apart)", paper=True)
        return {"table1": rows, "all_match": all(r["match"] for r in rows), "seed": int(cfg.seed)}
    model, wiring, size = str(cfg.model.name), str(cfg.wiring.name), int(cfg.size)
    net = build_network(cfg.model, cfg.wiring, size, SENSORY, 1, int(cfg.seed))
    counts = net.counts()
    stem = Path(cfg.paths.results) / "figures" / f"wiring-{network_id(model, wiring, size)}"
    # deterministic in (model, wiring, size, seed) and cheap: rewritten atomically rather than refused
    png = draw_wiring(net.wiring, stem.with_suffix(".png"),
                      title=f"{model} on {wiring}-{size}: {counts['synapses']} synapses, {counts['params']} params "
                            f"(seed {cfg.seed})")
    pq = write_parquet(net.wiring.to_frame(), stem.with_suffix(".parquet"),
                       {"kind": "wiring", **net.wiring.meta(), "counts": counts, **provenance()})
    _print_rows([{"model": model, "wiring": wiring, **counts}], f"{model} {wiring}-{size} (seed {cfg.seed})", False)
    console.out.print(f"layers: " + ", ".join(f"{k} {len(v)}" for k, v in net.layers.items()))
    console.out.print(f"[green]wrote[/] {png} and {pq}")
    return {"model": model, "wiring": wiring, "size": size, "seed": int(cfg.seed), **counts,
            "layers": {k: len(v) for k, v in net.layers.items()}, "png": str(png), "adjacency": str(pq)}
