# `synbench augment`: photometric augmentation (docs/science.md §4, TensorFlow semantics) and Guided Policy Learning.
# Reads data/<name>/ (name = data.name or <source>-<season>), writes data/<name>-aug/ in the same schema.
seq_len: 32                 # frames per sequence: every frame of a sequence gets the same random factors
keep_original: true         # copy the recorded episodes unchanged into the output
photometric:
  enabled: false            # apply random brightness/contrast/saturation to the episodes augment adds (off: training draws fresh factors per sequence, train.photometric)
  copies: 0                 # extra photometric-only copies of every recorded episode
  brightness: 0.4           # delta ~ U[-brightness, brightness] added to [0,1] pixels
  contrast: [0.6, 1.4]      # per-channel contrast factor ~ U[lo, hi]
  saturation: [0.6, 1.4]    # HSV saturation factor ~ U[lo, hi]
gpl:
  enabled: true             # add Guided Policy Learning recovery snippets
  ratio: 1.0                # recovery frames added per recorded frame (1.0 doubles the recording)
  snippet_len: 32           # frames per recovery snippet
  lateral_max_m: ${platform.gpl_lateral_max_m}   # start offset from the recorded path ~ U[-max, max], m (+ = left); car: 90 % of roadsim's crash boundary (crash.road_width_m / 2)
  yaw_max_rad: ${platform.gpl_yaw_max_rad}   # start heading offset ~ U[-max, max], rad (+ = left); 80 % of roadsim's crash heading (crash.max_heading_rad)
  omega: ${platform.gpl_omega}   # recovery controller: closed-loop natural frequency of the lateral error, rad/s
  zeta: 0.9                 # recovery controller: damping ratio
  views: auto               # auto (exact roadsim renders for sim recordings, else homography) | render | synthesize
figure: true                # write results/figures/gpl_<name>.png: recorded vs recovery views
figure_snippets: 4          # recovery snippets shown in the figure
