"""report stage: every run of the experiment -> results/report.md, report.html, figures/, tables/.

Tables I-V beside the paper's numbers (docs/science.md §6), the SSIM table, a training-convergence table (one row
per network x seed; still-falling and outlier instances are named above the claims), the figures of the other
stages, and a claims section: for each of the paper's claims, whether this project's runs support it,
contradict it or cannot tell, with the test used (synbench.report.claims). With Chromium installed
(report.screenshot), report.png beside report.html is the first screen as a browser draws it. The runs are the
preset's ``networks`` x ``seeds`` under paths.runs; a missing artifact leaves a gap ("—"), never a
number. Each output file is written atomically; report.md is written last.
"""
from __future__ import annotations

import datetime as _dt
import subprocess
from pathlib import Path

import pandas as pd
from omegaconf import DictConfig

import synbench
from synbench import console
from synbench.errors import UserError
from synbench.io import atomic_path, git_revision, refuse_overwrite, write_parquet
from synbench.networks import label, network_id, networks_of
from synbench.report import figures as figs
from synbench.report import stress as ST
from synbench.report import tables as T
from synbench.metrics.seed_tests import INTERVALS
from synbench.report.claims import CRASH_MODES, MIN_SEEDS, WITHIN, describe_test, evaluate_claims
from synbench.report.replication import compare_claims, compare_tests, load_compare
from synbench.report.collect import built_counts, load_experiment, load_holdout, load_references
from synbench.report.html import to_html, to_markdown

ARTIFACTS = ("counts", "history", "evaluate", "episodes", "ssim")


def _settings(cfg: DictConfig) -> dict:
    rc = cfg.report
    if str(rc.crash_test) not in CRASH_MODES:
        raise UserError(f"config key report.crash_test={rc.crash_test!r}; valid: {', '.join(CRASH_MODES)}")
    if str(rc.interval) not in INTERVALS:
        raise UserError(f"config key report.interval={rc.interval!r}; valid: {', '.join(INTERVALS)}")
    if not 0 < float(rc.alpha) < 1:
        raise UserError(f"config key report.alpha={rc.alpha}: must lie in (0, 1)")
    if int(rc.n_boot) < 100:
        raise UserError(f"config key report.n_boot={rc.n_boot}: need at least 100 replicates")
    tol, factor = float(rc.get("converge_tol", 0.02)), float(rc.get("outlier_factor", 1.5))
    if not tol >= 0:
        raise UserError(f"config key report.converge_tol={tol}: must be >= 0 (a relative improvement)")
    if not factor >= 1:
        raise UserError(f"config key report.outlier_factor={factor}: must be >= 1 (times the network's median)")
    return {"alpha": float(rc.alpha), "crash_test": str(rc.crash_test), "multiplicity": str(rc.multiplicity),
            "interval": str(rc.interval),
            "n_boot": int(rc.n_boot),
            "seed": int(rc.boot_seed), "noisy": float(rc.noisy_level), "converge_tol": tol, "outlier_factor": factor}


#: report.multiplicity -> its name in the report
ADJ_NAMES = {"holm": "Holm", "bh": "Benjamini-Hochberg", "none": "unadjusted"}
#: the columns that make a claim test distinct (two claims may share one)
TEST_KEYS = ["metric", "a", "b", "direction", "noise", "season", "family"]


def _multiplicity_rule(st: dict, m: int) -> str:
    """The rule line's clause on the adjustment for the number of tests."""
    if st["multiplicity"] == "none":
        return "No correction for multiple comparisons (report.multiplicity=none): read each interval on its own."
    what = {"holm": "Holm's step-down, which keeps the chance of any false verdict among them at most alpha",
            "bh": "Benjamini-Hochberg, which keeps the expected share of false verdicts among the decided ones at "
                  "most alpha"}[st["multiplicity"]]
    return (f"Adjusted for the number of tests (report.multiplicity={st['multiplicity']}): the two-sided p of each of "
            f"the {m} distinct tests is adjusted by {what}; a verdict stands adjusted only where its adjusted p < "
            f"{st['alpha']:g}, and the adjusted claim verdict is built from those.")


