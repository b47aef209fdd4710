# stress settings at the default (README main job) scale: severity ladders driven until the networks break (docs/science.md §5)
families: [noise, defocus_blur, contrast, darken, overexpose, dirt]   # ladders driven: noise (camera noise, stress.noise_ladder) and camera corruptions (synbench.perception.corruptions; motion_blur and jpeg in stress=paper)
noise_ladder: [0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.5, 2.0]   # camera noise std on [0, 1] pixels, clipped (0, the clean run, is always driven; simulate drives 0.1 and 0.2)
ladders: null              # per family, severities replacing its default ladder, e.g. {dirt: [0.1, 0.3]} (null: the defaults, docs/science.md)
looks: [fog, dusk]         # roadsim looks training never saw (synbench.roadsim.looks.UNSEEN_LOOKS: fog dusk autumn), each driven clean on the same roads
seasons: [summer, winter]  # seasons the ladders are driven in
episodes: 4                # episodes per season x severity and seed (5 seeds x 2 seasons pool 40; the same roads and spawns as simulate's first episodes; docs/science.md §5.9 says why 4)
seconds: 20.0              # episode length, s (an episode that does not crash is censored at its end)
batched: true              # one head and cell call per step for every group still driving (false: one per group, as simulate: its clean and noise rows then equal simulate's bit for bit)
target: 0.5                # crash likelihood that defines a breaking point (the severity where the crash curve crosses it)
