name: external       # closed-loop backend: a simulator in another interpreter, over the outside-world protocol (docs/extending.md)
python: null         # interpreter that runs the worker, e.g. /opt/vista-venv/bin/python (null: synbench's own)
worker: null         # the worker: path/to/file.py[:Class] or package.module[:Class] (class default World), e.g. synbench.sim.worker_roadsim
config: {}           # passed verbatim to the worker's constructor (hello message): its own settings, e.g. {experiment: smoke} for worker_roadsim
timeout_s: 60.0      # most seconds to wait for any reply (hello with the worker's imports, reset, step) before the worker counts as hung
road_width: ${platform.lane_width_m}   # synbench's crash rule on the worker's poses: |lateral offset| > road_width / 2, m (platform.lane_width_m)
max_heading_rad: 0.3141592653589793  # ... or |heading error| > this, rad (pi/10); crashes the worker reports count too
shared_memory: true  # frames through a shared-memory file (/dev/shm) when the worker offers it, instead of the pipe (one copy instead of two)
