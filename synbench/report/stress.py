"""The report's stress axis: breaking points, corruption errors, unseen looks and the stress-axis tests of the
claims, from each run's stress/episodes.parquet (stages/stress.py; statistics: synbench.metrics.breaking).

A *ladder* is one family's severities with the clean run (level 0) first; its counts per trained instance are
(k (L,), n (L,)) crashed and driven episodes per level. ``season=None`` pools the seasons (the counts add up).
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from synbench.metrics import breaking as B
from synbench.metrics.seed_tests import seed_interval
from synbench.metrics.stats import two_sided, welch_interval, welch_p, wilson_interval
from synbench.networks import label
from synbench.report.collect import RunData

CLEAN, NOISE, FOG, LOOK = "clean", "noise", "fog", "look"   # stages/stress.py's families besides the corruptions
REFERENCE = "ctrnn-fully64"   # the corruption error's reference network: the paper's all-to-all electrical baseline
DASH = "—"


def _frames(runs: list[RunData]) -> list[pd.DataFrame]:
    return [r.stress for r in runs if r.stress is not None and len(r.stress)]


def families_of(data: dict[str, list[RunData]]) -> list[str]:
    """The ladder families present in any run's stress episodes (noise first, then the corruptions in order)."""
    seen: dict[str, None] = {}
    for rs in data.values():
        for df in _frames(rs):
            for f in df["family"].astype(str):
                if f not in (CLEAN, LOOK):
                    seen.setdefault(f, None)
    fams = list(seen)
    return sorted(fams, key=lambda f: (f != NOISE, fams.index(f)))


def seasons_of(data) -> list[str]:
    """Seasons the ladders were driven in (summer first)."""
    s = {str(x) for rs in data.values() for df in _frames(rs) for x in df.loc[df["family"] != LOOK, "season"]}
    return sorted(s, key=lambda v: ({"summer": 0, "winter": 1}.get(v, 2), v))


def looks_of(data) -> list[str]:
    return sorted({str(x) for rs in data.values() for df in _frames(rs) for x in df.loc[df["family"] == LOOK, "season"]})


def levels_of(data, family: str) -> np.ndarray:
    """(L,) the ladder's levels with the clean run first: 0, then every level of ``family`` in any run."""
    lv = {float(x) for rs in data.values() for df in _frames(rs) for x in df.loc[df["family"] == family, "level"]}
    return np.array([0.0] + sorted(lv))


def _ladder_rows(df: pd.DataFrame, family: str, season: str | None) -> pd.DataFrame:
    d = df[(df["family"] == family) | (df["family"] == CLEAN)]
    return d if season is None else d[d["season"] == season]


def ladder_counts(runs: list[RunData], family: str, levels: np.ndarray, season: str | None = None) -> list[tuple]:
    """Per trained instance, (k (L,), n (L,)) crashes and episodes at each of ``levels`` (0 = the clean run)."""
    out = []
    for df in _frames(runs):
        d = _ladder_rows(df, family, season)
        if not len(d):
            continue
        lv = np.where(d["family"] == CLEAN, 0.0, d["level"].to_numpy(float))
        idx = np.searchsorted(levels, lv)
        ok = (idx < levels.size) & np.isclose(levels[np.minimum(idx, levels.size - 1)], lv)
        k = np.bincount(idx[ok], weights=d["crashed"].to_numpy(bool)[ok], minlength=levels.size).astype(int)
        n = np.bincount(idx[ok], minlength=levels.size).astype(int)
        if n[1:].sum():           # a season the ladder was not driven in (fog: summer only) has its clean run alone
            out.append((k, n))
    return out


def ladder_episodes(runs: list[RunData], family: str, level: float, season: str | None = None) -> list[pd.DataFrame]:
    """Per trained instance, its episodes at one level of ``family`` (level 0: the clean run)."""
    out = []
    for df in _frames(runs):
        d = df[(df["family"] == CLEAN) if level == 0 else (df["family"] == family) & np.isclose(df["level"], level)]
        d = d if season is None else d[d["season"] == season]
        if len(d):
            out.append(d)
    return out


