"""Tables I-V (and the SSIM table of the paper's SSIM figure) from the runs, beside the paper's.

Each ``tableN`` returns (numeric DataFrame for results/tables/*.parquet, display DataFrame of
strings for report.md). Measured columns come from the runs only; paper columns from
synbench.report.paper only. Conventions, as in the paper: Table II is mean ± std over trained
seeds (95 % Student-t interval over seeds); Tables IV-V and SSIM pool the episodes (frames) of all
seeds: mean ± std over episodes, 95 % two-level bootstrap interval of the mean (seeds, then
episodes); Table III pools crashes over seeds with a 95 % Wilson interval.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from synbench.metrics.openloop import prediction_slope
from synbench.metrics.stats import bootstrap_mean_ci, mean_std, t_interval, wilson_interval
from synbench.networks import label
from synbench.report import paper
from synbench.report.collect import RunData

DASH = "—"
SEASON_ABBR = {"summer": "S", "winter": "W"}


def _f(v: float, digits: int = 3) -> str:
    return DASH if v is None or not np.isfinite(v) else f"{v:.{digits}f}"


def cell(mean: float, std: float = math.nan, lo: float = math.nan, hi: float = math.nan, digits: int = 3) -> str:
    """``0.173 ± 0.021 [0.150, 0.196]``, leaving out what is NaN; ``—`` when there is no mean."""
    if mean is None or not np.isfinite(mean):
        return DASH
    s = _f(mean, digits)
    if np.isfinite(std):
        s += f" ± {_f(std, digits)}"
    if np.isfinite(lo) and np.isfinite(hi):
        s += f" [{_f(lo, digits)}, {_f(hi, digits)}]"
    return s


def paper_cell(v, digits: int = 3) -> str:
    if v is None:
        return DASH
    return f"{v[0]:.{digits}f} ± {v[1]:.{digits}f}" if isinstance(v, tuple) else f"{v:.{digits}f}"


def _noise_eq(col: pd.Series, level: float) -> pd.Series:
    return np.isclose(col.astype(float), float(level), atol=1e-9)


def _rows(df: pd.DataFrame, season: str | None, noise) -> np.ndarray:
    """(len(df),) bool: the rows of ``season`` at ``noise`` (a level or a tuple of levels); None keeps all."""
    m = np.ones(len(df), dtype=bool)
    if season is not None:
        m &= (df["season"].astype(str) == season).to_numpy()
    if noise is not None:
        levels = noise if isinstance(noise, (tuple, list)) else (noise,)
        m &= np.logical_or.reduce([_noise_eq(df["noise"], lv) for lv in levels])
    return m


def run_values(runs: list[RunData], metric: str, season: str | None, noise: float | None,
               source: str = "episodes") -> list[np.ndarray]:
    """Per-run arrays of ``metric`` (episodes.parquet or ssim.parquet rows), filtered by season/noise.

    ``season``/``noise`` None keeps every season/level; noise may also be a tuple of levels.
    """
    out = []
    for r in runs:
        df = getattr(r, source)
        if df is None or metric not in df.columns:
            continue
        v = df.loc[_rows(df, season, noise), metric].to_numpy(dtype=float)
        if v.size:
            out.append(v)
    return out


def pooled_stats(groups: list[np.ndarray], n_boot: int, seed: int) -> dict:
    """mean, std (over pooled values), bootstrap CI of the mean, n and seeds."""
    if not groups:
        return {"mean": math.nan, "std": math.nan, "lo": math.nan, "hi": math.nan, "n": 0, "seeds": 0}
    allv = np.concatenate(groups)
    allv = allv[np.isfinite(allv)]
    m, lo, hi = bootstrap_mean_ci(groups, n_boot=n_boot, seed=seed)
    return {"mean": m, "std": mean_std(allv)[1], "lo": lo, "hi": hi, "n": int(allv.size), "seeds": len(groups)}


def crash_seed_counts(runs: list[RunData], season: str | None, noise) -> list[tuple[int, int, int]]:
    """(seed, crashed episodes, episodes) per run with episodes in the condition; from episodes.parquet,
    else conditions.parquet. Runs with no episodes there are left out."""
    out = []
    for r in runs:
        k = n = 0
        if r.episodes is not None and "crashed" in r.episodes.columns:
            v = run_values([r], "crashed", season, noise)
            if v:
                k, n = int(np.sum(v[0] > 0.5)), int(v[0].size)
        elif r.conditions is not None:
            c = r.conditions
            m = _rows(c, season, noise)
            k, n = int(c.loc[m, "crashes"].sum()), int(c.loc[m, "episodes"].sum())
        if n:
            out.append((int(r.seed), k, n))
    return out


def crash_counts(runs: list[RunData], season: str | None, noise) -> tuple[int, int]:
    """(crashed episodes, episodes) pooled over seeds; from episodes.parquet, else conditions.parquet."""
    c = crash_seed_counts(runs, season, noise)
    return sum(k for _, k, _ in c), sum(n for _, _, n in c)


def conditions_of(data: dict[str, list[RunData]]) -> tuple[list[str], list[float]]:
    """Seasons and noise levels present in any run's episodes/conditions (sorted; summer first)."""
    seasons, levels = set(), set()
    for runs in data.values():
        for r in runs:
            for df in (r.episodes, r.conditions):
                if df is not None and {"season", "noise"} <= set(df.columns):
                    seasons.update(df["season"].astype(str))
                    levels.update(round(float(x), 9) for x in df["noise"])
    order = {"summer": 0, "winter": 1}
    return sorted(seasons, key=lambda s: (order.get(s, 2), s)), sorted(levels)


