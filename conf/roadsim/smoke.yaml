# roadsim at the smoke scale: 32x80 px, 8 episodes x 150 frames (1200) per season.
defaults:
  - default
  - _self_
road:
  length_m: 400.0        # length of every procedural road, m
camera:
  height: 32             # image rows, px
  width: 80              # image columns, px
dataset:
  train_episodes: 6      # ingest: training episodes per season
  val_episodes: 2        # ingest: validation episodes per season
  frames: 150            # ingest: frames per episode
preview:
  columns: 4             # render: frames per season in the contact sheet
  steps: 250             # render: expert steps driven for the bird's-eye plot
bench:
  resolutions: [[32, 80]]   # bench sim: (height, width) px sizes to time
  batch: 16              # bench sim: cars per batch
  steps: 3               # bench sim: closed-loop steps per timed repeat
