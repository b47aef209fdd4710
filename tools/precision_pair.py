"""Decision D40's paired measurement: the same networks and seeds trained (and driven) in two studies that differ in
one setting only, e.g. precision=fp32 and precision=auto (bf16 autocast) on one CPU. Per network and metric it
prints the mean paired difference B - A over seeds with its t interval, the between-seed standard deviation, and
sd(B - A) / (sqrt(2) x that sd): 0 where the setting leaves each trained instance as it was, about 1 where it
changes an instance as much as another seed would (the difference of two independent draws has sqrt(2) x sd).

Usage: python tools/precision_pair.py ROOT_A ROOT_B [experiment=replication ...]   (the study's config overrides)
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from synbench.config import compose
from synbench.metrics.stats import t_interval
from synbench.networks import network_id
from synbench.report.collect import load_run
from synbench.report.tables import convergence


def seed_metrics(r) -> dict[str, float]:
    """One trained instance's figures: best val MSE, and its closed-loop means per condition (seasons pooled)."""
    out = {"best val MSE": convergence(r.history)["best_val_mse"] if r.history is not None else math.nan}
    e = r.episodes
    if e is not None:
        for noise, g in e.groupby("noise"):
            out[f"crash rate, noise {noise:g}"] = float(g["crashed"].mean())
            for m in ("lipschitz", "lipschitz_warm", "similarity"):
                if g[m].notna().any():
                    out[f"{m}, noise {noise:g}"] = float(g[m].mean())
    return out


def paired(a, b) -> dict:
    """Paired figures of one metric over seeds: a[i], b[i] the same seed's value in study A and B (non-finite pairs
    left out) -> {seeds, mean A, mean B, B - A, lo, hi (its 95 % t interval over seeds), seed sd (the between-seed
    sd, pooled over the two studies), reseed ratio (sd(B - A) / (sqrt(2) x seed sd))}."""
    x = np.array([p for p in zip(a, b) if np.isfinite(p).all()], dtype=float).reshape(-1, 2)
    if len(x) < 2:
        return {"seeds": len(x)}
    d = x[:, 1] - x[:, 0]
    sd_seed = math.sqrt((np.var(x[:, 0], ddof=1) + np.var(x[:, 1], ddof=1)) / 2)
    lo, hi = t_interval(d)
    return {"seeds": len(d), "mean A": x[:, 0].mean(), "mean B": x[:, 1].mean(), "B - A": d.mean(),
            "lo": lo, "hi": hi, "seed sd": sd_seed,
            "reseed ratio": np.std(d, ddof=1) / (math.sqrt(2) * sd_seed) if sd_seed > 0 else math.nan}


def pair(root_a: Path, root_b: Path, networks, seeds) -> list[dict]:
    """paired() per network and metric of seed_metrics, over the seeds both studies have."""
    rows = []
    for n in networks:
        per: dict[str, list[tuple[float, float]]] = {}
        for s in seeds:
            a = seed_metrics(load_run(root_a / "runs", n["model"], n["wiring"], int(n["size"]), s))
            b = seed_metrics(load_run(root_b / "runs", n["model"], n["wiring"], int(n["size"]), s))
            for k in a.keys() & b.keys():
                per.setdefault(k, []).append((a[k], b[k]))
        for k, v in sorted(per.items()):
            r = paired(*zip(*v))
            if r["seeds"] >= 2:
                rows.append({"network": network_id(n["model"], n["wiring"], n["size"]), "metric": k, **r})
    return rows


def main(argv: list[str]) -> None:
    root_a, root_b, *overrides = argv
    cfg = compose(overrides)
    rows = pair(Path(root_a), Path(root_b), cfg.networks, [int(s) for s in cfg.seeds])
    print("| network | metric | seeds | mean A | mean B | B − A [95 % t interval] | between-seed sd | reseed ratio |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['network']} | {r['metric']} | {r['seeds']} | {r['mean A']:.4g} | {r['mean B']:.4g} | "
              f"{r['B - A']:+.4g} [{r['lo']:+.4g}, {r['hi']:+.4g}] | {r['seed sd']:.3g} | {r['reseed ratio']:.2f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
