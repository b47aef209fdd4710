# simulate settings at the smoke scale
defaults:
  - default
  - _self_
episodes: 3                # a handful of cars per condition
seconds: 4.0               # short episodes