def severity_near_half(data, family: str, season: str | None = None, target: float = 0.5) -> float:
    """The level of ``family`` (> 0) where the crash likelihood pooled over every network and seed is nearest
    ``target``: the condition where the networks' crash outcomes carry the most information. NaN without data."""
    lv = levels_of(data, family)
    k = np.zeros(lv.size)
    n = np.zeros(lv.size)
    for rs in data.values():
        for ki, ni in ladder_counts(rs, family, lv, season):
            k, n = k + ki, n + ni
    ok = (n > 0) & (lv > 0)
    if not ok.any():
        return math.nan
    rate = np.where(ok, k / np.maximum(n, 1), np.nan)
    return float(lv[int(np.nanargmin(np.abs(rate - target)))])


def _bp_cell(r: dict, top: float, first: float) -> str:
    """'point [lo, hi]'; '> top' beyond the ladder; a point below the ladder's first severity (interpolated from
    the clean run) is marked '< first'."""
    if not np.isfinite(r["point"]) and np.isnan(r["point"]):
        return DASH
    point = (f"> {top:g}" if math.isinf(r["point"]) else
             f"{r['point']:.3g} (< {first:g})" if r["point"] < first else f"{r['point']:.3g}")
    hi = f"> {top:g}" if math.isinf(r["hi"]) else f"{r['hi']:.3g}"
    lo = f"> {top:g}" if math.isinf(r["lo"]) else f"{r['lo']:.3g}"
    return f"{point} [{lo}, {hi}]"