def _ssim_levels(data) -> list[float]:
    lv = {round(float(x), 9) for rs in data.values() for r in rs if r.ssim is not None for x in r.ssim["noise"]}
    return sorted(lv)


def _gaps(data) -> list[str]:
    out = []
    for net, runs in data.items():
        for r in runs:
            missing = [a for a in ARTIFACTS if getattr(r, a) is None]
            if not r.dir.is_dir():
                out.append(f"`{r.dir.name}`: no run folder")
            elif missing:
                out.append(f"`{r.dir.name}`: no {', '.join(missing)}")
            out.extend(r.problems)
    return out


def _no_vista_why(cfg: DictConfig) -> str:
    """Why no run has a simulate-vista/ (one clause for the report, never a silent gap)."""
    v = (cfg.get("reproduce") or {}).get("vista")
    if v is None or str(v.run).lower() == "false" or not v.seeds or not v.seasons:
        return "reproduce.vista is off (run=false, or no seeds / seasons)"
    from synbench.sim.vista_adapter import vista_missing
    why = vista_missing()
    failed = [n for n in cfg.report.get("notes", ()) if str(n).split(" ", 1)[0] in ("trace", "vista")]
    return (f"VISTA cannot run here ({why})" if why else
            f"the step's jobs failed ({failed[0]}; see \"Missing from this run\")" if failed else
            "reproduce's vista stage has not run for these runs")


