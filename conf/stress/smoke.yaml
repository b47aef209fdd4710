# stress settings at the smoke scale
defaults:
  - default
  - _self_
families: [noise, contrast]  # two ladders (the end-to-end test): contrast at its five default severities
noise_ladder: [0.3, 0.8]     # camera noise std
looks: [fog]                 # one unseen look
seasons: [summer]            # one season
episodes: 2                  # a couple of cars per severity
seconds: 4.0                 # short episodes
