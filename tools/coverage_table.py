"""Print docs/science.md §5.8's coverage table: each seed-level interval's coverage at 5 seeds a side, measured on
simulated studies with a known difference (synbench.metrics.coverage). Usage: python tools/coverage_table.py [STUDIES]"""
from __future__ import annotations

import sys

from synbench.metrics.breaking import MCE_METHODS
from synbench.metrics.coverage import METHODS, coverage, mce_coverage

#: (what, kind, network mean, difference, between-seed sd, within sd, episodes per seed)
SCENARIOS = (
    ("seeds alike", "normal", 0.0, 0.1, 0.0, 1.0, 20),
    ("between-seed sd 0.5 x within", "normal", 0.0, 0.1, 0.5, 1.0, 20),
    ("between-seed sd = within", "normal", 0.0, 0.1, 1.0, 1.0, 80),
    ("between-seed sd 5 x within", "normal", 0.0, 0.1, 5.0, 1.0, 80),
    ("the study's Lipschitz (noise 0.1): 0.41 x within", "normal", 0.0, 0.1, 0.41, 1.0, 40),
    ("the study's similarity (noise 0.1): 0.13 x within", "normal", 0.0, 0.1, 0.13, 1.0, 40),
    ("crashes, rare, seeds alike", "bernoulli", 0.05, 0.03, 0.0, 0.0, 80),
    ("crashes near 10 %, seed sd 0.05", "bernoulli", 0.1, 0.05, 0.05, 0.0, 20),
    ("crashes near 50 %, seed sd 0.2", "bernoulli", 0.5, 0.1, 0.2, 0.0, 20),
    ("crashes near 50 %, seed sd 0.3", "bernoulli", 0.5, 0.2, 0.3, 0.0, 20),
)

#: the mCE (stress: 6 corruption families of 5 severities, 8 episodes per seed and level, logistic ladders of
#: width 0.5 steps): (what, A's breaking point, B's, between-seed sd of a seed's breaking point, in ladder steps)
MCE_SCENARIOS = (
    ("seeds alike, A breaks half a step later", 3.0, 2.5, 0.0),
    ("seed sd 0.3 steps", 3.0, 2.5, 0.3),
    ("seed sd 0.7 steps", 3.0, 2.5, 0.7),
    ("no difference, seed sd 0.5 steps", 3.0, 3.0, 0.5),
    ("A 1.5 steps later, seed sd 1 step", 3.5, 2.0, 1.0),
    ("seed sd 1.5 steps", 3.0, 2.5, 1.5),
)


def main(studies: int = 1000) -> None:
    print("| scenario (5 seeds a side) | episodes per seed | " + " | ".join(METHODS) + " |")
    print("|---|---|" + "---|" * len(METHODS))
    for what, kind, mean, delta, sb, sw, eps in SCENARIOS:
        cells = []
        for m in METHODS:
            r = coverage(m, kind, mean, delta, sb, sw, episodes=eps, studies=studies, seed=11)
            cells.append(f"{r['coverage']:.3f} ± {r['se']:.3f}")
        print(f"| {what} | {eps} | " + " | ".join(cells) + " |", flush=True)
    print("\n| mCE scenario (5 seeds a side) | true mCE | " + " | ".join(MCE_METHODS) + " |")
    print("|---|---|" + "---|" * len(MCE_METHODS))
    for what, bpa, bpb, sd in MCE_SCENARIOS:
        rs = [mce_coverage(m, bpa, bpb, sd, studies=studies, seed=11) for m in MCE_METHODS]
        print(f"| {what} | {rs[0]['truth']:.3f} | " + " | ".join(f"{r['coverage']:.3f} ± {r['se']:.3f}" for r in rs)
              + " |", flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 1000)