def run(cfg: DictConfig) -> dict:
    res = Path(cfg.paths.results)
    refuse_overwrite(res / "report.md", bool(cfg.overwrite))
    st = _settings(cfg)
    other = load_compare(cfg.report.compare, res) if cfg.report.get("compare") else None
    data = load_experiment(cfg)
    seasons, levels = T.conditions_of(data)
    seasons = seasons or ["summer", "winter"]
    built = {network_id(**n): None for n in networks_of(cfg)}
    for n in networks_of(cfg):
        net = network_id(**n)
        if not any(r.counts for r in data[net]):
            built[net] = built_counts(n["model"], n["wiring"], n["size"])

    t1 = T.table1(data, built)
    t2 = T.table2(data)
    tc = T.table_convergence(data, st["converge_tol"], st["outlier_factor"])
    refs = load_references(cfg)            # reference drivers: extra rows of Tables III, IV and roadsim-VISTA, no claims
    t3 = T.table3({**data, **refs}, seasons, levels)
    t4l, t4s = T.table4({**data, **refs}, seasons, st["noisy"], st["n_boot"], st["seed"])
    t5 = T.table5(data, seasons, st["n_boot"], st["seed"])
    t6 = T.table_ssim(data, seasons, _ssim_levels(data), st["n_boot"], st["seed"])
    t6abs = T.table_ssim_abs(data, _ssim_levels(data), st["n_boot"], st["seed"])
    tx = T.table_cross_sim({**data, **refs})
    tp = T.table_provenance(data)
    tb = ST.table_breaking(data, float(cfg.stress.target), st["n_boot"], st["seed"])
    tce = ST.table_ce(data)
    tl = ST.table_looks(data)
    held_season, held = load_holdout(cfg)
    th = ST.table_holdout(data, held, held_season, float(cfg.stress.target), st["n_boot"], st["seed"]) \
        if held_season else (pd.DataFrame(), pd.DataFrame())
    tests, claims = evaluate_claims(data, st["alpha"], st["crash_test"], st["n_boot"], st["seed"], st["multiplicity"],
                                    st["interval"])
    tables = {"table1": t1[0], "table2": t2[0], "convergence": tc[0], "table3": t3[0], "table4_lipschitz": t4l[0],
              "table4_similarity": t4s[0], "table5": t5[0], "ssim": t6[0], "ssim_abs": t6abs[0],
              "cross_sim": tx[0], "provenance": tp[0], "breaking_points": tb[0], "corruption_error": tce[0],
              "looks": tl[0], "holdout": th[0], "claim_tests": tests, "claims": claims}
    replication = None
    if other is not None:
        replication = (compare_claims(claims, other[0]), compare_tests(tests, other[1]), str(cfg.report.compare))
        tables.update(replication_claims=replication[0], replication_tests=replication[1])
    for name, df in tables.items():
        write_parquet(df, res / "tables" / f"{name}.parquet", {"kind": f"report_{name}"})

    fig_dir = res / "figures"
    shown: list[tuple[Path, str]] = []
    if bool(cfg.report.figures):
        for p, cap in ((figs.training_curves(data, fig_dir / "training.png"), "Training and validation loss per epoch"),
                       (figs.crash_figure(t3[0], fig_dir / "crashes.png"), "Crash likelihood per condition"),
                       (figs.prediction_figure(data, fig_dir / "pred_vs_true.png"),
                        "Predicted against true curvature on held-out frames, every seed (a ceiling on the "
                        "output shows as a flat tail)"),
                       (ST.crash_curves_figure(data, fig_dir / "stress_curves.png", st["n_boot"], st["seed"]),
                        "Crash likelihood against severity on every stress ladder, per network and season"),
                       (ST.survival_figure(data, fig_dir / "stress_survival.png"),
                        "Time driven before a crash at each ladder's severity nearest 50 % crashes (Kaplan-Meier)")):
            if p:
                shown.append((p, cap))
        shown += figs.stage_figures(data, fig_dir)
        mine = {p.name for p, _ in shown}
        shown += [(p, f"{p.stem} (from another stage)") for p in sorted(fig_dir.glob("*.png")) if p.name not in mine]

    blocks = _document(cfg, st, data, seasons, levels, t1, t2, t3, t4l, t4s, t5, t6, t6abs, tests, claims, shown,
                       res, tx, tc, tp, (tb, tce, tl, th, held_season), replication)
    shot = None
    if bool(cfg.report.html):
        with atomic_path(res / "report.html") as tmp:
            tmp.write_text(to_html(blocks, f"synbench report ({cfg.experiment_name})"))
        shot = _screenshot(cfg, res / "report.html", res / "report.png")
    with atomic_path(res / "report.md") as tmp:
        tmp.write_text(to_markdown(blocks))
    verdicts = dict(zip(claims["claim"], claims["verdict"]))
    n_runs = sum(r.dir.is_dir() for rs in data.values() for r in rs)
    if not n_runs:
        console.err.print(f"[yellow]warning[/] no runs under {cfg.paths.runs} for this preset's networks and seeds: "
                          "the report says so at its top", soft_wrap=True)
    console.out.print(f"[green]report[/] {res / 'report.md'}: {n_runs} runs, {len(shown)} figures, claims "
                      + ", ".join(f"{k}={v}" for k, v in verdicts.items()))
    return {"report": str(res / "report.md"), "html": str(res / "report.html") if cfg.report.html else None,
            "screenshot": str(shot) if shot else None,
            "runs": n_runs, "figures": [str(p) for p, _ in shown], "claims": verdicts,
            "claims_adjusted": dict(zip(claims["claim"], claims["verdict_adj"])),
            "replication": None if replication is None else dict(zip(replication[0]["claim"], replication[0]["status"])),
            "gaps": len(_gaps(data))}


