# simulate settings at the default (README main job) scale (closed loop, docs/science.md §5)
episodes: 50               # episodes per season x noise level (the paper: 125)
seasons: [summer, winter]  # seasons driven (sim=roadsim); replay/vista use their recording's season
noise_levels: [0.0, 0.1, 0.2]   # camera noise levels; 0.0 must be among them for similarity/position gap
noise_parameter: std       # std: the level is the Gaussian's std (lineage) | variance: std = sqrt(level) (paper text)
seconds: 20.0              # episode length in s (ignored when steps is set)
steps: null                # episode length in control steps (null: seconds / dt)
spawn_s_m: null            # spawn arc length along each test road, m (null: roadsim.spawn.s_m)
spawn_lateral_m: 0.3       # spawn lateral offset drawn uniform in +-this, m (same per episode in every condition)
spawn_yaw_rad: 0.03        # spawn yaw offset drawn uniform in +-this, rad
constant_neuron: zero      # |corr| of a neuron with zero variance: zero (counts as 0) | skip (left out of the mean)
lipschitz_warmup_steps: 0  # first steps left out of the Lipschitz constant (0: the whole episode, docs/science.md §5; the state starts at zero)
write_steps: true          # write steps.parquet (every step, pose and every neuron's state)
figures: true              # write the activity and crash-likelihood PNGs under runs/<run>/simulate/
figure_season: summer      # season of the neural-activity figure
figure_episode: 0          # episode of the neural-activity figure (clean run, noise 0)
figure_neuron: null        # neuron index coloured in the figure (null: the one most correlated with curvature)
