# Saliency (VisualBackprop) and SSIM settings (docs/science.md §5) at the default (README main job) scale.
variant: ncp2020              # VisualBackprop variant: ncp2020 (NCP-2020 code) | original (Bojarski 2016)
abs: false                    # |mask| before min-max: false (lineage code; the report's maps) | true (paper text); ssim scores both
frames: 16                    # test frames sampled per season (the same frames for every run)
seasons: [summer, winter]     # seasons sampled; the PNG grids put them in this order, top to bottom
noise_levels: [0.0, 0.1, 0.2] # camera noise levels; 0.0 (the clean twin) is required for SSIM
noise_parameter: ${oc.select:simulate.noise_parameter,std}   # std | variance: level -> Gaussian std (default: as simulate)
source: roadsim               # frames from: roadsim (test roads, expert-driven) | dataset (a recording's test split)
sample_seed: 0                # seed of the frame sample (roads, spawns); the noise uses the run's seed, as simulate
warmup_steps: 25              # roadsim: expert control steps after spawn before the frame is taken
dataset: null                 # dataset: folder under paths.data (null: <source>-<season>, then <source>-all)
split: test                   # dataset: split whose episodes are sampled (test | val | train)
batch_size: 32                # frames per VisualBackprop batch (memory: ~0.5 MB a 78x200 frame)
plot_frames: 3                # sample frames per season drawn in the run's PNG grids