def _screenshot(cfg: DictConfig, page: Path, png: Path) -> Path | None:
    """report.png: the first screen of report.html in headless Chromium (report.screenshot: auto | true | false)."""
    from synbench.report.browser import find_chromium, screenshot

    mode = str(cfg.report.get("screenshot", "auto")).lower()
    if mode not in ("auto", "true", "false"):
        raise UserError(f"config key report.screenshot={mode!r}; valid: auto, true, false")
    if mode == "false":
        return None
    chromium = find_chromium()
    if chromium is None:
        if mode == "true":
            raise UserError("report.screenshot=true needs Chromium (apt-get install chromium, or SYNBENCH_CHROMIUM=PATH)")
        console.err.print(f"[yellow]skipped[/] {png.name}: no chromium on PATH (apt-get install chromium)")
        return None
    try:
        return screenshot(page, png, chromium)
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as e:
        if mode == "true":
            raise
        console.err.print(f"[yellow]skipped[/] {png.name}: {e}", soft_wrap=True)
        return None


def _interval_name(st: dict) -> str:
    """The seed-level interval of ``report.interval``, in words, with its measured coverage."""
    return {"welch": "Welch's t interval over the per-seed means (seeds as the unit; coverage 0.94-0.97 at 5 seeds "
                     "a side, measured by simulation)",
            "bootstrap": "the two-level percentile bootstrap over seeds, then episodes or frames (report.interval="
                         "bootstrap; coverage 0.88-0.99 at 5 seeds a side, below 0.93 where the seeds differ)"}[st["interval"]]


def _crash_rule(st: dict) -> str:
    """The rule line's clause on crash tests, for ``report.crash_test``."""
    if st["crash_test"] == "seeds":
        return (f"Crash likelihood is tested like every other closed-loop metric, with the trained instance as the "
                f"unit of evidence: {_interval_name(st)}, on each seed's crash likelihood, gives the "
                f"{1 - st['alpha']:.0%} interval of the difference; {WITHIN.capitalize()}'s exact p on the "
                f"episodes pooled over seeds, which counts one instance's episodes as independent evidence, is "
                f"shown in the note as the within-instance figure and decides only where a side has fewer than "
                f"{MIN_SEEDS} seeds (the row says so). ")
    return (f"Crash likelihood is tested by {st['crash_test'].capitalize()}'s one-sided exact test on the episodes "
            f"pooled over seeds (report.crash_test={st['crash_test']}): supports when p < {st['alpha']:g}, "
            "contradicts when the opposite test's p is; it counts one trained instance's episodes as independent "
            "evidence about the network type. ")


def _flag_block(st: dict, tc) -> tuple:
    """The line above the claims table naming the flagged trained instances (table_convergence)."""
    if tc is None or not len(tc[0]) or tc[0]["epochs"].max() == 0:
        return ("p", "Training convergence: no run has a history.parquet, so no instance could be checked.")
    lines = T.flagged_instances(tc[0])
    if not lines:
        return ("p", f"Training convergence: no trained instance is flagged (still falling by more than "
                     f"{st['converge_tol']:.0%} at its last epoch, or best val MSE above {st['outlier_factor']:g}× "
                     "its network's median); see the convergence table.")
    return ("p", "Training convergence — flagged trained instances (read the verdicts on their networks with them "
                 "in mind): " + "; ".join(lines) + ". See the convergence table.")


def _replication_blocks(rc: pd.DataFrame, rt: pd.DataFrame, where: str) -> list:
    """The claims and tests beside another study's (report.compare)."""
    n_rep = int((rc["status"] == "replicated").sum())
    fragile = list(rc.loc[rc["status"] == "fragile", "claim"])
    disp = rc.rename(columns={"verdict": "verdict here", "verdict_other": "verdict there", "verdict_adj": "adjusted here",
                              "verdict_adj_other": "adjusted there"}).astype(str)
    flips = rt[rt["compared"] & ~rt["agree"]]
    n_cmp = int(rt["compared"].sum())

    def iv(r, sfx=""):
        if pd.isna(r.get("estimate" + sfx)):
            return T.DASH
        return f"{T._f(r['estimate' + sfx], 4)} [{T._f(r['lo' + sfx], 4)}, {T._f(r['hi' + sfx], 4)}]"

    rows = [{"claim": r["claim"], "test of": describe_test(r), "here": iv(r), "verdict here": r["verdict"],
             "there": iv(r, "_other"), "verdict there": str(r["verdict_other"]) if pd.notna(r["verdict_other"])
             else "not in the other study"} for _, r in flips.iterrows()]
    b = [("h", 2, "Replication"),
         ("p", f"Beside the study whose report is in `{where}` (report.compare): {n_rep} of {len(rc)} claims have the "
               "same verdict in both (replicated)" + (f"; fragile: {', '.join(fragile)}" if fragile else "") +
               f". {int(rt['agree'].sum())} of {n_cmp} test rows that both studies tested agree"
               + (f" (the other {len(rt) - n_cmp}: not tested in one of them)" if n_cmp < len(rt) else "") + "."),
         ("table", disp, "Each claim's raw and adjusted verdicts in this study and the other; fragile: the raw verdicts "
                         "differ, so the verdict is not a finding of either study alone.")]
    if rows:
        b.append(("table", pd.DataFrame(rows), "The tests whose verdicts differ: estimate [interval] of A − B in each study."))
    return b


