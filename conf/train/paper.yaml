# Training at the paper's scale: 100 epochs over every training window, batch 32 x 32 frames.
defaults:
  - default
  - _self_
epochs: 100                # the paper's 100 epochs
max_steps_per_epoch: null  # every training window once per epoch
seq_len: 32                # the paper's sequences of 32 frames
batch_size: 32             # the paper's batch of 32 sequences
lr: 1.0e-3                 # the paper's peak learning rate
warmup_steps: 0            # the paper names no warm-up
output_scaling: range      # not ncps' w=1, b=0: on labels x 1000 a motor state in [-1, 1] cannot reach 16.7 /km (docs/decisions.md)
