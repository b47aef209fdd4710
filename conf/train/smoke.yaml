# Training at the smoke scale: the whole pipeline in <= 3 min (a few steps per network).
defaults:
  - default
  - _self_
epochs: 2                  # two epochs, so best-epoch selection and resume are exercised
max_steps_per_epoch: 2     # optimiser steps per epoch
warmup_steps: 0            # 4 steps in all: no room for a warm-up
batch_size: 8              # sequences per step (the paper's 32 is too slow for a smoke test)
seq_len: 16                # frames per sequence
