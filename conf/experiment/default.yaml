# @package _global_
# The README's main job: the whole study on a 2-core CPU (~1 h 55 min without native bf16: ~81 min of training, then stress ladders 13 min, VISTA 12 min for all 25 policies, the rest 7 min).
defaults:
  - override /roadsim: default
  - override /train: default
  - override /simulate: default
  - override /stress: default
  - override /saliency: default
experiment_name: default    # name of this preset (shown in the report)
seeds: [0, 1, 2, 3, 4]      # training seeds per network (claims about a network type need several trained instances)
precision: fp32             # the study trains and drives in float32 on every CPU, so a verdict does not depend on whether the CPU has bf16 (decision D40; precision=auto: bf16 autocast where native, ~2x faster there)
networks:                   # the paper's five networks (Table I)
  - {model: ltc, wiring: ncp, size: 19}
  - {model: ltc, wiring: fully, size: 19}
  - {model: ctrnn, wiring: ncp, size: 19}
  - {model: ctrnn, wiring: ncp, size: 64}
  - {model: ctrnn, wiring: fully, size: 64}
reproduce:                  # `synbench reproduce`
  stages: [ingest, augment, render, wiring, train, export, evaluate, simulate, stress, trace, vista, references, saliency, ssim, report]   # stages run, in this order
  dry_run: false            # list each job and whether it would run or be skipped; run nothing
  export: true              # write runs/<run>/policy.onnx beside every trained checkpoint (synbench export; needs the export extra, else skipped with the reason)
  progress: true            # one rich progress display on stderr for the whole run
  jobs: auto                # training (and stress) runs at once, each in a process with threads // jobs CPU threads | N | auto: the count whose train steps ran fastest on this CPU (synbench.schedule, measured once, runs/logs/schedule.json)
  executor: local           # where the per-run jobs (train, evaluate, simulate, stress, saliency, ssim) run: local (this machine, reproduce.jobs at a time) | ray (Ray tasks) | slurm (submitit); docs: README "Sweeps and clusters"
  retries: 2                # times a job whose worker was lost (node lost, pre-empted, killed) is submitted again; a training resumes from its last.pt
  ray:                      # reproduce.executor=ray
    address: null           # the Ray cluster to join (null: RAY_ADDRESS if set, else a Ray started here with `threads` CPUs)
    cpus: 2                 # CPUs (and torch threads) per job
    memory_gb: 4.0          # memory per job, GB (Ray's scheduling reservation; 0: none)
  slurm:                    # reproduce.executor=slurm (submitit)
    cluster: slurm          # submitit's executor: slurm | local (a subprocess per job on this machine) | debug (in this process)
    partition: null         # SLURM partition (null: the cluster's default)
    timeout_min: 240        # wall-time limit per job, minutes
    cpus: 2                 # CPUs (and torch threads) per job
    mem_gb: 8.0             # memory per job, GB
    poll_s: 2.0             # seconds between checks of the submitted jobs
  holdout: null           # season hold-out: also train every network and seed on this season only (summer | winter) and drive the other season's stress ladders -> runs/<run>-<season>only/ (null: none)
  vista:                    # the cross-simulator step (stages trace, vista): the same policies in VISTA on roadsim's held-out recording
    run: auto                # auto: when `import vista` works (else the report says why) | true: VISTA required | false: never
    seeds: [0, 1, 2, 3, 4]   # training seeds driven in VISTA (a subset of seeds: a claim about a network needs several instances); [] drops the step (dvc.yaml too)
    seasons: [summer]        # recording exported: data/<source>-<season>, its val episodes (roads training never saw); one season, or [] for none
    episodes: 10             # VISTA episodes per noise level and seed (cars spread over the traces)
    seconds: 10.0            # VISTA episode length, s (start frames are chosen so it fits in its trace)
    noise_levels: [0.0, 0.2] # camera noise levels driven in VISTA (the table sets them beside roadsim's)
