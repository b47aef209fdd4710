# Platform scale: a passenger car (the defaults every car recording and roadsim's car use).
# The keys below feed data.camera, data.vehicle, data.ncp_h5, augment.gpl and sim (replay, vista);
# choose a preset with platform=car | small_robot, or override one key (platform.lane_width_m=3.5).
name: car                  # this preset's name (platform=car)
lane_width_m: 4.0          # drivable width around the recorded path, m: replay/VISTA crash at |offset| > half of it (VISTA road_width)
camera_height_m: 1.4       # camera height above the road, m (data.camera.height_m)
camera_pitch_rad: 0.0524   # camera pitch, rad, + = looking down (3 degrees) (data.camera.pitch_rad)
wheelbase_m: 2.78          # L_v in alpha = S_v*arctan(L_v*kappa), m: steering labels -> curvature (VISTA default)
speed_mps: 10.0            # typical driving speed, m/s: the speed of h5 recordings that store none (data.ncp_h5.speed_mps)
gpl_lateral_max_m: 1.8     # GPL start offset ~ U[-max, max], m: 90 % of half the lane (0.45 * lane_width_m)
gpl_yaw_max_rad: 0.25      # GPL start heading offset ~ U[-max, max], rad: 80 % of the crash heading (pi/10)
gpl_omega: 0.8             # GPL recovery controller natural frequency, rad/s: returns within ~v/omega = 12 m (3 lanes) at 10 m/s
