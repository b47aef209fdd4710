# Reader settings for `synbench ingest` (the reader is chosen by the top-level `source=`, the recording by `path=`).
name: null              # dataset folder under paths.data (null: sim-<season> for roadsim, <source>-<recording name> otherwise)
season: other           # season label written for real recordings: summer | winter | other
crop: null              # [x0, y0, x1, y1] box in raw pixels (x1, y1 exclusive) cut before resizing; null = whole frame
size: ["${roadsim.camera.height}", "${roadsim.camera.width}"]   # [H, W] after crop+resize: the head's input, by default roadsim's camera (so sim-trained policies fit); null = keep the crop size
interpolation: area     # resize filter: area | linear | cubic | nearest
val_fraction: 0.2       # fraction of the blocks held out as split=val (0: hold none out, the recording is not refused)
block_s: 30.0           # real recordings: each drive (a gap-free segment) is cut into blocks of this length, s, and whole blocks go to val; null = whole drives
guard_s: 2.0            # training frames closer than this (s) to a val frame get split 'guard' (kept, used by neither); < block_s / 2
max_gap_s: 0.5          # a timestamp gap longer than this (s) starts a new drive (drives never share an episode)
max_frames: null        # read at most this many frames (null = all), for quick looks at long recordings
max_read_gb: 16.0       # refuse a recording whose frames (after crop/resize) and labels would take more than this, GB; checked from what the files declare, before reading
max_frame_mpix: 40.0    # refuse a raw frame (image, video, h5, params.xml camera) whose header declares more megapixels than this, checked before decoding
allow_gray: false       # a grayscale image in a recording is an error; true: convert it to RGB (channels repeated) and count it in the ingest summary
vehicle:
  wheelbase_m: ${platform.wheelbase_m}   # L_v in alpha = S_v*arctan(L_v*kappa), m (from the platform preset)
  steering_ratio: 14.7  # S_v: steering-wheel angle / road-wheel angle (VISTA default)
camera:                 # intrinsics of the RAW frames (before crop/resize); used for view synthesis
  fx: null              # focal length x, px (null: from hfov_deg)
  fy: null              # focal length y, px (null: = fx)
  cx: null              # principal point x, px, pixel-centre convention (null: image centre)
  cy: null              # principal point y, px (null: image centre)
  hfov_deg: 60.0        # horizontal field of view used when fx is null, degrees
  height_m: ${platform.camera_height_m}   # camera height above the road, m (from the platform preset)
  pitch_rad: ${platform.camera_pitch_rad}   # camera pitch, rad, + = looking down (from the platform preset)
udacity:
  camera: center        # driving_log.csv / interpolated.csv camera: center | left | right
  log_steering_to_wheel_rad: 6.414   # driving_log steering in [-1, 1] x this = steering-wheel angle, rad (25 deg road wheel x 14.7)
  log_steering_sign: -1.0            # driving_log steering is + to the right; synbench curvature is + to the left
  log_fps: 15.0                      # frame rate assumed when the image names carry no capture time, Hz (the simulator samples every 1/15 s)
  speed_to_mps: 0.44704              # driving_log speed unit (mph) -> m/s
  angle_sign: 1.0                    # interpolated.csv angle (steering wheel, rad) sign: + = left
video:
  csv: null             # label CSV beside the video (null: <video stem>.csv)
  label: auto           # auto | curvature | steering | yaw_rate (auto: the first of curvature, steering_angle, yaw_rate present)
  steering_unit: rad    # unit of a steering_angle column: rad | deg
vista:
  min_speed_mps: 2.5         # frames slower than this are dropped (VISTA does the same), m/s
  max_curvature: 0.3333      # frames with |yaw_rate/speed| >= this are dropped (VISTA: 1/3), 1/m
trace:                       # `synbench export-trace`: data/<name>/frames.parquet -> VISTA trace folders
  out: null                  # output folder (null: <paths.data>/<name>-vista); one trace per episode inside
  episodes: null             # episode ids to export (null: all)
  split: null                # export only episodes of this split: train | val | test (null: any)
  codec: MJPG                # camera_front.avi codec: MJPG (VISTA's usual, lossy) | FFV1 (lossless)
  margin:                    # roadsim recordings: export a wider camera (same focal length) around the recorded frame, so VISTA can render the policy's view off the recorded pose instead of black (null: the frames as recorded)
    lateral_m: 1.5           # offset from the recorded path the margin covers, m
    yaw_rad: 0.15            # heading difference from the recorded one it covers, rad
    forward_m: null          # distance to the nearest recorded frame it covers, m (null: half the longest step between frames)
ncp_h5:
  images_key: camera_front   # h5 dataset of uint8 (N, H, W, 3) frames
  time_key: timestamp        # h5 dataset of timestamps, s
  label_key: inverse_r       # h5 dataset of curvature, 1/m
  speed_key: null            # h5 dataset of speed, m/s (null: use speed_mps)
  speed_mps: ${platform.speed_mps}   # speed when the h5 has none, m/s (from the platform preset)