def table_breaking(data, target: float, n_boot: int, seed: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Breaking point per network x family x season (both seasons pooled, then each): the pooled isotonic
    crash curve's crossing of ``target`` with the two-level bootstrap interval, and the seed t interval."""
    fams, seasons = families_of(data), seasons_of(data)
    rows = []
    for net, runs in data.items():
        for fam in fams:
            lv = levels_of(data, fam)
            for season in [None, *seasons]:
                per = ladder_counts(runs, fam, lv, season)
                r = B.pooled_breaking_point(per, lv, target, n_boot, 0.95, seed)
                t = B.seed_t_interval(per, lv, target, 0.95) if per else {"lo": math.nan, "hi": math.nan}
                top_k = sum(k[-1] for k, _ in per)
                top_n = sum(n[-1] for _, n in per)
                rows.append({"network": net, "family": fam, "season": season or "both", "point": r["point"],
                             "lo": r["lo"], "hi": r["hi"], "t_lo": t["lo"], "t_hi": t["hi"], "seeds": r["seeds"],
                             "episodes": r["episodes"], "censored_share": r["censored_share"], "top": float(lv[-1]),
                             "first": float(lv[1]) if lv.size > 1 else math.nan,
                             "top_rate": top_k / top_n if top_n else math.nan,
                             "per_seed": ", ".join("inf" if math.isinf(v) else f"{v:.3g}" for v in r["per_seed"])})
    num = pd.DataFrame(rows)
    if num.empty:
        return num, pd.DataFrame({"network": [label(n) for n in data]})
    out = []
    for net in data:
        for season in ["both", *seasons]:
            sub = num[(num.network == net) & (num.season == season)].set_index("family")
            row = {"network": label(net), "seasons": season}
            row.update({f: _bp_cell(sub.loc[f].to_dict(), sub.loc[f, "top"], sub.loc[f, "first"]) if f in sub.index
                        else DASH for f in fams})
            top = sub["top_rate"].min() if len(sub) else math.nan
            row["lowest crash rate at a ladder's top"] = f"{top:.2f}" if np.isfinite(top) else DASH
            out.append(row)
    return num, pd.DataFrame(out)


def table_holdout(data, held: dict, season: str, target: float, n_boot: int, seed: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The season hold-out: breaking points in the season training left out, for the networks trained on
    ``season`` alone beside the same networks trained on both seasons (their ladders in that season)."""
    other = "winter" if season == "summer" else "summer"
    if not any(r.stress is not None for rs in held.values() for r in rs):
        return pd.DataFrame(), pd.DataFrame()
    both, only = table_breaking(data, target, n_boot, seed)[0], table_breaking(held, target, n_boot, seed)[0]
    num = pd.concat([both.assign(trained="both seasons"), only.assign(trained=f"{season} only")], ignore_index=True)
    num = num[num.season == other]
    rows = []
    for net in data:
        for trained in ("both seasons", f"{season} only"):
            sub = num[(num.network == net) & (num.trained == trained)].set_index("family")
            rows.append({"network": label(net), "trained on": trained, f"driven in": other,
                         **{f: _bp_cell(sub.loc[f].to_dict(), sub.loc[f, "top"], sub.loc[f, "first"])
                            if f in sub.index else DASH for f in families_of(data)}})
    return num, pd.DataFrame(rows)


def _rates(per: list[tuple]) -> np.ndarray:
    """(L,) the pooled crash rate per level."""
    k = sum(k for k, _ in per)
    n = sum(n for _, n in per)
    return np.where(n > 0, k / np.maximum(n, 1), np.nan)


def table_ce(data, reference: str = REFERENCE) -> tuple[pd.DataFrame, pd.DataFrame]:
    """ImageNet-C's corruption error per network x family against ``reference``: CE_f = sum over the ladder's
    severities (level 0 left out) of the crash rate over the reference's; mCE the mean over corruption families
    (camera noise shown, not averaged in). Seasons pooled."""
    fams = families_of(data)
    rows = []
    if reference not in data:
        return pd.DataFrame(), pd.DataFrame()
    for net, runs in data.items():
        ce = {}
        for fam in fams:
            lv = levels_of(data, fam)
            ra, rr = _rates(ladder_counts(runs, fam, lv)), _rates(ladder_counts(data[reference], fam, lv))
            ce[fam] = B.corruption_error(ra[1:], rr[1:]) if np.size(ra) > 1 and np.size(rr) > 1 else math.nan
        m, used = B.mean_ce({f: v for f, v in ce.items() if f != NOISE})
        rows.append({"network": net, **ce, "mCE": m, "families": used})
    num = pd.DataFrame(rows)
    disp = pd.DataFrame({"network": [label(n) for n in num["network"]]})
    for c in [*fams, "mCE"]:
        disp[c] = [DASH if not np.isfinite(v) else f"{v:.2f}" for v in num[c]]
    return num, disp


def table_looks(data) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Crash likelihood clean in each season and in each unseen look (episodes pooled over seeds, Wilson
    interval), and the mean over seeds of each seed's mean time driven (s)."""
    looks, seasons = looks_of(data), seasons_of(data)
    rows = []
    for net, runs in data.items():
        for world in [*seasons, *looks]:
            eps = []
            for df in _frames(runs):
                fam = LOOK if world in looks else CLEAN
                d = df[(df["family"] == fam) & (df["season"] == world)]
                if len(d):
                    eps.append(d)
            k = sum(int(d["crashed"].sum()) for d in eps)
            n = sum(len(d) for d in eps)
            lo, hi = wilson_interval(k, n) if n else (math.nan, math.nan)
            rows.append({"network": net, "world": world, "unseen": world in looks, "crashes": k, "episodes": n,
                         "rate": k / n if n else math.nan, "wilson_lo": lo, "wilson_hi": hi,
                         "time_s": float(np.mean([d["time_s"].mean() for d in eps])) if eps else math.nan})
    num = pd.DataFrame(rows)
    disp = pd.DataFrame({"network": [label(n) for n in data]})
    for world in [*seasons, *looks]:
        sub = num[num.world == world].set_index("network") if len(num) else pd.DataFrame()
        disp[f"{world}{' (unseen)' if world in looks else ''}"] = [
            DASH if n not in sub.index or sub.loc[n, "episodes"] == 0 else
            f"{sub.loc[n, 'rate']:.2f} ({sub.loc[n, 'crashes']}/{sub.loc[n, 'episodes']}) "
            f"[{sub.loc[n, 'wilson_lo']:.2f}, {sub.loc[n, 'wilson_hi']:.2f}]" for n in data]
    return num, disp


# ------------------------------------------------------------------------------------ claim tests
def breaking_test(ra: list[RunData], rb: list[RunData], data, family: str, direction: str, target: float,
                  alpha: float, n_boot: int, seed: int) -> dict:
    """A − B of breaking points on ``family`` (seasons pooled). Decides: the Welch t interval over the seeds'
    own breaking points where every seed of both sides breaks within the ladder (seeds as the unit; coverage
    0.945-0.97 measured, synbench.metrics.breaking); else the two-level bootstrap of the pooled crossings."""
    lv = levels_of(data, family)
    pa, pb = ladder_counts(ra, family, lv), ladder_counts(rb, family, lv)
    r = B.breaking_point_diff(pa, pb, lv, target, n_boot, 1 - alpha, seed)
    sa = [B.breaking_point(lv, k, n, target) for k, n in pa]
    sb = [B.breaking_point(lv, k, n, target) for k, n in pb]
    out = {"n_a": int(sum(n.sum() for _, n in pa)), "n_b": int(sum(n.sum() for _, n in pb)), "estimate": r["diff"]}
    finite = all(np.isfinite(sa + sb)) and len(sa) >= 2 and len(sb) >= 2
    per = (f"per-seed breaking points {', '.join(f'{v:.3g}' for v in sa)} vs {', '.join(f'{v:.3g}' for v in sb)}; "
           f"pooled {_g(r['point_a'], lv)} vs {_g(r['point_b'], lv)}")
    if finite:
        lo, hi = welch_interval(sa, sb, 1 - alpha)
        out.update(estimate=float(np.mean(sa) - np.mean(sb)), lo=lo, hi=hi, p_test=welch_p(sa, sb),
                   test=f"Welch t interval over seeds' breaking points, {1 - alpha:.0%}", df=_welch_df(sa, sb))
        out["note"] = per + f"; pooled-crossing bootstrap [{_g(r['lo'], lv)}, {_g(r['hi'], lv)}]"
    else:
        out.update(lo=r["lo"], hi=r["hi"], p=r["p_less"] if direction == "less" else r["p_greater"],
                   p_test=two_sided(r["p_less"], r["p_greater"]),
                   test=f"bootstrap (seeds, then episodes) {1 - alpha:.0%} interval of the pooled crossings")
        why = "a seed never reaches the target within the ladder" if len(sa) >= 2 and len(sb) >= 2 else "< 2 seeds a side"
        out["note"] = per + f"; {why}: the pooled-crossing bootstrap decides (dropped replicates " \
                            f"{r['dropped_share']:.0%})"
    return out


def survival_test(ra, rb, data, family: str, direction: str, alpha: float, n_boot: int, seed: int) -> dict:
    """A − B of the restricted mean time driven before a crash (s, censored at the episode's end) at the
    severity of ``family`` nearest 50 % crashes: Welch over the seeds' RMSTs; the log-rank p on pooled
    episodes beside it."""
    level = severity_near_half(data, family)
    if not np.isfinite(level):
        return {"note": "no stress episodes"}
    ea, eb = ladder_episodes(ra, family, level), ladder_episodes(rb, family, level)
    if not ea or not eb:
        return {"note": "no stress episodes"}
    horizon = float(min(d["horizon_s"].max() for d in ea + eb))
    per_a = [(d["time_s"].to_numpy(float), d["crashed"].to_numpy(bool)) for d in ea]
    per_b = [(d["time_s"].to_numpy(float), d["crashed"].to_numpy(bool)) for d in eb]
    r = B.rmst_diff(per_a, per_b, horizon, n_boot, 1 - alpha, seed)
    ta, ca = np.concatenate([t for t, _ in per_a]), np.concatenate([c for _, c in per_a])
    tb, cb = np.concatenate([t for t, _ in per_b]), np.concatenate([c for _, c in per_b])
    lr = B.logrank_pooled(ta, ca, tb, cb, "less" if direction == "greater" else "greater")
    out = {"n_a": int(ta.size), "n_b": int(tb.size), "estimate": r["diff"], "level": level}
    note = (f"at {family} {level:g}; RMST {np.mean(r['rmst_a']):.1f} vs {np.mean(r['rmst_b']):.1f} s of {horizon:g}; "
            f"crashed {int(ca.sum())}/{ca.size} vs {int(cb.sum())}/{cb.size}; log-rank on pooled episodes p = "
            f"{lr['pvalue']:.3g} (claimed side)")
    if len(per_a) >= 2 and len(per_b) >= 2:
        out.update(lo=r["welch_lo"], hi=r["welch_hi"], p_test=welch_p(r["rmst_a"], r["rmst_b"]), test=f"Welch t interval over seeds' RMST, {1 - alpha:.0%}",
                   df=_welch_df(r["rmst_a"], r["rmst_b"]))
    else:
        out.update(lo=r["boot_lo"], hi=r["boot_hi"], p=r["p_less"] if direction == "less" else r["p_greater"],
                   p_test=two_sided(r["p_less"], r["p_greater"]),
                   test=f"bootstrap (seeds, then episodes) {1 - alpha:.0%} interval (< 2 seeds a side)")
    out["note"] = note
    return out


def similarity_test(ra, rb, data, family: str, alpha: float, n_boot: int, seed: int, interval: str = "welch") -> dict:
    """A − B of trajectory similarity to the clean run at the severity of ``family`` nearest 50 % crashes, by the
    seed-level interval ``interval`` (synbench.metrics.seed_tests; a crashed episode's similarity is over the
    steps it drove)."""
    level = severity_near_half(data, family)
    ga = [d["similarity"].to_numpy(float) for d in ladder_episodes(ra, family, level)] if np.isfinite(level) else []
    gb = [d["similarity"].to_numpy(float) for d in ladder_episodes(rb, family, level)] if np.isfinite(level) else []
    r = seed_interval(ga, gb, "greater", alpha, interval, n_boot, seed)
    where = f"at {family} {level:g}" if np.isfinite(level) else "no stress episodes"
    return {**r, "note": "; ".join(x for x in (where, r["note"]) if x)}


def mce_test(ra, rb, data, alpha: float, n_boot: int, seed: int, interval: str = "welch") -> dict:
    """mCE of A against B as the reference (the mean over corruption families of Σ_s crash_A / Σ_s crash_B) with
    breaking.mce_interval's interval: ``interval`` welch (report.interval's default: over seeds, on log mCE) or
    bootstrap (seeds, then episodes). Below 1, A crashes less than B across the corruptions. The estimate and
    interval are mCE − 1."""
    fams = [f for f in families_of(data) if f != NOISE]
    fa, fb, used = [], [], []
    for fam in fams:
        lv = levels_of(data, fam)
        pa, pb = ladder_counts(ra, fam, lv), ladder_counts(rb, fam, lv)
        if pa and pb:
            fa.append((np.array([k for k, _ in pa]), np.array([n for _, n in pa])))
            fb.append((np.array([k for k, _ in pb]), np.array([n for _, n in pb])))
            used.append(fam)
    if not used:
        return {"note": "no corruption ladders"}
    r = B.mce_interval(fa, fb, 1 - alpha, interval, n_boot, seed)
    m = r["mce"]
    how = ("Welch t interval over seeds of log mCE" if interval == "welch"
           else "bootstrap (seeds, then episodes) interval of mCE")
    n_a, n_b = (int(sum(n.sum() for _, n in side)) for side in (fa, fb))   # episodes of every family's curve, clean run included
    return {"estimate": m - 1, "lo": r["lo"] - 1, "hi": r["hi"] - 1, "n_a": n_a, "n_b": n_b, "df": r["df"],
            "p": r["p_less"], "p_test": two_sided(r["p_less"], r["p_greater"]),
            "test": f"{how} ({len(ra)} vs {len(rb)} seeds), {1 - alpha:.0%}, as mCE − 1",
            "note": f"mCE {m:.2f} over {r['families']} corruption families ({', '.join(used)}), B the reference"}


def _boot_rates(per: list[tuple], rng: np.random.Generator, n_boot: int) -> np.ndarray:
    """(n_boot, L) pooled crash rates of seeds resampled with replacement, then episodes (B.boot_counts)."""
    k, n = B.boot_counts(np.array([k for k, _ in per], float), np.array([n for _, n in per], float), rng, n_boot)
    return np.where(n > 0, k / np.maximum(n, 1), np.nan)


def _welch_df(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return B.welch_df(float(a.std(ddof=1)), a.size, float(b.std(ddof=1)), b.size)


def _g(v: float, lv: np.ndarray) -> str:
    return f"> {lv[-1]:g}" if math.isinf(v) else "n/a" if not np.isfinite(v) else f"{v:.3g}"


# ------------------------------------------------------------------------------------------ figures
def crash_curves_figure(data, path, n_boot: int, seed: int):
    """Crash likelihood against severity per network (pooled over seeds, with the 95 % two-level bootstrap
    band over seeds, then episodes), one panel per family and season; x: the ladder's levels, evenly spaced."""
    from synbench.report.figures import _plt, _save
    fams, seasons = families_of(data), seasons_of(data)
    if not fams:
        return None
    plt = _plt()
    fig, axes = plt.subplots(len(seasons), len(fams), figsize=(2.3 * len(fams), 2.2 * len(seasons) + 0.6),
                             squeeze=False, sharey=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    rng = np.random.default_rng(seed)
    for i, season in enumerate(seasons):
        for j, fam in enumerate(fams):
            ax = axes[i][j]
            lv = levels_of(data, fam)
            drawn = False
            for c, (net, runs) in zip(colours, data.items()):
                per = ladder_counts(runs, fam, lv, season)
                if not per:
                    continue
                drawn = True
                reps = _boot_rates(per, rng, n_boot)
                lo, hi = np.nanquantile(reps, [0.025, 0.975], axis=0)
                x = np.arange(lv.size)      # severity index (0: clean), as ImageNet-C plots: ladders are not linear
                ax.fill_between(x, lo, hi, color=c, alpha=0.15, lw=0)
                ax.plot(x, _rates(per), "o-", color=c, ms=2.5, lw=1, label=label(net) if i == j == 0 else None)
            ax.set_title(f"{fam}, {season}", fontsize=8)
            if not drawn:       # a ladder of one season only (fog: summer's scene)
                ax.set_axis_off()
                ax.text(0.5, 0.5, f"not driven\nin {season}", ha="center", va="center", fontsize=8, color="0.4",
                        transform=ax.transAxes)
                continue
            ax.set_xticks(np.arange(lv.size), [f"{v:.4g}" for v in lv], fontsize=6, rotation=90 if lv.size > 7 else 0)
            ax.axhline(0.5, color="k", lw=0.5, ls=":")
            ax.tick_params(axis="y", labelsize=7)
            ax.set_ylim(-0.02, 1.02)
    for ax in axes[:, 0]:
        ax.set_ylabel("crash likelihood", fontsize=7)
    fig.legend(fontsize=7, loc="lower center", ncol=len(data), bbox_to_anchor=(0.5, -0.02))
    fig.suptitle("crash likelihood against severity (pooled over seeds; bands: 95 % bootstrap over seeds, then "
                 "episodes; dotted: 50 %)", fontsize=8)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return _save(fig, path)


def survival_figure(data, path):
    """Kaplan-Meier curves of time driven before a crash, per network, at each family's severity nearest 50 %
    crashes (seasons and seeds pooled), one panel per family."""
    from synbench.report.figures import _plt, _save
    fams = families_of(data)
    if not fams:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(fams), figsize=(2.3 * len(fams), 2.5), squeeze=False, sharey=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j, fam in enumerate(fams):
        ax = axes[0][j]
        level = severity_near_half(data, fam)
        for c, (net, runs) in zip(colours, data.items()):
            eps = ladder_episodes(runs, fam, level) if np.isfinite(level) else []
            if not eps:
                continue
            d = pd.concat(eps)
            t, s = B.km_curve(d["time_s"].to_numpy(float), d["crashed"].to_numpy(bool))
            ax.step(np.r_[0, t], np.r_[1, s], where="post", color=c, lw=1, label=label(net) if j == 0 else None)
        ax.set_title(f"{fam} {level:g}", fontsize=8)
        ax.set_xlabel("time driven (s)", fontsize=7)
        ax.tick_params(labelsize=7)
        ax.set_ylim(-0.02, 1.02)
    axes[0][0].set_ylabel("share not yet crashed", fontsize=7)
    fig.legend(fontsize=7, loc="lower center", ncol=len(data), bbox_to_anchor=(0.5, -0.05))
    fig.suptitle("Kaplan-Meier: time to a crash at each family's severity nearest 50 % crashes "
                 "(seeds and seasons pooled; censored at the episode's end)", fontsize=8)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    return _save(fig, path)
