# simulate settings at the paper scale
defaults:
  - default
  - _self_
episodes: 125              # the paper's 125 episodes per model, season and noise level
seconds: 30.0              # episode length, s
