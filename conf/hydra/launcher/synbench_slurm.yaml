# SLURM sweeps through submitit (extra `slurm`): synbench train -m seed=0,1,2,3,4 hydra/launcher=synbench_slurm
defaults:
  - submitit_slurm
timeout_min: 240         # wall-clock limit per job, minutes (paper-scale training of one network fits)
cpus_per_task: 8         # CPU cores per job (set threads= to match)
gpus_per_node: 0         # GPUs per job (1 trains on CUDA with device=auto)
tasks_per_node: 1        # one synbench job per task
mem_gb: 32               # memory per job, GB
nodes: 1                 # nodes per job
partition: null          # SLURM partition (null: the cluster default)
array_parallelism: 64    # jobs of the array running at once
