"""``synbench bench simulate``: wall time of the closed-loop grid, networks x seasons x noise x episodes.

Drives untrained policies of the preset's networks (``networks`` of the experiment; weights do not
change the cost of a step) through exactly what ``synbench simulate`` computes — batched render,
policy and vehicle steps, and every metric — without writing files. ``experiment=paper`` gives
the paper grid: 5 networks x 2 seasons x 3 noise levels x 125 episodes at 78x200. Reports the wall
time per network and in total, episodes/s and car-steps/s, and whether it meets the 10-minute target.
With ``simulate.steps`` set (short episodes, a quick measurement) ``projected_full_length_s`` is the
time of the same grid at full length (simulate.seconds / dt steps, no early crashes) at the measured
car-steps/s — a projection, labelled as such, never a measurement. With another world given
(``sim=vista sim.traces=[...]``) each network is also driven there, in the same run, and timed
beside roadsim (``other_sims``: car-steps/s in each; totals stay roadsim's).
"""
from __future__ import annotations

import time

import torch
from omegaconf import DictConfig, OmegaConf

from synbench import console
from synbench.config import CONF_DIR
from synbench.errors import UserError
from synbench.networks import network_id
from synbench.seeding import resolve_device, seed_everything

TARGET_S = 600.0   # the target for the paper grid on the 2-core machine


def network_cfg(cfg: DictConfig, model: str, wiring: str, size: int) -> DictConfig:
    """cfg with its model / wiring groups replaced by conf/model/<model>.yaml, conf/wiring/<wiring>.yaml."""
    out = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    for group, name in (("model", model), ("wiring", wiring)):
        path = CONF_DIR / group / f"{name}.yaml"
        if not path.exists():
            raise UserError(f"networks: unknown {group} {name!r} ({path} missing)")
        node = OmegaConf.load(path)
        node.pop("defaults", None)
        out[group] = node
    out.size = int(size)
    return out


def per_step_ms(parts: dict) -> dict:
    """{part: ms per world step} of synbench.sim.closedloop.drive's ``parts`` (parts with time only)."""
    from synbench.sim.closedloop import PARTS
    n = max(int(parts.get("steps", 0)), 1)
    return {k: 1e3 * parts[k] / n for k in PARTS if parts.get(k)}


def slowest(parts: dict) -> str:
    ms = per_step_ms(parts)
    return max(ms, key=ms.get) if ms else "n/a"


def parts_line(parts: dict) -> str:
    ms = per_step_ms(parts)
    total = sum(ms.values()) or 1.0
    return ", ".join(f"{k} {v:.2f} ms ({100 * v / total:.0f} %)" for k, v in ms.items())


