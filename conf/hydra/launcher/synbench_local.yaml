# Local parallel sweeps (extra `joblib`): synbench train -m model=ltc,ctrnn hydra/launcher=synbench_local
defaults:
  - joblib
n_jobs: 2                # jobs at once (processes); give each threads=<cores / n_jobs>
backend: loky            # joblib backend: loky (processes) | multiprocessing | threading
