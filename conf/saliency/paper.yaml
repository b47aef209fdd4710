# Saliency settings at the paper scale.
defaults:
  - default
  - _self_
frames: 100                   # test frames per season (SSIM means over 100 frames per condition)
