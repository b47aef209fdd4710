# Training recipe (docs/science.md §4) at the default (README main job) scale: about 450 s per network and
# seed on one core without bf16 (two trainings at a time on 2 cores). It departs from the paper's recipe (conf/train/paper.yaml) only where
# that budget forces it: 10 epochs (at 7, 14 of 25 instances still lowered the validation MSE by > 2 % in the
# last epoch; at 4, LTC fully-19 crashed in 25 % of noise-free episodes), 16x16
# windows (more optimiser steps for the same frames) and a 3e-3 peak learning rate, reached after a 50-step
# warm-up (D41: without it Adam's first steps at 3e-3 switched off the conv head's ReLUs in 1 training of 50).
epochs: 10                 # passes over the training windows (paper: 100); the -aug data doubles each pass
max_steps_per_epoch: null  # cap on optimiser steps per epoch (null = every training window once)
seq_len: 16                # frames per training sequence, each from a zero state (paper: 32)
batch_size: 16             # sequences per optimiser step (paper: 32)
lr: 3.0e-3                 # AdamW peak learning rate, cosine-decayed to 0 over all steps of the run (paper: 1e-3)
warmup_steps: 50           # optimiser steps over which the learning rate rises linearly to its peak (0: none, the paper)
weight_decay: 1.0e-6       # AdamW decoupled weight decay
grad_clip: 10.0            # global gradient-norm clip
output_scaling: range      # range: labels normalised by their quantile range, output map from the motor's state bound | std | none (ncps w=1, b=0)
output_fill: 0.5           # range: the label quantiles sit this share of the way from the motor's start state to the nearer end of its interval
label_quantiles: [0.005, 0.995]   # range: label quantiles that must be reachable from the first step
checkpoint_every: 0        # also write last.pt every this many optimiser steps inside an epoch (0: at epoch ends only)
photometric:               # fresh photometric factors for every training sequence, every epoch (TF semantics)
  enabled: true            # false: train on the frames as stored
  brightness: 0.4          # delta ~ U[-brightness, brightness] added to [0,1] pixels
  contrast: [0.6, 1.4]     # per-channel contrast factor ~ U[lo, hi]
  saturation: [0.6, 1.4]   # HSV saturation factor ~ U[lo, hi]
label_scale: 1000.0        # the network predicts curvature x label_scale (1/km, lineage)
wmse_alpha: 0.1            # weighted MSE: w = exp(alpha |z|) on scaled labels
wmse_weight_by: target     # z of the weights: target (lineage) | prediction (the paper's text)
use_augmented: true        # also train on data/<name>-aug when it exists
val_batch: 32              # held-out episodes scored side by side (state carried across chunks)
eval_split: auto           # evaluate: split to score: auto (test if present, else val) | test | val
progress: true             # rich progress bar on stderr
head:
  k: 8                     # Dense units per filter of the last conv (8 filters x 8 = 64 sensory features)
  layers: [[24, 5, 2], [36, 5, 2], [48, 3, 2], [64, 3, 1], [8, 3, 1]]   # (filters, kernel, stride) per conv
