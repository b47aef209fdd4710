"""A second result set beside the first (``report.compare``): each claim's and each test's verdict in this study
and in another (for example experiment=replication, the default study at seeds 5-9, against the committed one).

A claim whose raw verdict differs between the two studies is "fragile"; one whose verdict is the same in both
is "replicated"; one that either study did not test (synbench.report.claims.NOT_TESTED: its networks or data
are missing there) is neither, and a test row is compared only where both studies tested it. The adjusted verdicts (report.multiplicity) are set beside them, and per test the estimates and
intervals of both studies, so a reader sees whether a flip is a verdict at the edge of its interval.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from synbench.errors import UserError
from synbench.io import read_parquet
from synbench.report.claims import NOT_TESTED

#: the columns that name a test within a claim (an older report without "family" has only non-stress tests)
KEYS = ["claim", "metric", "a", "b", "direction", "noise", "season", "family"]


def load_compare(path: str | Path, own_results: str | Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(claims, claim tests) of the study whose report is under ``path`` (its tables/), checked before any work."""
    p = Path(path)
    if p.resolve() == Path(own_results).resolve():
        raise UserError(f"config key report.compare={path}: that is this report's own results folder")
    files = [p / "tables" / "claims.parquet", p / "tables" / "claim_tests.parquet"]
    for f in files:
        if not f.is_file():
            raise UserError(f"config key report.compare={path}: no {f} (run that study's report first)")
    claims, tests = (read_parquet(f) for f in files)
    for f, df, need in ((files[0], claims, ["claim", "verdict"]), (files[1], tests, KEYS[:7] + ["verdict"])):
        missing = [c for c in need if c not in df.columns]
        if missing:
            raise UserError(f"{f}: not a synbench claims table (no column {missing[0]!r})")
    if "family" not in tests.columns:
        tests = tests.assign(family="")
    return claims, tests


def compare_claims(claims: pd.DataFrame, other: pd.DataFrame) -> pd.DataFrame:
    """One row per claim of this study: its raw and adjusted verdicts here and there, and "replicated" /
    "fragile" (raw verdicts differ) / "not in the other study" / "not tested here" / "not tested there"."""
    there = other.set_index("claim")
    rows = []
    for _, r in claims.iterrows():
        o = there.loc[r["claim"]] if r["claim"] in there.index else None
        rows.append({"claim": r["claim"], "verdict": r["verdict"], "verdict_other": None if o is None else o["verdict"],
                     "verdict_adj": r.get("verdict_adj"),
                     "verdict_adj_other": None if o is None else o.get("verdict_adj"),
                     "status": "not in the other study" if o is None else
                     "not tested here" if r["verdict"] == NOT_TESTED else
                     "not tested there" if o["verdict"] == NOT_TESTED else
                     "replicated" if o["verdict"] == r["verdict"] else "fragile"})
    return pd.DataFrame(rows)


def compare_tests(tests: pd.DataFrame, other: pd.DataFrame) -> pd.DataFrame:
    """One row per test of this study, beside the same test (same claim, metric, networks, direction, noise,
    season and ladder) of the other: estimates, intervals and verdicts of both; ``compared``: both studies tested
    it, and ``agree``: compared, with the same verdict."""
    cols = ["estimate", "lo", "hi", "verdict", "verdict_adj"]
    mine = tests[KEYS + [c for c in cols if c in tests.columns]]
    theirs = other[KEYS + [c for c in cols if c in other.columns]]
    out = mine.merge(theirs, on=KEYS, how="left", suffixes=("", "_other"))
    out["compared"] = (out["verdict"] != NOT_TESTED) & out["verdict_other"].notna() & (out["verdict_other"] != NOT_TESTED)
    out["agree"] = out["compared"] & (out["verdict"] == out["verdict_other"])
    return out
