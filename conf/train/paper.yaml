# Training at the paper's scale: 100 epochs over every training window, batch 32 x 32 frames.
defaults:
  - default
  - _self_
epochs: 100                # the paper's 100 epochs
max_steps_per_epoch: null  # every training window once per epoch
seq_len: 32                # the paper's sequences of 32 frames
batch_size: 32             # the paper's batch of 32 sequences
lr: 1.0e-3                 # the paper's peak learning rate
output_init_from_labels: false   # ncps' output map init (w = 1, b = 0), as the paper trained
