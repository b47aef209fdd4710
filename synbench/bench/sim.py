"""``synbench bench sim``: roadsim render frames/s per resolution and backend, and batched closed-loop
car-steps/s (render + expert + vehicle + crash check) for roadsim.bench.batch cars.

Backends are timed round-robin (synbench.bench.timing.interleaved_medians) so machine noise hits
them alike; medians of wall time are reported, with the load average at the start because the
machine may be shared, and for the closed loop also car-steps per CPU-second (process time summed
over threads: multiply by the idle cores for what an unshared machine gives). The target of issue 3: >= 1000 car-steps/s for 125 cars at 78x200.
"""
from __future__ import annotations

import os
import statistics
import time

from omegaconf import DictConfig, OmegaConf

from synbench import console
from synbench.bench.timing import interleaved_medians
from synbench.roadsim import Camera, Fleet, make_roads
from synbench.roadsim.render import numba


def _with(rc, **changes):
    """A copy of the roadsim config with ``changes`` (dotted keys) applied."""
    c = OmegaConf.create(OmegaConf.to_container(rc, resolve=True))
    for k, v in changes.items():
        OmegaConf.update(c, k, v)
    return c


def run(cfg: DictConfig) -> dict:
    rc, b = cfg.roadsim, cfg.roadsim.bench
    repeats, batch, steps = int(cfg.bench.repeats), int(b.batch), int(b.steps)
    if numba is not None and int(cfg.threads) > 0:
        numba.set_num_threads(min(int(cfg.threads), numba.config.NUMBA_NUM_THREADS))
    backends = ["numpy"] + (["numba"] if numba is not None else [])
    roads = make_roads(rc, "test", batch, int(cfg.seed))
    out: dict = {"batch": batch, "backends": backends, "load_average_1min": os.getloadavg()[0],
                 "numba_threads": numba.get_num_threads() if numba is not None else 0, "render": []}
    fleets = {}
    for h, w in b.resolutions:
        fleets = {be: Fleet(roads, Camera.from_cfg(_with(rc.camera, height=int(h), width=int(w))),
                            _with(rc, backend=be), "summer", int(cfg.seed)) for be in backends}
        for f in fleets.values():
            f.step(f.expert())                          # move off the spawn point (and compile numba)
        med = interleaved_medians({be: f.observe for be, f in fleets.items()}, repeats=repeats, warmup=1)
        row = {"height": int(h), "width": int(w),
               **{f"{be}_frames_per_s": batch / t for be, t in med.items()}}
        if "numba" in med:
            row["numba_over_numpy"] = med["numpy"] / med["numba"]
        out["render"].append(row)
        console.out.print(f"render {h}x{w}: " + ", ".join(f"{be} {batch / t:.0f} frames/s" for be, t in med.items()))

    # closed loop at the last (largest) resolution with the fastest backend
    be = backends[-1]
    fleet = fleets[be]

    def loop():
        if fleet.state()["at_end"].any():      # long benches: start over rather than drive off the roads
            fleet.reset()
        for _ in range(steps):
            fleet.observe()
            fleet.step(fleet.expert())
            fleet.state()

    def vehicle_only():
        for _ in range(steps):
            fleet.step(fleet.expert())
            fleet.state()

    fleet.reset()
    med = interleaved_medians({"loop": loop, "vehicle": vehicle_only}, repeats=max(3, repeats // 2), warmup=1)
    cpu = []                     # process CPU time (all threads): what the loop costs, whatever the load
    for _ in range(max(3, repeats // 2)):
        c0 = time.process_time()
        loop()
        cpu.append(time.process_time() - c0)
    h, w = b.resolutions[-1]
    out["closed_loop"] = {"height": int(h), "width": int(w), "backend": be, "cars": batch,
                          "car_steps_per_s": batch * steps / med["loop"],
                          "vehicle_car_steps_per_s": batch * steps / med["vehicle"],
                          "car_steps_per_cpu_s": batch * steps / statistics.median(cpu),
                          "crashed": int(fleet.state()["crashed"].sum())}
    cl = out["closed_loop"]
    console.out.print(f"closed loop {h}x{w}, {batch} cars ({be}): {cl['car_steps_per_s']:.0f} car-steps/s "
                      f"(vehicle + expert alone {cl['vehicle_car_steps_per_s']:.0f}); {cl['car_steps_per_cpu_s']:.0f} per CPU-second; "
                      f"load average {out['load_average_1min']:.1f} on {os.cpu_count()} cores")
    return out