def _stress_blocks(cfg, st, data, stress) -> list:
    """The robustness section: breaking points, corruption errors, unseen looks (the stress stage)."""
    tb, tce, tl, th, held_season = stress
    b: list[tuple] = [("h", 2, "Where each network breaks — severity ladders (stress stage)")]
    if tb is None or not len(tb[0]):
        return b + [("p", "No stress runs were found (runs/<run>/stress/): the stress stage has not run for these "
                          "runs (`synbench stress`, or reproduce with stress among reproduce.stages).")]
    from synbench.perception.corruptions import FAMILIES
    units = "; ".join(f"{f}: {FAMILIES[f].unit}, levels {', '.join(f'{v:g}' for v in ST.levels_of(data, f)[1:])}"
                      for f in ST.families_of(data) if f in FAMILIES)
    noise = ", ".join(f"{v:g}" for v in ST.levels_of(data, ST.NOISE)[1:])
    fog = ", ".join(f"{1000 / v:g}" for v in ST.levels_of(data, ST.FOG)[1:][::-1])
    if fog:
        units = f"fog: summer's scene at visibility {fog} m, level 1000 / visibility (1/km); " + units
    target = float(cfg.stress.target)
    b += [("p", f"Every trained instance drove each ladder: the clean run, camera noise (std {noise} on [0, 1] pixels) "
                f"and camera corruptions ({units}); episode e is the same road, spawn and draw at every severity. "
                f"The breaking point is the severity where the isotonic (non-decreasing) crash curve pooled over seeds "
                f"crosses {target:.0%} crashes, interpolated linearly between ladder levels; \"> top\": not reached "
                "within the ladder; \"(< first)\": crossed between the clean run and the ladder's first severity. Each network's first row pools both seasons (what the claims test), then one row per "
                "season: a ladder that breaks one season long before the other (overexposure: the white winter verge "
                "saturates first) has its pooled crossing where that season fails."),
          ("table", tb[1], "Breaking point [95 % two-level bootstrap interval: seeds, then episodes] per network, "
                           "seasons and ladder (tables/breaking_points.parquet adds the seed-level t interval and each "
                           "seed's own breaking point). Last column: the lowest crash likelihood any ladder reaches at "
                           "its top severity (>= 0.9: every ladder drove this network to failure)."),
          ("table", tce[1], "Corruption error (ImageNet-C's form): Σ over a ladder's severities of the crash likelihood "
                            f"over that of {label(ST.REFERENCE)}; mCE: the mean over the corruption families (camera "
                            "noise not averaged in). Below 1: crashes less than the reference.")
          if len(tce[0]) else ("p", f"No corruption error: {label(ST.REFERENCE)}, the reference, is not in this experiment."),
          ("table", tl[1], "Crash likelihood clean in each season and in roadsim looks training never saw (the same roads "
                           "and spawns), crashed / episodes pooled over seeds [95 % Wilson interval].")]
    if held_season:
        b.append(("table", th[1], f"Season hold-out (reproduce.holdout={held_season}): breaking points in the season "
                                  f"training left out, for each network trained on {held_season} alone "
                                  "(runs/<run>-" + held_season + "only/) beside the same network trained on both.")
                 if th is not None and len(th[1]) else
                 ("p", f"Season hold-out (reproduce.holdout={held_season}): no hold-out run has stress outputs yet."))
    return b


