# @package _global_
# The default study again with seeds 5-9 (other trained instances, the same data, recipe and protocol), on the same
# root: its report goes to results/replication/ and sets each claim's and test's verdict beside the committed study's
# (results/), marking a claim whose verdict differs "fragile". About as long as the default study.
defaults:
  - default
experiment_name: replication   # name of this preset (shown in the report)
seeds: [5, 6, 7, 8, 9]      # training seeds per network: none of the default study's
paths:
  results: ${root}/results/replication   # this study's report, beside (inside) the default study's
reproduce:
  vista:
    seeds: [5, 6, 7, 8, 9]  # training seeds driven in VISTA
report:
  compare: ${root}/results  # the study whose verdicts this one's are set beside (its tables/claims.parquet and claim_tests.parquet)
