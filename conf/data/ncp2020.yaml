# The NCP-2020 h5 recordings: crop box x 520..1440, y 590..950, resized to 78 x 200 (docs/references.md).
defaults:
  - default
  - _self_
crop: [520, 590, 1440, 950]   # [x0, y0, x1, y1] the lineage's crop of the 1920x1208 camera
size: [78, 200]               # [H, W] the lineage's head input
camera:
  fx: 942.21                  # px, from a VISTA params.xml for this 1920x1208 camera_front (check against your rig)
  fy: 942.91                  # px
  cx: 982.06                  # px
  cy: 617.05                  # px
  height_m: 1.6               # m
  pitch_rad: 0.0706           # rad (quaternion z -0.0353)
