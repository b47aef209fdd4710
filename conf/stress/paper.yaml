# stress settings at the paper scale: the full ladders in both seasons
defaults:
  - default
  - _self_
families: [noise, fog, defocus_blur, motion_blur, contrast, darken, overexpose, dirt, jpeg]   # every ladder
looks: [dusk, autumn]        # every unseen look but fog (its ladder)
episodes: 25                 # episodes per season x severity and seed (5 seeds pool 125, the paper's count per cell)
seconds: 30.0                # episode length, s (the paper preset's simulate.seconds)
