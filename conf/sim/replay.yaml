name: replay         # closed-loop backend: a recorded drive, views synthesised off the recorded path
path: null           # frames.parquet of the recording (null: data/<data.name or source-season>/frames.parquet)
segment_seconds: 10.0  # an episode is a recorded segment of this length, s (the episode length is capped by it)
road_width: ${platform.lane_width_m}   # crash if |lateral offset from the recorded path| > road_width / 2, m (platform.lane_width_m; the car's 4.0 is VISTA's default)
max_heading_rad: 0.3141592653589793  # crash if |heading error| > this, rad (pi/10, VISTA)
search_frames: 50    # frames ahead of the last match searched for the nearest recorded pose
split: held_out      # drive only the episodes episodes.parquet (beside frames.parquet) puts in this split: held_out (test if the recording has any, else val) | train | val | test | guard | null (all, training and guard episodes too)
pose_from: auto      # recorded (needs x, y, yaw) | integrate (dead-reckon from speed, curvature) | auto (integrate where the pose is missing)
