# synbench root config. Every key has a default and a one-line comment; groups live in conf/<group>/.
defaults:
  - model: ltc          # neuron/synapse model: ltc ctrnn sltc sctrnn eec mixed cfc lstm
  - wiring: ncp         # ncp | fully | random
  - platform: car       # platform scale: car | small_robot (lane width, camera pose, GPL offsets and controller)
  - data: default       # reader settings for ingest (crop, resize, vehicle constants)
  - roadsim: default    # the embedded driving world (roads, camera, car, expert)
  - augment: default    # photometric augmentation and Guided Policy Learning
  - train: default      # training recipe (docs/science.md §4)
  - simulate: default   # closed-loop evaluation (docs/science.md §5)
  - stress: default     # severity ladders driven until the networks break (docs/science.md §5)
  - sim: roadsim        # closed-loop backend: roadsim | replay | vista | external
  - saliency: default   # VisualBackprop and SSIM (docs/science.md §5)
  - report: default     # report stage
  - bench: default      # benchmarks
  - perf: default       # compiled perception path (perf.compile: auto | true | false)
  - _self_
  - experiment: default # preset: smoke | default | paper (selects the *scale* of the groups above)

source: sim             # ingest reader: sim udacity video vista ncp_h5
path: null              # ingest: the recording (file or folder) for real sources
size: 19                # network size in neurons: 19 or 64 select the NCP presets; any int for fully/random
season: summer          # summer | winter | all (all = both seasons, e.g. for training)
seed: 0                 # one seed for every generator of a run
device: auto            # auto (CUDA if present) | cpu | cuda
threads: ${oc.decode:${oc.env:SYNBENCH_THREADS,2}}   # CPU threads for torch, numba and OpenCV (0 = library default; env SYNBENCH_THREADS sets the default)
precision: ${oc.env:SYNBENCH_PRECISION,auto}   # auto (bf16 autocast where the hardware has it) | fp32 | bf16 (env SYNBENCH_PRECISION sets the default, e.g. for a bf16-forced test run)
memory_format: auto     # auto (channels_last where it helps) | channels_last | contiguous
root: .                 # every artifact of a run goes under this folder
overwrite: false        # replace finished outputs instead of refusing
resume: false           # train: continue an interrupted run from its last checkpoint
checkpoint: null        # evaluate/simulate/saliency: checkpoint path (default: the run of model/wiring/size/seed)
run_name: ${model.name}-${wiring.name}${size}-s${seed}   # folder name of a training run under paths.runs
paths:
  data: ${root}/data        # ingested and augmented recordings
  runs: ${root}/runs        # training runs and their closed-loop/saliency outputs
  results: ${root}/results  # the report
cli:
  json: false           # print one JSON object as the last line
  table: false          # wiring: print the paper's Table I for all five networks

hydra:
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [root, overwrite, resume, threads, device]
  run:
    dir: ${root}/outputs/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${root}/multirun
    subdir: ${hydra.job.num}    # job number (its overrides: <job>/.hydra/overrides.yaml); all overrides in a name can pass the 255-byte limit
  output_subdir: .hydra