def run(cfg: DictConfig) -> dict:
    from synbench.policy import build_policy
    from synbench.roadsim import Camera
    from synbench.sim.closedloop import simulate_policy

    seed_everything(int(cfg.seed))
    device = resolve_device(str(cfg.device))
    cam = Camera.from_cfg(cfg.roadsim.camera)
    networks = list(cfg.get("networks") or [{"model": cfg.model.name, "wiring": cfg.wiring.name, "size": cfg.size}])
    sc = cfg.simulate
    rows, total, episodes, car_steps, others = [], 0.0, 0, 0, []
    other = str(cfg.sim.name) if str(cfg.sim.name) != "roadsim" else None
    parts_all: dict = {}
    compile_s = 0.0
    for net in networks:
        ncfg = network_cfg(cfg, str(net["model"]), str(net["wiring"]), int(net["size"]))
        ncfg.sim.name = "roadsim"
        policy = build_policy(ncfg, (int(cam.height), int(cam.width)), device=device).eval()
        parts: dict = {}
        t0 = time.perf_counter()
        with torch.inference_mode():
            _, eps, conds, timing = simulate_policy(ncfg, policy, device, parts)
        wall = time.perf_counter() - t0
        c_s = float(timing.get("compile_s") or 0.0)
        parts["head"] = parts.get("head", 0.0) - c_s      # the compile is reported on its own
        parts["compile"] = c_s
        compile_s += c_s
        for k, v in parts.items():
            parts_all[k] = parts_all.get(k, 0) + v
        name = network_id(net["model"], net["wiring"], net["size"])
        rows.append({"network": name, "wall_s": wall, "episodes": timing["episodes"],
                     "car_steps": timing["car_steps"], "crash_rate": float(eps["crashed"].mean()),
                     "compile": timing.get("compile"), "compiled": timing.get("compiled", False), "compile_s": c_s,
                     "parts_ms_per_step": per_step_ms(parts)})
        total += wall
        episodes += timing["episodes"]
        car_steps += timing["car_steps"]
        console.out.print(f"{name:>14}: {timing['episodes']} episodes, {timing['car_steps']} car-steps in {wall:.1f} s "
                          f"({timing['episodes'] / wall:.1f} episodes/s, {timing['car_steps'] / wall:.0f} car-steps/s); "
                          f"compile {c_s:.1f} s ({timing.get('compile')}); per step {parts_line(parts)}",
                          soft_wrap=True)
        if other:
            ocfg = network_cfg(cfg, str(net["model"]), str(net["wiring"]), int(net["size"]))
            t0 = time.perf_counter()
            with torch.inference_mode():
                _, _, _, ot = simulate_policy(ocfg, policy, device)
            owall = time.perf_counter() - t0
            others.append({"sim": other, "network": name, "wall_s": owall, "episodes": ot["episodes"],
                           "car_steps": ot["car_steps"], "car_steps_per_s": ot["car_steps"] / owall,
                           "roadsim_car_steps_per_s": timing["car_steps"] / wall})
            console.out.print(f"{name:>14} in sim={other}: {ot['car_steps']} car-steps in {owall:.1f} s "
                              f"({ot['car_steps'] / owall:.0f} car-steps/s; roadsim {timing['car_steps'] / wall:.0f})",
                              soft_wrap=True)
    dt = float(cfg.roadsim.dt)
    full_steps = max(1, int(round(float(sc.seconds) / dt)))     # episode length without simulate.steps
    full_car_steps = episodes * full_steps                        # upper bound: no car crashes or ends early
    truncated = bool(sc.steps) and int(sc.steps) < full_steps
    expected_s = full_car_steps / (car_steps / total) if truncated else total   # projection when episodes were cut short
    grid = f"{len(networks)} networks x {len(sc.seasons)} seasons x {len(sc.noise_levels)} noise x {int(sc.episodes)} episodes"
    summary = {"grid": grid, "networks": rows, "wall_s": total, "episodes": episodes, "car_steps": car_steps,
               "episodes_per_s": episodes / total, "car_steps_per_s": car_steps / total,
               "steps_per_episode": int(sc.steps) if sc.steps else full_steps,
               # what the same grid with full-length episodes (simulate.seconds) would take at the measured rate
               "projected_full_length_s": full_car_steps / (car_steps / total),
               "is_paper_grid": (len(networks), len(sc.seasons), len(sc.noise_levels), int(sc.episodes)) == (5, 2, 3, 125),
               "resolution": [int(cam.height), int(cam.width)], "device": str(device),
               "threads": torch.get_num_threads(), "target_s": TARGET_S, "compile_s": compile_s,
               "parts_ms_per_step": per_step_ms(parts_all), "slowest_part": slowest(parts_all),
               # judged on the full-length grid: a measurement, or the projection when simulate.steps cut it short
               "meets_target": expected_s < TARGET_S, "target_judged_on": "projection" if truncated else "measurement",
               "other_sims": others}
    console.out.print(f"[bold]per step[/] (all networks, world steps of every car at once): {parts_line(parts_all)}; "
                      f"slowest: [bold]{slowest(parts_all)}[/]; compile {compile_s:.1f} s in all", soft_wrap=True)
    console.out.print(f"[bold]grid[/] {grid} at {cam.height}x{cam.width} on {device}: {total:.1f} s, "
                      f"{episodes / total:.1f} episodes/s, {car_steps / total:.0f} car-steps/s "
                      f"(target < {TARGET_S:.0f} s for full-length episodes: "
                      f"{'met' if expected_s < TARGET_S else 'missed'}"
                      f"{f', projected {expected_s:.0f} s at this rate' if truncated else ''})", soft_wrap=True)
    if bool(cfg.bench.get("simulate_external", False)):
        summary["external"] = external_row(cfg, networks[0], rows[0], device)
    return summary


def external_row(cfg: DictConfig, net, roadsim_row: dict, device) -> dict:
    """The first network again through the reference roadsim worker (sim=external, a subprocess of this
    interpreter): wall time beside in-process roadsim's, and per batched step the round trip, the worker's
    own time (its reset/step: render and vehicle) and the protocol's overhead, round trip minus own time."""
    from synbench.policy import build_policy
    from synbench.roadsim import Camera
    from synbench.sim.closedloop import simulate_policy
    from synbench.sim.external import last_stats

    ncfg = network_cfg(cfg, str(net["model"]), str(net["wiring"]), int(net["size"]))
    node = OmegaConf.load(CONF_DIR / "sim" / "external.yaml")
    node.worker, node.config = "synbench.sim.worker_roadsim", {"roadsim": OmegaConf.to_container(ncfg.roadsim),
                                                             "threads": int(ncfg.threads)}   # as in-process
    ncfg.sim = node
    cam = Camera.from_cfg(ncfg.roadsim.camera)
    policy = build_policy(ncfg, (int(cam.height), int(cam.width)), device=device).eval()
    t0 = time.perf_counter()
    with torch.inference_mode():
        _, _, _, timing = simulate_policy(ncfg, policy, device)
    wall = time.perf_counter() - t0
    st = last_stats()
    row = {"network": roadsim_row["network"], "worker": st.get("worker"), "cars_per_step": st.get("cars"),
           "wall_s": wall, "worker_start_s": st.get("start_s"), "roadsim_wall_s": roadsim_row["wall_s"], "car_steps": timing["car_steps"],
           "steps_timed": st.get("steps"), "step_rtt_median_ms": 1e3 * st.get("rtt_median_s", float("nan")),
           "step_work_median_ms": 1e3 * st.get("work_median_s", float("nan")),
           "step_overhead_median_ms": 1e3 * st.get("overhead_median_s", float("nan")), "target_overhead_ms": 1.0}
    console.out.print(f"{'sim=external':>14}: {row['network']} through {row['worker']} in {wall:.1f} s, its start "
                      f"{row['worker_start_s'] or float('nan'):.1f} s of it (in-process {row['roadsim_wall_s']:.1f} s); per batched step of {row['cars_per_step']} cars: round trip "
                      f"{row['step_rtt_median_ms']:.2f} ms, worker {row['step_work_median_ms']:.2f} ms, protocol "
                      f"overhead {row['step_overhead_median_ms']:.2f} ms (target <= 1 ms)", soft_wrap=True)
    return row
