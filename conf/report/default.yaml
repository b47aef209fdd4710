# Report stage: Tables I-V beside the paper's, figures and claims -> results/report.md, report.html
alpha: 0.05            # significance level of the claim tests (intervals are two-sided at 1 - alpha)
crash_test: barnard    # exact test on crash counts: barnard (unconditional, more power) | fisher
n_boot: 2000           # bootstrap replicates for intervals of means and of differences
boot_seed: 0           # seed of the bootstrap resampling (same runs -> same intervals)
noisy_level: 0.1       # noise level of Table IV's "under noise" and similarity columns (the paper's 0.1)
html: true             # also write report.html beside report.md
screenshot: auto       # report.png beside report.html, the first screen as headless Chromium draws it: auto (when chromium is installed) | true | false
figures: true          # draw the report's figures and gather the other stages' into results/figures/
