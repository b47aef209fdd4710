"""synbench/sim/worker_vista.py with episode 1 (of every noise group) started 2 s before the end of the first trace, so
that it is cut short (tests/test_vista_worker.py drives sim=vista in-process with the same start frames)."""
import numpy as np

from synbench.sim import vista_adapter as va
from synbench.sim.worker_vista import World as VistaWorker

LEFT_S = 2.0
_drawn = va.start_locations


def late_starts(world, episodes, seed, need_s, need_m):
    """start_locations' draw for episode 0; (trace 0, segment 0, the frame LEFT_S s before its end) for the others."""
    tr = world.traces[0]
    ts = np.asarray(tr.good_timestamps[tr.multi_sensor.master_sensor][0], np.float64)
    late = (0, 0, int(np.searchsorted(ts, ts[-1] - LEFT_S)))
    return _drawn(world, 1, seed, need_s, need_m) + [late] * (episodes - 1)


class World(VistaWorker):
    def __init__(self, *args):
        va.start_locations = late_starts
        super().__init__(*args)
