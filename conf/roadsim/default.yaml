# roadsim: the embedded driving world at the default (README main job) scale: 48x128 px frames,
# 24 episodes x 250 frames (6000) per season for training/validation.
dt: 0.1                  # simulation and camera period, s (10 frames/s)
backend: auto            # renderer: auto (numba when installed) | numba | numpy (bit-identical images)
road:
  length_m: 700.0        # length of every procedural road, m
  ds_m: 0.25             # centreline sample spacing, m (curvature-profile knots lie on this grid)
  lead_in_m: 30.0        # straight at the start of every road, m
  kappa_max: 0.0167      # largest arc curvature, 1/m (radius 60 m)
  kappa_min: 0.002       # smallest non-zero arc curvature, 1/m (radius 500 m)
  p_straight: 0.3        # probability that a segment is a straight
  arc_m: [30.0, 150.0]   # length range of a constant-curvature segment, m
  ramp_m: [15.0, 45.0]   # length range of a clothoid ramp (curvature linear in s) between segments, m
  max_heading_deg: 60.0  # arcs end before |heading| passes this, so a road never loops back on itself, deg
  lane_width_m: 3.5      # width of each of the two lanes, m
  shoulder_m: 0.5        # paved shoulder beyond each edge line, m
  lane_center_m: -1.75   # reference path: the driven lane's centre, m from the centreline (+ = left; right-hand traffic)
  end_margin_m: 60.0     # state()["at_end"] turns true this close to the road's end, m
camera:
  height: 48             # image rows, px
  width: 128             # image columns, px
  hfov_deg: 50.0         # horizontal field of view, deg (fx = fy = width/2 / tan(hfov/2), principal point at the centre)
  pitch_deg: 6.0         # downward tilt of the optical axis, deg
  height_m: 1.4          # camera height above the road, m
  max_dist_m: 400.0      # ground farther than this is drawn as tree line and haze, m
look:
  texture_seed: 0        # seed of the world-fixed verge, asphalt and tree-line textures
car:
  speed: 12.0            # cruise speed, m/s
  speed_spread: 1.0      # per-episode speed drawn uniformly from speed +- spread, m/s
  wheelbase_m: 2.78      # L_v of alpha = S_v * arctan(L_v * kappa), also the bicycle's wheelbase, m
  steering_ratio: 14.7   # S_v: steering-wheel angle per tyre angle
  max_steer_rad: 0.75    # tyre-angle limit, rad (VISTA)
  steer_tau_s: 0.1       # first-order steering lag time constant, s
crash:
  road_width_m: 4.0      # crash when |lateral offset from the lane centre| > road_width/2, m (VISTA)
  max_heading_rad: 0.3141592653589793   # ... or when |heading error| > this, rad (pi/10)
spawn:
  s_m: 20.0              # default spawn arc length, m
  lateral_m: 0.0         # default spawn offset from the lane centre, m (+ = left)
  yaw_rad: 0.0           # default spawn heading offset from the road, rad
expert:
  omega: 0.8             # natural frequency of the expert's lateral error dynamics, rad/s
  zeta: 0.9              # damping ratio of the lateral error dynamics
  preview_s: 0.2         # curvature feed-forward looks this far ahead (compensates the steering lag), s
  noise_kappa: 0.0003    # human-like noise: std of an OU process added to the command, 1/m
  wander_m: 0.15         # human-like noise: std of an OU wander of the target position in the lane, m
  noise_tau_s: 2.0       # correlation time of both noise processes, s
dataset:
  train_episodes: 20     # ingest: training episodes per season (one road each)
  val_episodes: 4        # ingest: validation episodes per season (their own roads)
  frames: 250            # ingest: frames per episode
  lateral_jitter_m: 0.5  # ingest: spawn offset drawn uniformly from +- this, m (the expert recovers)
  yaw_jitter_rad: 0.05   # ingest: spawn heading offset drawn uniformly from +- this, rad
preview:
  columns: 6             # render: frames per season in the contact sheet
  steps: 400             # render: expert steps driven for the bird's-eye plot
bench:
  resolutions: [[32, 80], [48, 128], [78, 200]]   # bench sim: (height, width) px sizes to time
  batch: 125             # bench sim: cars per batch (the paper's episodes per condition)
  steps: 10              # bench sim: closed-loop steps per timed repeat
