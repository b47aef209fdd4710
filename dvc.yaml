# The synbench study as a DVC pipeline: the same job graph as `synbench reproduce` (stages/reproduce.py).
#
# params.yaml is the composed Hydra config (conf/). Write it with
#   python -m synbench.stages.reproduce params experiment=default [KEY=VALUE ...]
# or let DVC compose it: `dvc exp run -S experiment=smoke -S train.epochs=3` (.dvc/config enables Hydra).
# The matrices follow params.yaml: `networks` and `seeds` of the preset, the seasons of simulate.
# Every command runs one stage through `python -m synbench.stages.reproduce STAGE --params params.yaml ...`,
# which applies params.yaml's changes to its preset and always writes fresh outputs.
# metrics: and plots: are small JSON/CSV files the stages write beside their Parquet (synbench/dvc_files.py),
# for `dvc metrics show`, `dvc exp show` and `dvc plots show`; git tracks them (.gitignore), DVC does not cache them.

stages:
  ingest:
    matrix:
      season: ${simulate.seasons}
    cmd: python -m synbench.stages.reproduce ingest --params params.yaml season=${item.season}
    params: [source, seed, roadsim, data]
    outs:
      - data/${source}-${item.season}

  augment:
    matrix:
      season: ${simulate.seasons}
    cmd: python -m synbench.stages.reproduce augment --params params.yaml season=${item.season}
    deps:
      - data/${source}-${item.season}
    params: [augment]
    outs:
      - data/${source}-${item.season}-aug

  render:
    cmd: python -m synbench.stages.reproduce render --params params.yaml
    params: [roadsim]
    outs:
      - results/figures/roadsim_contact_sheet.png:
          cache: false   # results/ is committed to git
      - results/figures/roadsim_birdseye.png:
          cache: false   # results/ is committed to git

  wiring:
    matrix:
      net: ${networks}
    cmd: >-
      python -m synbench.stages.reproduce wiring --params params.yaml
      model=${item.net.model} wiring=${item.net.wiring} size=${item.net.size}
    params: [seed]
    outs:
      - results/figures/wiring-${item.net.model}-${item.net.wiring}${item.net.size}.png:
          cache: false   # results/ is committed to git
      - results/figures/wiring-${item.net.model}-${item.net.wiring}${item.net.size}.parquet:
          cache: false   # results/ is committed to git

  train:
    matrix:
      net: ${networks}
      seed: ${seeds}
    cmd: >-
      python -m synbench.stages.reproduce train --params params.yaml season=all
      model=${item.net.model} wiring=${item.net.wiring} size=${item.net.size} seed=${item.seed}
    deps:
      - data/${source}-summer
      - data/${source}-winter
      - data/${source}-summer-aug
      - data/${source}-winter-aug
    params: [train, precision, memory_format]
    outs:
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/checkpoint.pt
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/last.pt
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/history.parquet
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/metrics.json
    metrics:   # best validation MSE and wMSE (synbench.dvc_files); git-tracked, so each experiment commit has them
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/dvc_metrics.json:
          cache: false
    plots:     # the training curve: validation MSE per epoch (history.parquet as CSV)
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/history.csv:
          cache: false
          x: epoch
          y: val_loss
          title: "${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}: validation MSE per epoch"
          x_label: epoch
          y_label: validation MSE (curvature x 1000)

  export:
    matrix:
      net: ${networks}
      seed: ${seeds}
    cmd: >-
      python -m synbench.stages.reproduce export --params params.yaml
      model=${item.net.model} wiring=${item.net.wiring} size=${item.net.size} seed=${item.seed}
    deps:
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/checkpoint.pt
    outs:
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/policy.onnx

  evaluate:
    matrix:
      net: ${networks}
      seed: ${seeds}
    cmd: >-
      python -m synbench.stages.reproduce evaluate --params params.yaml season=all
      model=${item.net.model} wiring=${item.net.wiring} size=${item.net.size} seed=${item.seed}
    deps:
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/checkpoint.pt
    outs:
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/evaluate.parquet
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/predictions.parquet

  simulate:
    matrix:
      net: ${networks}
      seed: ${seeds}
    cmd: >-
      python -m synbench.stages.reproduce simulate --params params.yaml
      model=${item.net.model} wiring=${item.net.wiring} size=${item.net.size} seed=${item.seed}
    deps:
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/checkpoint.pt
    params: [simulate, sim, roadsim]
    outs:
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/simulate
    metrics:   # crash likelihood, Lipschitz, similarity, activity per season and noise level (beside simulate/: DVC refuses overlapping outputs)
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/conditions.json:
          cache: false
    plots:     # crash likelihood per condition
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/crash.csv:
          cache: false
          template: bar_horizontal
          x: crash_likelihood
          y: condition
          title: "${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}: crash likelihood per condition"

  stress:      # severity ladders driven until the networks break (camera noise, corruptions, unseen looks)
    matrix:
      net: ${networks}
      seed: ${seeds}
    cmd: >-
      python -m synbench.stages.reproduce stress --params params.yaml
      model=${item.net.model} wiring=${item.net.wiring} size=${item.net.size} seed=${item.seed}
    deps:
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/checkpoint.pt
    params: [stress, simulate, sim, roadsim]
    outs:
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/stress
  trace:       # reproduce.vista: roadsim's held-out (val) recording as VISTA traces; seasons=[] drops it
    matrix:
      season: ${reproduce.vista.seasons}
    cmd: python -m synbench.stages.reproduce trace --params params.yaml
    deps:
      - data/${source}-${item.season}
    params: [data.trace]
    outs:
      - data/${source}-${item.season}-vista

  vista:       # the same policies in VISTA on those traces (sim=vista, reproduce.vista's episodes); beside simulate/
    matrix:
      net: ${networks}
      seed: ${reproduce.vista.seeds}
      season: ${reproduce.vista.seasons}
    cmd: >-
      python -m synbench.stages.reproduce vista --params params.yaml
      model=${item.net.model} wiring=${item.net.wiring} size=${item.net.size} seed=${item.seed}
    deps:
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/checkpoint.pt
      - data/${source}-${item.season}-vista
    params: [reproduce.vista, sim, roadsim]
    outs:
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/simulate-vista

  vista-references:   # the reference drivers (simulate.references) in VISTA on the same traces, start frames and spawns
    matrix:
      season: ${reproduce.vista.seasons}
    cmd: python -m synbench.stages.reproduce vista-references --params params.yaml
    deps:
      - data/${source}-${item.season}-vista
    params: [reproduce.vista, simulate, sim, roadsim]
    outs:
      - runs/references-vista

  references:
    cmd: python -m synbench.stages.reproduce references --params params.yaml
    params: [simulate, sim, roadsim, seeds]
    outs:
      - runs/references

  saliency:
    matrix:
      net: ${networks}
      seed: ${seeds}
    cmd: >-
      python -m synbench.stages.reproduce saliency --params params.yaml
      model=${item.net.model} wiring=${item.net.wiring} size=${item.net.size} seed=${item.seed}
    deps:
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/checkpoint.pt
    params: [saliency]
    outs:
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/saliency/saliency.parquet
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/saliency/maps.npz

  ssim:
    matrix:
      net: ${networks}
      seed: ${seeds}
    cmd: >-
      python -m synbench.stages.reproduce ssim --params params.yaml
      model=${item.net.model} wiring=${item.net.wiring} size=${item.net.size} seed=${item.seed}
    deps:
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/saliency/saliency.parquet
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/saliency/maps.npz
    outs:
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/saliency/ssim.parquet
    metrics:   # mean SSIM of clean vs noisy saliency maps per season and noise level
      - runs/${item.net.model}-${item.net.wiring}${item.net.size}-s${item.seed}/saliency/ssim.json:
          cache: false

  report:
    cmd: python -m synbench.stages.reproduce report --params params.yaml
    deps:
      - runs   # every run's history, evaluate, simulate and ssim outputs (DVC links the stages inside)
    params: [report, networks, seeds]
    outs:
      - results/report.md:
          cache: false   # results/ is committed to git
      - results/report.html:
          cache: false   # results/ is committed to git
      - results/tables:
          cache: false   # results/ is committed to git
      - results/figures/training.png:
          cache: false   # results/ is committed to git
      - results/figures/crashes.png:
          cache: false   # results/ is committed to git
