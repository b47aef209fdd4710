# @package _global_
# Tiny: the whole pipeline in <= 3 min (the end-to-end test).
defaults:
  - override /roadsim: smoke
  - override /train: smoke
  - override /simulate: smoke
  - override /saliency: smoke
experiment_name: smoke      # name of this preset (shown in the report)
perf:
  compile: false            # the smoke run is too short to repay a compile (perf.compile=true still asks for one)
seeds: [0]                  # training seeds per network
networks:                   # the paper's five networks (Table I)
  - {model: ltc, wiring: ncp, size: 19}
  - {model: ltc, wiring: fully, size: 19}
  - {model: ctrnn, wiring: ncp, size: 19}
  - {model: ctrnn, wiring: ncp, size: 64}
  - {model: ctrnn, wiring: fully, size: 64}
reproduce:                  # `synbench reproduce`
  stages: [ingest, augment, render, wiring, train, evaluate, simulate, references, saliency, ssim, report]   # stages run, in this order
  dry_run: false            # list each job and whether it would run or be skipped; run nothing
  progress: true            # one rich progress display on stderr for the whole run