# ------------------------------------------------------------------------------ Table I
def table1(data: dict[str, list[RunData]], built: dict[str, dict | None]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Neurons, synapses and cell parameters: from the trained checkpoint, else from build_network."""
    rows = []
    for net, runs in data.items():
        counts = next((r.counts for r in runs if r.counts), None)
        src = "checkpoint" if counts else ("built" if built.get(net) else None)
        counts = counts or built.get(net) or {}
        p = paper.TABLE1.get(net, {})
        rows.append({"network": net, "label": label(net), "source": src,
                     **{k: counts.get(k) for k in ("neurons", "synapses", "params")},
                     **{f"paper_{k}": p.get(k) for k in ("neurons", "synapses", "params")}})
    num = pd.DataFrame(rows)
    disp = pd.DataFrame({"network": num["label"]})
    for k in ("neurons", "synapses", "params"):
        disp[k] = [DASH if v is None or pd.isna(v) else str(int(v)) for v in num[k]]
        disp[f"{k} (paper)"] = [DASH if v is None or pd.isna(v) else str(int(v)) for v in num[f"paper_{k}"]]
    return num, disp


# ------------------------------------------------------------------------------ Table II
#: open-loop figures per seed: synbench's wMSE (sum w se / sum w) and the paper's formula (that / |V|)
OPENLOOP = ("mse", "wmse", "wmse_paper")


def openloop(ev: pd.DataFrame) -> tuple[float, float, float]:
    """(MSE, weighted MSE, the paper's weighted MSE) of one run over all seasons: the 'all' row if
    present, else the frame-weighted mean of the season rows (exact for MSE; for wMSE exact only when
    the seasons' weight sums are proportional to their frame counts). The paper's is wMSE / frames
    (synbench.metrics.openloop), so it is derived here even for runs evaluated before it existed."""
    if "all" in set(ev["season"].astype(str)):
        row = ev[ev["season"].astype(str) == "all"].iloc[0]
        return float(row["mse"]), float(row["wmse"]), float(row["wmse"]) / float(row["n_frames"])
    w = ev["n_frames"].to_numpy(dtype=float)
    wmse = float(np.sum(w * ev["wmse"]) / w.sum())
    return float(np.sum(w * ev["mse"]) / w.sum()), wmse, wmse / w.sum()


def seed_values(runs: list[RunData], which: str) -> np.ndarray:
    """Per-seed open-loop figure ``which`` in OPENLOOP."""
    vals = [openloop(r.evaluate)[OPENLOOP.index(which)] for r in runs
            if r.evaluate is not None and len(r.evaluate)]
    return np.asarray(vals, dtype=float)


def seed_slopes(runs: list[RunData]) -> np.ndarray:
    """Per-seed least-squares slope of predicted on true curvature, pooled over seasons (predictions.parquet)."""
    out = []
    for r in runs:
        p = r.predictions
        if p is not None:
            out.append(prediction_slope(p["label"], p["pred"]))
    return np.asarray(out, dtype=float)


def table2(data: dict[str, list[RunData]]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """MSE, synbench's weighted MSE and the paper's formula per network. The paper's weighted-MSE
    numbers sit beside the paper's formula: synbench's wMSE is a different quantity (|V| times it)."""
    rows = []
    for net, runs in data.items():
        row = {"network": net, "label": label(net)}
        sl = seed_slopes(runs)
        row.update({"slope_mean": mean_std(sl)[0], "slope_std": mean_std(sl)[1]})
        for k in OPENLOOP:
            v = seed_values(runs, k)
            m, s = mean_std(v)
            lo, hi = t_interval(v)
            row.update({f"{k}_mean": m, f"{k}_std": s, f"{k}_lo": lo, f"{k}_hi": hi, "seeds": int(v.size)})
        for k in ("mse", "wmse"):
            p = paper.TABLE2.get(net, {}).get(k, (math.nan, math.nan))
            row.update({f"paper_{k}_mean": p[0], f"paper_{k}_std": p[1]})
        rows.append(row)
    num = pd.DataFrame(rows)
    disp = pd.DataFrame({"network": num["label"], "seeds": num["seeds"].astype(str)})
    for k, name, d, pk in (("mse", "MSE", 3, "mse"), ("wmse", "weighted MSE Σw·se/Σw", 4, None),
                           ("wmse_paper", "weighted MSE, paper's formula Σw·se/(|V|·Σw)", 6, "wmse")):
        disp[name] = [cell(r[f"{k}_mean"], r[f"{k}_std"], r[f"{k}_lo"], r[f"{k}_hi"], d) for _, r in num.iterrows()]
        if pk:
            disp[f"{'MSE' if pk == 'mse' else 'weighted MSE'} (paper)"] = [
                paper_cell(paper.TABLE2[n][pk]) if n in paper.TABLE2 else DASH for n in num["network"]]
    disp["slope"] = [cell(r["slope_mean"], r["slope_std"], digits=3) for _, r in num.iterrows()]
    return num, disp


# ------------------------------------------------------------------------------ training convergence
def convergence(history: pd.DataFrame | None, converge_tol: float = 0.02) -> dict:
    """Convergence of one run from its history.parquet (one row per epoch, ``val_loss`` the validation
    MSE on scaled labels, ``epoch`` 1-based): epochs trained, best epoch (the first with the lowest
    val MSE, the one checkpoint.pt holds), best and last val MSE, and ``last_gain``, the relative
    improvement of the last epoch over the best of the epochs before it, (min(val[:-1]) - val[-1]) /
    min(val[:-1]) (> 0: the last epoch was better; NaN with one epoch), and ``still_falling``: the best
    epoch is the last and ``last_gain`` > ``converge_tol`` (False with one epoch: no best before it).
    NaNs (and no flag) without a history."""
    out = {"epochs": 0, "best_epoch": math.nan, "best_val_mse": math.nan, "last_val_mse": math.nan,
           "last_gain": math.nan, "still_falling": False}
    if history is None or "val_loss" not in history.columns or not len(history):
        return out
    v = history["val_loss"].to_numpy(dtype=float)
    ep = history["epoch"].to_numpy() if "epoch" in history.columns else np.arange(1, v.size + 1)
    j = int(np.nanargmin(v)) if np.isfinite(v).any() else -1
    out.update(epochs=int(v.size), last_val_mse=float(v[-1]))
    if j >= 0:
        out.update(best_epoch=int(ep[j]), best_val_mse=float(v[j]))
    if v.size > 1 and np.isfinite(v[:-1]).any():
        prev = float(np.nanmin(v[:-1]))
        out["last_gain"] = (prev - float(v[-1])) / prev if prev > 0 else math.nan
        out["still_falling"] = bool(j == v.size - 1 and out["last_gain"] > converge_tol)
    return out


def table_convergence(data: dict[str, list[RunData]], converge_tol: float = 0.02,
                      outlier_factor: float = 1.5) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One row per network x seed: epochs trained, best epoch, best val MSE, the last epoch's relative
    improvement over the best before it, and two flags. ``still_falling``: the best epoch is the last
    and it improved on the best before it by more than ``converge_tol`` (relative), so more epochs
    would likely have lowered the val MSE further. ``outlier``: best val MSE above ``outlier_factor``
    times the median best val MSE of the network's seeds (the seed is much worse trained than its
    siblings). Runs without a history have NaNs and no flag."""
    rows = []
    for net, runs in data.items():
        conv = [convergence(r.history, converge_tol) for r in runs]
        best = np.array([c["best_val_mse"] for c in conv], dtype=float)
        med = float(np.median(best[np.isfinite(best)])) if np.isfinite(best).any() else math.nan
        for r, c in zip(runs, conv):
            ratio = c["best_val_mse"] / med if np.isfinite(c["best_val_mse"]) and med > 0 else math.nan
            rows.append({"network": net, "label": label(net), "seed": int(r.seed), **c, "network_median": med,
                         "ratio_to_median": ratio,
                         "outlier": bool(np.isfinite(ratio) and ratio > outlier_factor)})
    num = pd.DataFrame(rows, columns=["network", "label", "seed", "epochs", "best_epoch", "best_val_mse",
                                      "last_val_mse", "last_gain", "network_median", "ratio_to_median",
                                      "still_falling", "outlier"])

    def flags(r) -> str:
        f = [k.replace("_", " ") for k in ("still_falling", "outlier") if r[k]]
        return ", ".join(f) if f else ""

    disp = pd.DataFrame([{"network": r["label"], "seed": str(r["seed"]),
                          "epochs": str(int(r["epochs"])) if r["epochs"] else DASH,
                          "best epoch": DASH if pd.isna(r["best_epoch"]) else str(int(r["best_epoch"])),
                          "best val MSE": _f(r["best_val_mse"], 3),
                          "last epoch's improvement over the best before": DASH if pd.isna(r["last_gain"])
                          else f"{100 * r['last_gain']:.1f} %",
                          "best val MSE / network median": _f(r["ratio_to_median"], 2),
                          "flags": flags(r)} for _, r in num.iterrows()])
    return num, disp


#: the provenance fields a verdict may depend on (table_provenance), as (column, how to read it from a record)
PROVENANCE_FIELDS = (
    ("synbench", lambda p: p.get("synbench")),
    ("git", lambda p: None if not p.get("git_rev") else p["git_rev"] + (" (dirty)" if p.get("git_dirty") else "")),
    ("CPU", lambda p: (p.get("machine") or {}).get("cpu")),
    ("ISA", lambda p: None if "machine" not in p else " ".join((p["machine"] or {}).get("isa") or []) or "none"),
    ("threads", lambda p: (p.get("machine") or {}).get("threads")),
    ("head precision", lambda p: p.get("head_path")),
    ("torch", lambda p: p.get("torch")),
    ("numba", lambda p: p.get("numba")),
    ("numpy", lambda p: p.get("numpy")),
)


def table_provenance(data: dict[str, list[RunData]]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """What computed the study, read from the runs' own records (never from the machine writing the report): one
    row per stage (train, simulate, vista) and distinct combination of PROVENANCE_FIELDS, with the runs that share
    it. A field a run did not record (made before synbench recorded it) is None, shown as "—"."""
    rows: dict[tuple, list[str]] = {}
    for net, runs in data.items():
        for r in runs:
            for stage, p in r.provenance.items():
                key = (stage, *(get(p) for _, get in PROVENANCE_FIELDS))
                rows.setdefault(key, []).append(f"{label(net)} s{r.seed}")
    cols = ["stage", *(c for c, _ in PROVENANCE_FIELDS)]
    order = {"train": 0, "simulate": 1, "stress": 2, "vista": 3}
    num = pd.DataFrame([{**dict(zip(cols, k)), "runs": len(v), "which": ", ".join(v)}
                        for k, v in sorted(rows.items(), key=lambda kv: (order.get(kv[0][0], 9), -len(kv[1])))],
                       columns=[*cols, "runs", "which"])
    disp = num.drop(columns=["which"]).astype(object).where(num.drop(columns=["which"]).notna(), DASH).astype(str)
    return num, disp


def flagged_instances(num: pd.DataFrame) -> list[str]:
    """One line per flagged row of table_convergence: 'LTC NCP-19 seed 2: still falling (...); outlier (...)'."""
    out = []
    for _, r in num[num["still_falling"] | num["outlier"]].iterrows():
        why = []
        if r["still_falling"]:
            why.append(f"still falling (best at its last epoch, {int(r['best_epoch'])}, "
                       f"{100 * r['last_gain']:.1f} % below the best before it)")
        if r["outlier"]:
            why.append(f"outlier (best val MSE {r['best_val_mse']:.3g}, {r['ratio_to_median']:.2f}× its network's "
                       f"median {r['network_median']:.3g})")
        out.append(f"{r['label']} seed {int(r['seed'])}: " + "; ".join(why))
    return out


# ------------------------------------------------------------------------------ Table III
def table3(data, seasons, levels) -> tuple[pd.DataFrame, pd.DataFrame]:
    rows = []
    for net, runs in data.items():
        for lv in levels:
            for s in seasons:
                k, n = crash_counts(runs, s, lv)
                lo, hi = wilson_interval(k, n) if n else (math.nan, math.nan)
                rows.append({"network": net, "season": s, "noise": lv, "crashes": k, "episodes": n,
                             "rate": k / n if n else math.nan, "wilson_lo": lo, "wilson_hi": hi,
                             "paper_rate": paper.TABLE3.get(net, {}).get((s, lv), math.nan)})
    num = pd.DataFrame(rows)
    disp = pd.DataFrame({"network": [label(n) for n in data]})
    for lv in levels:
        for s in seasons:
            sub = num[(num.season == s) & np.isclose(num.noise, lv)].set_index("network")
            col = f"{SEASON_ABBR.get(s, s)} {lv:g}"
            disp[col] = [DASH if sub.loc[n, "episodes"] == 0 else
                         f"{sub.loc[n, 'rate']:.2f} ({sub.loc[n, 'crashes']}/{sub.loc[n, 'episodes']}) "
                         f"[{sub.loc[n, 'wilson_lo']:.2f}, {sub.loc[n, 'wilson_hi']:.2f}]" for n in data]
            disp[f"{col} (paper)"] = [_f(sub.loc[n, "paper_rate"], 2) for n in data]
    return num, disp


# ------------------------------------------------------------------------------ roadsim beside VISTA
def _crash_cells(eps: list[pd.DataFrame], noise: float, season: str | None, flag: str = "crashed") -> dict:
    """Pooled crashes, episodes, Wilson interval and crashes per km of ``flag`` at ``noise`` (episodes
    flagged cut_short, the recording ended first, are left out and counted)."""
    k = n = cut = 0
    km = 0.0
    offsets: list | None = []     # offset_rms_m of every episode; None once a run lacks it (older outputs)
    for df in eps:
        if df is None or flag not in df.columns:
            continue
        d = df[_rows(df, season, noise)]
        short = d["cut_short"].to_numpy(bool) if "cut_short" in d.columns else np.zeros(len(d), bool)
        cut += int(short.sum())
        d = d[~short]
        k, n = k + int(d[flag].astype(bool).sum()), n + len(d)
        km += float(d["distance_m"].sum()) / 1000.0 if "distance_m" in d.columns else math.nan
        if "offset_rms_m" not in d.columns:
            offsets = None
        elif offsets is not None:
            offsets += d["offset_rms_m"].tolist()
    lo, hi = wilson_interval(k, n) if n else (math.nan, math.nan)
    return {"crashes": k, "episodes": n, "rate": k / n if n else math.nan, "wilson_lo": lo, "wilson_hi": hi,
            "km": km, "per_km": k / km if n and km > 0 else math.nan, "cut_short": cut,
            "offset_rms": float(np.mean(offsets)) if offsets else math.nan}


def table_cross_sim(data) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The same trained policies in roadsim (simulate/) and in VISTA on exported traces (simulate-vista/):
    crash likelihood [95 % Wilson] and crashes per km side by side, per network and noise level. Both sides
    pool the same runs (the seeds that drove in VISTA), roadsim in the season(s) the VISTA traces are
    labelled with (no roadsim cells when it never drove them). The two worlds' episodes differ in length
    (km per episode is shown): crashes per km is the comparable figure. VISTA's columns count synbench's
    rule (lane centre, as roadsim) and, beside it, VISTA's own (recorded path) up to synbench's crash,
    where a car stops driving. Lane keeping: the mean over episodes of each episode's RMS offset from the
    lane centre (offset_rms_m, m; recovery from the spawn included). ``data`` may hold the reference drivers
    too (synbench.report.collect.load_references: roadsim's references as episodes, VISTA's as vista_episodes):
    they are rows like a network's. Empty when no VISTA run exists."""
    rows = []
    for net, runs in data.items():
        both = [r for r in runs if r.vista_episodes is not None]
        if not both:
            continue
        veps = [r.vista_episodes for r in both]
        seasons = sorted({str(s) for d in veps for s in d["season"].unique()})
        levels = sorted({float(v) for d in veps for v in d["noise"].unique()})
        reps = [None if r.episodes is None else r.episodes[r.episodes["season"].astype(str).isin(seasons)]
                for r in both]
        for lv in levels:
            road = {f"roadsim_{k}": v for k, v in _crash_cells(reps, lv, None).items() if k != "cut_short"}
            vis = _crash_cells(veps, lv, None)
            vrule = _crash_cells(veps, lv, None, "crashed_vista")
            rows.append({"network": net, "season": ",".join(seasons), "noise": lv, "seeds": len(both), **road,
                         **{f"vista_{k}": v for k, v in vis.items()},
                         **{f"vista_rule_{k}": v for k, v in vrule.items()
                            if k not in ("cut_short", "offset_rms")}})
    num = pd.DataFrame(rows)

    def rate(r, p):
        if not r[f"{p}_episodes"]:
            return DASH
        return (f"{r[f'{p}_rate']:.2f} ({r[f'{p}_crashes']}/{r[f'{p}_episodes']}) "
                f"[{r[f'{p}_wilson_lo']:.2f}, {r[f'{p}_wilson_hi']:.2f}]")

    def km_per_episode(r, p):
        return _f(r[f"{p}_km"] / r[f"{p}_episodes"], 2) if r[f"{p}_episodes"] else DASH

    disp = pd.DataFrame([{"network": label(r["network"]), "noise": f"{r['noise']:g}", "seeds": str(int(r["seeds"])),
                          "roadsim crash likelihood": rate(r, "roadsim"), "roadsim km/episode": km_per_episode(r, "roadsim"),
                          "roadsim crashes/km": _f(r["roadsim_per_km"], 2),
                          "roadsim lane offset rms, m": _f(r["roadsim_offset_rms"], 3),
                          "VISTA crash likelihood": rate(r, "vista"), "VISTA km/episode": km_per_episode(r, "vista"),
                          "VISTA crashes/km": _f(r["vista_per_km"], 2),
                          "VISTA lane offset rms, m": _f(r["vista_offset_rms"], 3),
                          "VISTA, VISTA's rule": rate(r, "vista_rule"),
                          "crashes/km, VISTA's rule": _f(r["vista_rule_per_km"], 2),
                          "VISTA cut short": str(int(r["vista_cut_short"]))} for _, r in num.iterrows()])
    return num, disp


# ------------------------------------------------------------------------------ Tables IV, V, SSIM
def metric_table(data, metric: str, conds: list[tuple[str, float]], paper_vals: dict, source: str,
                 digits: int, n_boot: int, seed: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One column pair (ours, paper) per (season, noise) in ``conds`` for ``metric``."""
    rows = []
    for net, runs in data.items():
        for s, lv in conds:
            st = pooled_stats(run_values(runs, metric, s, lv, source), n_boot, seed)
            pv = paper_vals.get(net, {}).get((s, lv))
            rows.append({"network": net, "metric": metric, "season": s, "noise": lv, **st,
                         "paper_mean": pv[0] if pv else math.nan, "paper_std": pv[1] if pv else math.nan})
    num = pd.DataFrame(rows)
    disp = pd.DataFrame({"network": [label(n) for n in data]})
    for s, lv in conds:
        sub = num[(num.season == s) & np.isclose(num.noise, lv)].set_index("network")
        col = f"{SEASON_ABBR.get(s, s)} {lv:g}"
        disp[col] = [cell(sub.loc[n, "mean"], sub.loc[n, "std"], sub.loc[n, "lo"], sub.loc[n, "hi"], digits)
                     for n in data]
        disp[f"{col} (paper)"] = [paper_cell(paper_vals.get(n, {}).get((s, lv)), digits) if paper_vals.get(n) else DASH
                                  for n in data]
    return num, disp


def table4(data, seasons, noisy: float, n_boot: int, seed: int):
    """Lipschitz over the whole episode (the paper's definition) with, beside each of its columns, the
    same after the warm-up (``lipschitz_warm``: numeric columns warm_mean, warm_std, warm_lo, warm_hi);
    then the trajectory similarity."""
    conds = [(s, lv) for lv in (0.0, noisy) for s in seasons]
    lip = metric_table(data, "lipschitz", conds, paper.TABLE4_LIPSCHITZ, "episodes", 4, n_boot, seed)
    warm = metric_table(data, "lipschitz_warm", conds, {}, "episodes", 4, n_boot, seed)
    num = lip[0].copy()
    for k in ("mean", "std", "lo", "hi"):
        num[f"warm_{k}"] = warm[0][k].to_numpy()        # same (network, season, noise) order
    disp = lip[1].copy()
    for s, lv in conds:
        col = f"{SEASON_ABBR.get(s, s)} {lv:g}"
        disp.insert(disp.columns.get_loc(col) + 1, f"{col} after warm-up", warm[1][col])
    lip = (num, disp)
    sim = metric_table(data, "similarity", [(s, noisy) for s in seasons], paper.TABLE4_SIMILARITY,
                       "episodes", 3, n_boot, seed)
    return lip, sim


def table5(data, seasons, n_boot: int, seed: int):
    pv = {n: {(s, 0.0): v for s, v in d.items()} for n, d in paper.TABLE5.items()}
    return metric_table(data, "activity_corr", [(s, 0.0) for s in seasons], pv, "episodes", 3, n_boot, seed)


def table_ssim(data, seasons, levels, n_boot: int, seed: int):
    """SSIM of clean vs noisy saliency per frame (the paper shows it only as a figure: no paper column)."""
    conds = [(s, lv) for lv in levels if lv > 0 for s in seasons]
    return metric_table(data, "ssim", conds, {}, "ssim", 3, n_boot, seed)


def table_ssim_abs(data, levels, n_boot: int, seed: int):
    """SSIM once under both VisualBackprop abs settings (``saliency.abs``: ssim_noabs = lineage code,
    ssim_abs = paper text), seasons pooled: one column per noisy level and setting. Runs whose saliency
    folder predates the raw masks have neither column (their cells are gaps)."""
    rows, disp = [], pd.DataFrame({"network": [label(n) for n in data]})
    for metric, name in (("ssim_noabs", "abs=false (lineage code)"), ("ssim_abs", "abs=true (paper text)")):
        for lv in (lv for lv in levels if lv > 0):
            st = [pooled_stats(run_values(runs, metric, None, lv, "ssim"), n_boot, seed) for runs in data.values()]
            rows += [{"network": n, "metric": metric, "noise": lv, **x} for n, x in zip(data, st)]
            disp[f"{lv:g} {name}"] = [cell(x["mean"], x["std"], x["lo"], x["hi"], 3) for x in st]
    return pd.DataFrame(rows), disp
