# roadsim at the paper scale: 78x200 px crops (the 2020 NCP lineage), 64 episodes x 250 frames (16000) per season.
defaults:
  - default
  - _self_
camera:
  height: 78             # image rows, px
  width: 200             # image columns, px
dataset:
  train_episodes: 56     # ingest: training episodes per season
  val_episodes: 8        # ingest: validation episodes per season
  frames: 250            # ingest: frames per episode
