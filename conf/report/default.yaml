# Report stage: Tables I-V beside the paper's, figures and claims -> results/report.md, report.html
alpha: 0.05            # significance level of the claim tests (intervals are two-sided at 1 - alpha)
interval: welch        # seed-level interval of the closed-loop metrics and crash likelihood: welch (Welch t over the per-seed means; coverage 0.94-0.97 at 5 seeds) | bootstrap (two-level percentile bootstrap, seeds then episodes; 0.88-0.99)
crash_test: seeds      # what decides a crash test's verdict, one of:
#   seeds:     the seed-level interval of `interval` on each seed's crash likelihood, as the other metrics; < 2 seeds on a side: falls back to barnard, said in the row
#   barnard:   Barnard's unconditional exact test on episodes pooled over seeds (counts one instance's episodes as independent evidence)
#   fisher:    Fisher's exact test on episodes pooled over seeds (conditional on the total crashes; less power than barnard)
multiplicity: holm     # adjustment of the claims' tests for their number, one of: holm (family-wise error <= alpha) | bh (Benjamini-Hochberg false-discovery rate <= alpha) | none; the report shows the adjusted verdict beside the raw one
converge_tol: 0.02     # training table: "still falling" when the best epoch is the last and beat the best before it by more than this (relative)
outlier_factor: 1.5    # training table: "outlier" when a seed's best val MSE is above this times its network's median
n_boot: 2000           # bootstrap replicates for intervals of means and of differences
boot_seed: 0           # seed of the bootstrap resampling (same runs -> same intervals)
noisy_level: 0.1       # noise level of Table IV's "under noise" and similarity columns (the paper's 0.1)
html: true             # also write report.html beside report.md
screenshot: auto       # report.png beside report.html, the first screen as headless Chromium draws it: auto (when chromium is installed) | true | false
figures: true          # draw the report's figures and gather the other stages' into results/figures/
notes: []              # lines set at the top of the report (reproduce lists its optional jobs that failed or were skipped, and why)
compare: null          # another study's results folder (its tables/claims.parquet, claim_tests.parquet): each claim's and test's verdict set beside this one's, a claim whose verdicts differ marked fragile -> tables/replication.parquet (experiment=replication sets it to the default study's)