def _document(cfg, st, data, seasons, levels, t1, t2, t3, t4l, t4s, t5, t6, t6abs, tests, claims, shown,
              res, tx=None, tc=None, tp=None, stress=None, replication=None) -> list:
    alpha = st["alpha"]
    seeds = sorted({r.seed for rs in data.values() for r in rs})
    noise_note = ("the level is the standard deviation of Gaussian noise on [0, 1] pixels (lineage code)"
                  if str(cfg.simulate.get("noise_parameter", "std")) == "std" else
                  "the level is the variance of Gaussian noise on [0, 1] pixels (the paper's text)")
    b: list[tuple] = [
        ("h", 1, f"synbench report — experiment `{cfg.experiment_name}`"),
        ("p", f"Generated {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC by synbench {synbench.__version__} "
              f"(git {git_revision() or 'unknown'}). Networks: {', '.join(label(n) for n in data)}; seeds: "
              f"{', '.join(map(str, seeds))}. Seasons: {', '.join(seasons)}; noise levels: "
              f"{', '.join(f'{v:g}' for v in levels) or 'none'} ({noise_note})."),
        ("p", "Every measured column is computed from this project's own runs; columns marked (paper) are the "
              "published numbers of Farsang et al., shown for comparison only. Our world (roadsim) is not the "
              "paper's (VISTA on real recordings), so absolute values differ; the claims section tests the "
              "paper's orderings on our data."),
        *([("p", f"**No runs were found** under `{cfg.paths.runs}` for this preset's networks and seeds: every "
                 "table below is empty and every claim is \"not tested\". "
                 "Run `synbench reproduce` (or the stages) with this root first.")]
          if not any(r.dir.is_dir() for rs in data.values() for r in rs) else []),
        *([("h", 2, "Missing from this run"), ("ul", [str(n) for n in cfg.report.notes])]
          if cfg.report.get("notes") else []),
        ("h", 2, "Claims"),
        ("p", f"Rule: a test supports a claim when its {1 - alpha:.0%} interval of the difference A − B excludes 0 on "
              f"the claimed side (closed-loop metrics: {_interval_name(st)}; open-loop MSE: Welch t over seeds); it "
              "contradicts when it excludes 0 on the other side; otherwise we "
              "cannot tell; a test with no data on a side is not tested. " + _crash_rule(st) + "A claim is supported when some test supports it and none "
              "contradicts (mixed: both). " + _multiplicity_rule(st, len(tests.drop_duplicates(TEST_KEYS)))
              + (" With one seed per network the tests compare trained instances: seed-to-seed variation is not "
                 "captured and open-loop claims cannot be tested." if len(seeds) < 2 else "")),
        _flag_block(st, tc),
        ("table", claims[["claim", "text", "where", "verdict", "verdict_adj", "supports", "contradicts", "cannot_tell",
                 "not_tested"]]
         .rename(columns={"verdict_adj": f"verdict, {ADJ_NAMES[st['multiplicity']]}"}).astype(str),
         "supports / contradicts / cannot_tell / not_tested count the raw verdicts of the claim's tests (not tested: "
         "no data on a side, e.g. a network not in this experiment)."),
    ]
    rows = []
    for _, r in tests.iterrows():
        est = T._f(r["estimate"], 4)
        iv = f"[{T._f(r['lo'], 4)}, {T._f(r['hi'], 4)}]" if pd.notna(r["lo"]) else T.DASH
        rows.append({"claim": r["claim"], "test of": describe_test(r), "difference A − B": est, "interval": iv,
                     "p": T.DASH if pd.isna(r["p_test"]) else f"{r['p_test']:.3g}",
                     "p adjusted": T.DASH if pd.isna(r["p_adj"]) else f"{r['p_adj']:.3g}", "n A/B": f"{r['n_a']}/{r['n_b']}",
                     "detectable": T.DASH if pd.isna(r.get("detectable")) else f"{r['detectable']:.3g}",
                     "test": r["test"], "verdict": r["verdict"], "adjusted verdict": r["verdict_adj"],
                     "note": r["note"]})
    b.append(("table", pd.DataFrame(rows), "Each test of each claim. Crash differences are in likelihood; "
              "p: the p whose being below alpha decides the raw verdict (two-sided, of the test the interval inverts; "
              "bootstrap rows: twice the smaller share of replicates on one side of 0); p adjusted: "
              f"{ADJ_NAMES[st['multiplicity']]}; a crash row's note gives "
              "how its crashes spread over seeds and the one-sided exact p on the episodes pooled over seeds. Detectable: for a "
              "\"cannot tell\" row, the smallest |A − B| its sample could have detected (two-sided, alpha "
              f"{alpha:g}, power 0.8, seeds as the unit). Rows marked stress are on the stress stage's ladders."))
    if replication is not None:
        b += _replication_blocks(*replication)
    b += [
        ("h", 2, "Table I — network sizes"),
        ("table", t1[1], "Neurons, synapses and trainable cell parameters counted from the wiring (input and output "
                         "affine maps excluded, as in the paper)."),
        ("h", 2, "Table II — open-loop error on held-out roads"),
        ("table", t2[1], "MSE and weighted MSE (scaled labels, curvature × 1000): mean ± std over seeds "
                         "[95 % t interval over seeds]. The paper's: 5 models each, validation set. synbench's "
                         "weighted MSE (Σw·se/Σw) and the paper's are different quantities: the paper's numbers "
                         "sit beside its own (commented-out) formula, which divides by the |V| frames once more. Slope: least-squares slope of predicted on "
                         "true curvature over the held-out frames (1: the output follows the road's curvature over "
                         "its whole range)."),
        ("h", 2, "Training convergence — one row per trained instance"),
        ("table", tc[1] if tc is not None else pd.DataFrame(), "From each run's history.parquet: epochs trained, the "
                  "best epoch (its weights are the checkpoint every other stage uses) and its validation MSE (scaled "
                  "labels), the last epoch's relative improvement over the best of the epochs before it, and that best "
                  "val MSE over the median of the network's seeds. Flags: still falling = the best epoch is the last "
                  f"and improved on the best before it by more than {st['converge_tol']:.0%} (report.converge_tol); "
                  f"outlier = best val MSE above {st['outlier_factor']:g}× the network's median "
                  "(report.outlier_factor)."),
        ("h", 2, "Table III — crash likelihood in closed loop"),
        ("table", t3[1], "Crashed episodes / episodes pooled over seeds [95 % Wilson interval]; S summer, W winter, "
                         "column = noise level. The paper: 125 episodes per cell. The reference drivers drive the "
                         "same roads from the same spawns with privileged state (no camera, so noise does not "
                         "reach them): the noise-free expert, the road's curvature ahead alone, and a zero command."),
        ("h", 2, "roadsim beside VISTA — the same policies in both worlds"),
        ("table", tx[1], "Crash likelihood, crashed episodes / episodes pooled over the seeds that drove in VISTA "
                         "(both worlds: the same policies) [95 % Wilson interval], and crashes per km driven (the "
                         "metric of VISTA's benchmarks), per network and noise level: roadsim's test roads (in the "
                         "season the traces are labelled with) beside VISTA driving traces exported from roadsim's "
                         "held-out recording (`synbench export-trace`, then `synbench simulate sim=vista`). The two "
                         "worlds' episodes differ in length (km/episode), so crashes per km is the comparable figure. "
                         "Lane offset rms: the mean over episodes of each episode's RMS offset from the lane centre "
                         "(m), recovery from the spawn offset included; it compares drivers within a world (roadsim's "
                         "episodes are longer). "
                         "VISTA's columns use synbench's rule on the lane-centre offsets, as roadsim; \"VISTA's rule\" "
                         "is VISTA's own, from the recorded path, up to synbench's crash (where the car stops). "
                         "Episodes that reached the end of their trace early are counted apart (cut short), never as safe. "
                         "The reference rows drive both worlds noise-free from the same spawns (in VISTA on the same "
                         "traces and start frames as the networks) with privileged state and no camera: the expert "
                         "(roadsim's gains; in VISTA the recorded curvature ahead plus feedback on the lane-centre "
                         "offsets), the curvature ahead alone, and a zero command. An expert that crashes in a world "
                         "says the world, not the policy, is at fault; the zero command is the floor.")
        if tx is not None and len(tx[0]) else
        ("p", f"No VISTA runs were found (runs/<run>/simulate-vista/): {_no_vista_why(cfg)}. The roadsim-VISTA "
              "comparison needs `synbench export-trace` and `synbench simulate sim=vista 'sim.traces=[...]'` per "
              "network and seed (`synbench reproduce` runs them: reproduce.vista)."),
        *_stress_blocks(cfg, st, data, stress or (None, None, None, None, None)),
        ("h", 2, "Table IV — smoothness and trajectory similarity"),
        ("table", t4l[1], f"Lipschitz constant of the predicted curvature (1/m per s): mean ± std over episodes "
                          f"[95 % bootstrap interval of the mean], noise-free and at noise {st['noisy']:g}; over "
                          f"the whole episode (the paper's definition) and, beside it, after the first "
                          f"{int(cfg.simulate.lipschitz_warmup_steps)} steps (simulate.lipschitz_warmup_steps)."),
        ("table", t4s[1], f"Similarity of the trajectory clean vs noise {st['noisy']:g} (Pearson correlation of the "
                          "driven curvature series): mean ± std over episodes [95 % bootstrap interval]."),
        ("h", 2, "Table V — neural activity and road curvature"),
        ("table", t5[1], "Mean over neurons of |Pearson(x_i, road curvature)|, noise-free: mean ± std over episodes "
                         "[95 % bootstrap interval]."),
        ("h", 2, "SSIM of saliency under noise (the paper's SSIM figure)"),
        ("table", t6[1], "SSIM between clean and noisy VisualBackprop maps of the same frame: mean ± std over frames "
                         "[95 % bootstrap interval]. The paper gives these only as a bar plot. Maps as "
                         f"saliency.abs={str(bool(cfg.saliency.abs)).lower()} makes them (false: the lineage code, "
                         "no absolute value; true: the paper's text, |a| at the input)."),
        ("table", t6abs[1], "The same SSIM under both saliency.abs settings, seasons pooled, from each run's raw "
                            "(unscaled) masks: mean ± std over frames [95 % bootstrap interval]."),
        ("h", 2, "Figures"),
    ]
    for p, cap in shown:
        b.append(("img", str(Path(p).relative_to(res)), cap))
    if not shown:
        b.append(("p", "No figures were found or drawn."))
    b += [("h", 2, "Provenance"),
          ("table", tp[1], "What computed each stage's outputs, as the runs recorded it (not the machine that wrote "
                           "this report): synbench's version and git commit (dirty: uncommitted changes), the CPU, "
                           "the ISA flags that choose torch's and oneDNN's numerical paths, torch's threads, the "
                           "conv head's precision path, and the numerical libraries; one row per distinct "
                           "combination, with the runs that share it. — : not recorded (a run made before synbench "
                           "recorded it).")
          if tp is not None and len(tp[0]) else ("p", "Provenance: no run has recorded outputs yet.")]
    gaps = _gaps(data)
    b += [("h", 2, "Gaps"), ("ul", gaps) if gaps else ("p", "Every run has every artifact.")]
    return b
