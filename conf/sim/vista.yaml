name: vista          # closed-loop backend: MIT VISTA 2 (optional extra `vista`; skips if not importable)
traces: []           # VISTA trace folders, or folders of them (e.g. `synbench export-trace`'s output)
road_width: ${platform.lane_width_m}   # crash if |lateral offset| > road_width / 2, m (VISTA trace_config road_width; platform.lane_width_m)
max_heading_rad: 0.3141592653589793  # crash if |heading error| > this, rad (pi/10)
wheel_base: ${platform.wheelbase_m}   # m, VISTA car config (platform.wheelbase_m)
steering_ratio: 14.7 # VISTA car config
car_length: 5.0      # m
car_width: 2.0       # m
camera: camera_front # camera name in the trace's params.xml
render_scale: 2      # VISTA renders at this multiple of the trace's camera size, then shrinks (INTER_AREA): halves the error of its black column/row
camera_size: null    # [H, W] VISTA renders at, overriding render_scale (null: render_scale x the trace's size)
msaa: false          # pyrender's 4x multisampling of VISTA's renders (true: as VISTA renders; false: one sample, the render_scale supersampling antialiases: 1.4x the car-steps a second, frames nearly the same, synbench.sim.vista_adapter.set_msaa)
render_view_only: true  # traces with a margin (export-trace): render only the recorded view's window, meshing the whole trace frame at the ground's depth (VISTA's own mesh sits at depth/1.1); false: render all, then crop
fast_logging: true   # level-check VISTA's logger before it calls inspect.stack() (6-7x faster steps, same frames)
speed: null          # m/s driven (null: the recorded human speed)
bgr: true            # VISTA's frames are BGR: convert to RGB before the policy
dt: 0.1              # control step, s (match the step the policy was trained at)
season: summer       # season label of the traces in the output tables
reference_preview_s: null  # reference drivers' feed-forward look-ahead along the trace, s (null: roadsim.expert.preview_s)
