# Platform scale: a small lane-following robot (Duckiebot-sized: lane ~0.2 m, camera ~0.1 m up, ~0.5 m/s).
# Every length is the car's x 0.05 (lane 4.0 -> 0.2 m) and the speed is the car's x 0.05 (10 -> 0.5 m/s),
# so times, angles and omega stay the car's and curvatures are the car's x 20 (docs/decisions.md D28).
name: small_robot          # this preset's name (platform=small_robot)
lane_width_m: 0.2          # drivable width around the recorded path, m: replay/VISTA crash at |offset| > half of it
camera_height_m: 0.1       # camera height above the floor, m
camera_pitch_rad: 0.2618   # camera pitch, rad, + = looking down (15 degrees: a low camera must look down to see the lane)
wheelbase_m: 0.139         # L_v for steering labels -> curvature, m: the car's x 0.05 (a differential-drive robot records curvature or yaw_rate instead)
speed_mps: 0.5             # typical driving speed, m/s: the speed of h5 recordings that store none
gpl_lateral_max_m: 0.09    # GPL start offset ~ U[-max, max], m: 0.45 * lane_width_m, as for the car
gpl_yaw_max_rad: 0.25      # GPL start heading offset ~ U[-max, max], rad: an angle, the car's
gpl_omega: 0.8             # GPL recovery controller natural frequency, rad/s: returns within ~v/omega = 0.6 m (3 lanes) at 0.5 m/s
