# Ray sweeps (extra `ray`): synbench train -m model=ltc,ctrnn hydra/launcher=synbench_ray
defaults:
  - ray
ray:
  init:
    address: null        # null: start Ray on this machine; "auto" or host:port joins a running cluster
  remote:
    num_cpus: 4          # CPU cores reserved per job (set threads= to match)
    num_gpus: 0          # GPUs reserved per job
