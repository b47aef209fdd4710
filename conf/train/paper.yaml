# Training at the paper's scale: 100 epochs over every training window, batch 32 x 32 frames.
defaults:
  - default
  - _self_
epochs: 100                # the paper's 100 epochs
max_steps_per_epoch: null  # every training window once per epoch
