# @package _global_
# The default study with the lineage's next cell beside the paper's five networks: LRC NCP-19 and LRC fully-19
# (synbench.neurons.lrc, model=lrc). Same root, data, seeds, recipe and protocol; its report goes to results/lineage/
# and adds an LRC-vs-LTC claim per wiring (the paper's metrics, the same tests). About 1.4x the default study.
defaults:
  - default
experiment_name: lineage    # name of this preset (shown in the report)
networks:                   # the paper's five, then LRC on both wirings
  - {model: ltc, wiring: ncp, size: 19}
  - {model: ltc, wiring: fully, size: 19}
  - {model: ctrnn, wiring: ncp, size: 19}
  - {model: ctrnn, wiring: ncp, size: 64}
  - {model: ctrnn, wiring: fully, size: 64}
  - {model: lrc, wiring: ncp, size: 19}
  - {model: lrc, wiring: fully, size: 19}
paths:
  results: ${root}/results/lineage   # this study's report, beside (inside) the default study's
