# Saliency settings at the smoke scale: a handful of frames.
defaults:
  - default
  - _self_
frames: 4                     # test frames per season
plot_frames: 2                # frames per season in the PNG grids
