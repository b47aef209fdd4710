# simulate settings at the default (README main job) scale (closed loop, docs/science.md §5)
episodes: 20               # episodes per season x noise level and seed: 5 seeds pool 100 (the paper: 125 per cell)
seasons: [summer, winter]  # seasons driven (sim=roadsim); replay/vista use their recording's season
noise_levels: [0.0, 0.1, 0.2]   # camera noise levels; 0.0 must be among them for similarity/position gap
noise_parameter: std       # std: the level is the Gaussian's std (lineage) | variance: std = sqrt(level) (paper text)
seconds: 20.0              # episode length in s (ignored when steps is set)
steps: null                # episode length in control steps (null: seconds / dt)
spawn_s_m: null            # spawn arc length along each test road, m (null: roadsim.spawn.s_m)
spawn_lateral_m: 0.3       # spawn lateral offset drawn uniform in +-this, m (same per episode in every condition)
spawn_yaw_rad: 0.03        # spawn yaw offset drawn uniform in +-this, rad
constant_neuron: zero      # |corr| of a neuron with zero variance: zero (counts as 0) | skip (left out of the mean)
lipschitz_warmup_steps: 10 # steps left out of lipschitz_warm, the second Lipschitz column (10 = 1 s at dt 0.1); lipschitz is the whole episode
references: [expert, feedforward, zero]   # reference drivers of the references stage (synbench.sim.reference)
write_steps: true          # write steps.parquet (every step, pose and every neuron's state)
figures: true              # write the activity and crash-likelihood PNGs under runs/<run>/simulate/
figure_season: summer      # season of the neural-activity figure
figure_episode: 0          # episode of the neural-activity figure (clean run, noise 0)
figure_neuron: null        # neuron index coloured in the figure (null: the one most correlated with curvature)
