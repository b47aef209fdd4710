# Training recipe (SPEC §4) at the default (README main job) scale: about 3 min per network on 2 CPU cores.
epochs: 8                  # passes over the training windows (paper: 100); ~9 steps of 1024 frames each on the default data
max_steps_per_epoch: null  # cap on optimiser steps per epoch (null = every training window once)
seq_len: 32                # frames per training sequence, each from a zero state
batch_size: 32             # sequences per optimiser step
lr: 1.0e-3                 # AdamW peak learning rate, cosine-decayed to 0 over all steps of the run
weight_decay: 1.0e-6       # AdamW decoupled weight decay
grad_clip: 10.0            # global gradient-norm clip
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
