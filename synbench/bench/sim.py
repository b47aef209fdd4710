"""``synbench bench sim``: roadsim render frames/s per resolution and mode, and batched closed-loop
car-steps/s (render + expert + vehicle + crash check) for roadsim.bench.batch cars.

Render modes: ``numpy`` (the reference), and with numba ``numba_v1`` (the previous numba kernel, kept
for this comparison and the equality test only), ``numba_serial`` (the kernel on one thread) and
``numba_parallel`` (on ``threads`` threads); all four give the same images bit for bit. Each row
gives frames/s per mode and the ratios parallel/v1, parallel/serial and parallel/numpy.

Backends are timed round-robin (synbench.bench.timing.interleaved_medians) so machine noise hits
them alike; medians of wall time are reported, with the load average at the start because the
machine may be shared, and for the closed loop also car-steps per CPU-second (process time summed
over threads: multiply by the idle cores for what an unshared machine gives). Targets: >= 1000 car-steps/s for 125 cars at 78x200
(issue 3), and >= 10 000 frames/s rendered at 78x200 (issue 17; ``meets_target`` in that row).
"""
from __future__ import annotations

import os
import statistics
import time

import numpy as np

from omegaconf import DictConfig, OmegaConf

from synbench import console
from synbench.bench.timing import interleaved_medians
from synbench.roadsim import Camera, Fleet, make_roads
from synbench.roadsim.render import numba


#: the renderer's target (issue 17): frames/s at 78x200 on 2 cores, by the fastest mode
RENDER_TARGET_SIZE, RENDER_TARGET_FPS = (78, 200), 10000.0


def _with(rc, **changes):
    """A copy of the roadsim config with ``changes`` (dotted keys) applied."""
    c = OmegaConf.create(OmegaConf.to_container(rc, resolve=True))
    for k, v in changes.items():
        OmegaConf.update(c, k, v)
    return c


def _numba_modes(fleet: Fleet, threads: int) -> dict:
    """Callables rendering ``fleet``'s current views with the v1 kernel (``threads`` threads), the kernel on
    one thread, and on ``threads`` threads."""
    from synbench.roadsim import render as R

    def v1():
        o = np.empty((fleet.n, fleet.cam.height * fleet.cam.width, 3), np.uint8)
        R._render_numba_v1(o, fleet.cam.width, fleet.cam.rays, fleet.look, fleet.pack, fleet.geom,
                           *(np.ascontiguousarray(v, np.float64) for v in (fleet.x, fleet.y, fleet.yaw, fleet.s)))
        return o

    def serial():
        numba.set_num_threads(1)
        try:
            return fleet.observe()
        finally:
            numba.set_num_threads(threads)

    return {"numba_v1": v1, "numba_serial": serial, "numba_parallel": fleet.observe}


def run(cfg: DictConfig) -> dict:
    rc, b = cfg.roadsim, cfg.roadsim.bench
    repeats, batch, steps = int(cfg.bench.repeats), int(b.batch), int(b.steps)
    if numba is not None and int(cfg.threads) > 0:
        numba.set_num_threads(min(int(cfg.threads), numba.config.NUMBA_NUM_THREADS))
    backends = ["numpy"] + (["numba"] if numba is not None else [])
    threads = numba.get_num_threads() if numba is not None else 0
    roads = make_roads(rc, "test", batch, int(cfg.seed))
    out: dict = {"batch": batch, "backends": backends, "load_average_1min": os.getloadavg()[0],
                 "numba_threads": threads, "render": []}
    fleets = {}
    for h, w in b.resolutions:
        fleets = {be: Fleet(roads, Camera.from_cfg(_with(rc.camera, height=int(h), width=int(w))),
                            _with(rc, backend=be), "summer", int(cfg.seed)) for be in backends}
        for f in fleets.values():
            f.step(f.expert())                          # move off the spawn point (and compile numba)
        modes = {"numpy": fleets["numpy"].observe}
        if numba is not None:
            modes.update(_numba_modes(fleets["numba"], threads))
        med = interleaved_medians(modes, repeats=repeats, warmup=1)
        row = {"height": int(h), "width": int(w), **{f"{m}_frames_per_s": batch / t for m, t in med.items()}}
        if numba is not None:
            row["numba_frames_per_s"] = row["numba_parallel_frames_per_s"]
            row["numba_over_numpy"] = med["numpy"] / med["numba_parallel"]
            row["parallel_over_v1"] = med["numba_v1"] / med["numba_parallel"]
            row["parallel_over_serial"] = med["numba_serial"] / med["numba_parallel"]
        if (int(h), int(w)) == RENDER_TARGET_SIZE:      # judged on the fastest mode
            row["target_frames_per_s"] = RENDER_TARGET_FPS
            row["meets_target"] = batch / min(med.values()) >= RENDER_TARGET_FPS
        out["render"].append(row)
        console.out.print(f"render {h}x{w}: " + ", ".join(f"{m} {batch / t:.0f}" for m, t in med.items()) + " frames/s"
                          + (f"; parallel/v1 {row['parallel_over_v1']:.2f}x, parallel/serial "
                             f"{row['parallel_over_serial']:.2f}x on {threads} threads" if numba is not None else "")
                          + (f" (target >= {RENDER_TARGET_FPS:.0f} frames/s: {'met' if row['meets_target'] else 'missed'})"
                             if "meets_target" in row else ""))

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

