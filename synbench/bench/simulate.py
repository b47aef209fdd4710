"""``synbench bench simulate``: wall time of the closed-loop grid, networks x seasons x noise x episodes.

Drives untrained policies of the preset's networks (``networks`` of the experiment; weights do not
change the cost of a step) through exactly what ``synbench simulate`` computes — batched render,
policy and vehicle steps, and every metric — without writing files. An untrained policy leaves the
road within seconds and a crashed car's steps are not driven, so by default (``bench.steer=expert``)
each car follows roadsim's noise-free expert while its policy computes its command on the same frames
(:class:`Steered`): every episode runs its full length, the grid's worst case, which trained policies
approach; ``bench.steer=policy`` lets the policies steer. ``experiment=paper`` gives
the paper grid: 5 networks x 2 seasons x 3 noise levels x 125 episodes at 78x200. Reports the wall
time per network and in total, episodes/s and car-steps/s, and whether it meets the target: 5 minutes on a
CPU with native bf16 (or a GPU), 15 without (the head then runs in float32).
With ``simulate.steps`` set (short episodes, a quick measurement) ``projected_full_length_s`` is the
time of the same grid at full length (simulate.seconds / dt steps, no early crashes): the heads' compiles
once, as measured, and the rest at the car-steps/s measured without them — a projection, labelled as such, never a measurement; so is a full-length run in which
some car crashed or ended early (it drove fewer car-steps than the grid has). Under perf.compile=auto a
short run compiles the head where the full-length run would (:func:`full_length_compile`), so the projection
is of the head that run would drive with, not of the eager one a 20-step run alone would get. With another world given
(``sim=vista sim.traces=[...]``) each network is also driven there, in the same run, and timed
beside roadsim (``other_sims``: car-steps/s in each; totals stay roadsim's). ``bench.simulate_vista`` (auto: where
VISTA imports, else one line saying why) adds ``vista``: the first network on a small grid in roadsim, in VISTA
in-process and in VISTA through its worker (sim=external), per batched step, with the protocol's overhead.
"""
from __future__ import annotations

import time

import torch
from omegaconf import DictConfig, OmegaConf

from synbench import console
from synbench.config import CONF_DIR
from synbench.errors import UserError, environment_problem, one_line
from synbench.networks import network_id
from synbench.perception.precision import cpu_bf16
from synbench.seeding import resolve_device, seed_everything

#: the paper grid's wall-time target on 2 CPU cores, s: with native bf16 (or on a GPU), and without
TARGET_S = {"bf16": 300.0, "fp32": 900.0}


def target_s(device) -> tuple[float, str]:
    """(the grid's target in s, why) for ``device``: TARGET_S by whether the head can run in native bf16."""
    if torch.device(device).type == "cuda":
        return TARGET_S["bf16"], "GPU"
    native, why = cpu_bf16()
    return TARGET_S["bf16" if native else "fp32"], why


class Steered:
    """A closed-loop driver that runs ``policy`` every step (input, head, cell: all timed as the policy's)
    and hands the world ``reference``'s command instead (a synbench.sim.reference.ReferenceDriver): the
    cost of driving the policy, on a trajectory that stays on the road. Anything else is the policy's."""

    def __init__(self, policy, reference):
        self.__dict__.update(policy=policy, reference=reference)

    def __getattr__(self, name):
        return getattr(self.policy, name)

    def __setattr__(self, name, value):       # drive() sets ``timer``: the policy's
        setattr(self.policy, name, value)

    def for_group(self, world, group: int, episodes: int) -> "Steered":
        return Steered(self.policy.for_group(world, group, episodes), self.reference.for_group(world, group, episodes))

    def step(self, frames, noise_std: float = 0.0, generators=None):
        """-> the reference's kappa (B,) 1/m, the policy's state (B, neurons)."""
        _, x = self.policy.step(frames, noise_std=noise_std, generators=generators)
        return self.reference.step(frames)[0], x


def full_length_compile(cfg: DictConfig) -> bool | None:
    """perf.compile to drive with: under perf.compile=auto with simulate.steps set, what
    synbench.perception.compiled.decide gives the same grid at full length (simulate.seconds); else None (the
    setting stands)."""
    from synbench.perception.compiled import compile_mode, decide
    from synbench.sim.closedloop import closed_loop_frames
    if compile_mode(cfg) != "auto" or not cfg.simulate.get("steps"):
        return None
    return decide(cfg, closed_loop_frames(cfg, full_length=True))[0]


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
    from synbench.sim.reference import ReferenceDriver

    seed_everything(int(cfg.seed))
    steer = str(cfg.bench.get("steer", "expert"))
    if steer not in ("expert", "policy"):
        raise UserError(f"config key bench.steer={steer!r}; valid: expert, policy")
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
        compile_full = full_length_compile(ncfg)
        if compile_full is not None:
            ncfg.perf.compile = compile_full
        policy = build_policy(ncfg, (int(cam.height), int(cam.width)), device=device).eval()
        driver = Steered(policy, ReferenceDriver("expert", policy.input_size)) if steer == "expert" else policy
        parts: dict = {}
        t0 = time.perf_counter()
        with torch.inference_mode():
            _, eps, conds, timing = simulate_policy(ncfg, driver, device, parts)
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
    truncated = car_steps < full_car_steps          # short episodes, or cars that crashed or ended early
    # the projection when episodes were cut short: the compiles once, the driving at its measured rate
    projected_s = compile_s + full_car_steps * max(total - compile_s, 0.0) / car_steps if car_steps else float("inf")
    expected_s = projected_s if truncated else total
    target, target_why = target_s(device)
    grid = f"{len(networks)} networks x {len(sc.seasons)} seasons x {len(sc.noise_levels)} noise x {int(sc.episodes)} episodes"
    summary = {"grid": grid, "steer": steer, "full_length_car_steps": full_car_steps, "networks": rows,
               "wall_s": total, "episodes": episodes, "car_steps": car_steps,
               "episodes_per_s": episodes / total, "car_steps_per_s": car_steps / total,
               "steps_per_episode": int(sc.steps) if sc.steps else full_steps,
               # what the same grid with full-length episodes (simulate.seconds) would take at the measured rate
               "projected_full_length_s": projected_s,
               "is_paper_grid": (len(networks), len(sc.seasons), len(sc.noise_levels), int(sc.episodes)) == (5, 2, 3, 125),
               "resolution": [int(cam.height), int(cam.width)], "device": str(device),
               "threads": torch.get_num_threads(), "target_s": target, "target_why": target_why, "compile_s": compile_s,
               "parts_ms_per_step": per_step_ms(parts_all), "slowest_part": slowest(parts_all),
               # judged on the full-length grid: a measurement, or the projection when simulate.steps cut it short
               "meets_target": expected_s < target, "target_judged_on": "projection" if truncated else "measurement",
               "other_sims": others}
    console.out.print(f"[bold]per step[/] (all networks, world steps of every car at once): {parts_line(parts_all)}; "
                      f"slowest: [bold]{slowest(parts_all)}[/]; compile {compile_s:.1f} s in all", soft_wrap=True)
    console.out.print(f"[bold]grid[/] {grid} at {cam.height}x{cam.width} on {device}, steered by the "
                      f"{'expert' if steer == 'expert' else 'policies'}: {total:.1f} s, "
                      f"{car_steps} of {full_car_steps} car-steps, "
                      f"{episodes / total:.1f} episodes/s, {car_steps / total:.0f} car-steps/s "
                      f"(target < {target:.0f} s for full-length episodes, {target_why}: "
                      f"{'met' if expected_s < target else 'missed'}"
                      f"{f', projected {expected_s:.0f} s at this rate' if truncated else ''})", soft_wrap=True)
    if bool(cfg.bench.get("simulate_external", False)):
        summary["external"] = external_row(cfg, networks[0], rows[0], device)
    mode = str(cfg.bench.get("simulate_vista", "auto")).lower()
    if mode not in ("auto", "true", "false"):
        raise UserError(f"config key bench.simulate_vista={mode!r}; valid: auto, true, false")
    if mode != "false":
        try:
            summary["vista"] = vista_rows(cfg, networks[0], device, required=mode == "true")
        except Exception as e:   # auto: VISTA passed its check, yet the machine failed it (a full disk, ...)
            if mode == "true" or not environment_problem(e):
                raise
            console.out.print(f"[yellow]skipped[/] VISTA in bench simulate: {one_line(e)}", soft_wrap=True)
            summary["vista"] = {"skipped": True, "reason": one_line(e)}
    return summary


def bench_traces(cfg: DictConfig, folder, steps: int) -> list:
    """VISTA trace folders for the bench: sim.traces when sim=vista gives them, else one roadsim recording
    (roadsim's expert on a train road, the bench's camera) of ``steps`` control steps + 2 s, written to ``folder``
    as export-trace writes it (synbench.data.vista_trace.write_trace)."""
    from pathlib import Path

    from synbench.data.sources import sim as sim_source
    from synbench.data.vista_trace import write_trace

    if str(cfg.sim.name) == "vista" and cfg.sim.get("traces"):
        return [str(p) for p in cfg.sim.traces]
    rc = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    rc.season = "summer"
    rc.roadsim.dataset.train_episodes, rc.roadsim.dataset.val_episodes = 1, 0
    rc.roadsim.dataset.frames = int(steps + round(2.0 / float(cfg.roadsim.dt)))
    rec = sim_source.read(rc)
    c = rec.columns
    out = Path(folder) / "episode_0000"
    write_trace(out, rec.images, c["t"], c["speed"], c["curvature"], rec.meta["camera"], fps=1.0 / float(rc.roadsim.dt),
                lane=(c["lateral_offset"], c["heading_error"]))
    return [str(out)]


def vista_rows(cfg: DictConfig, net, device, required: bool = False) -> dict:
    """The first network in VISTA in-process (sim=vista) and through the VISTA worker (sim=external with
    synbench/sim/worker_vista.py in a subprocess of this interpreter), beside in-process roadsim, on the same small
    grid (bench.vista_episodes cars at noise 0, bench.vista_steps steps): per batched step the ms of each part
    (render, the policy's parts, vehicle = the world's step and state, protocol = the rest of the loop), and
    for the worker the round trip, its own reset/step time and the protocol's overhead (round trip minus own time;
    target <= 1 ms). Where VISTA cannot be imported: one line and {"skipped": True, "reason": ...} (required: an
    error)."""
    import sys
    import tempfile
    from pathlib import Path

    from synbench.policy import build_policy
    from synbench.roadsim import Camera
    from synbench.sim.closedloop import simulate_policy
    from synbench.sim.external import last_stats
    from synbench.sim.vista_adapter import vista_missing

    why = vista_missing()
    if why:
        if required:
            raise UserError(f"bench.simulate_vista=true but {why}")
        console.out.print(f"[yellow]skipped[/] VISTA in bench simulate: {why}", soft_wrap=True)
        return {"skipped": True, "reason": why}
    e, steps = int(cfg.bench.vista_episodes), int(cfg.bench.vista_steps)
    if e < 1 or steps < 2:
        raise UserError(f"config keys bench.vista_episodes={e}, bench.vista_steps={steps}: need >= 1 and >= 2")
    ncfg = network_cfg(cfg, str(net["model"]), str(net["wiring"]), int(net["size"]))
    ncfg.simulate.episodes, ncfg.simulate.steps, ncfg.simulate.noise_levels = e, steps, [0.0]
    ncfg.simulate.seasons = ["summer"]
    cam = Camera.from_cfg(ncfg.roadsim.camera)
    size = (int(cam.height), int(cam.width))
    name = network_id(net["model"], net["wiring"], net["size"])
    vnode = OmegaConf.load(CONF_DIR / "sim" / "vista.yaml")
    if str(cfg.sim.name) == "vista":
        vnode = OmegaConf.merge(vnode, OmegaConf.to_container(cfg.sim, resolve=True))
    out: dict = {"network": name, "cars": e, "steps": steps, "target_overhead_ms": 1.0}
    with tempfile.TemporaryDirectory(prefix="synbench-bench-vista-") as tmp:
        traces = bench_traces(ncfg, tmp, steps)
        out["traces"] = traces if str(cfg.sim.name) == "vista" else "a roadsim recording of this bench's camera"
        vnode.traces, vnode.season = traces, "summer"
        cfgs = {"roadsim": OmegaConf.create(OmegaConf.to_container(ncfg, resolve=True))}
        cfgs["vista"] = OmegaConf.create(OmegaConf.to_container(ncfg, resolve=True))
        cfgs["vista"].sim = vnode
        cfgs["vista"] = OmegaConf.create(OmegaConf.to_container(cfgs["vista"], resolve=True))   # ${platform...}
        enode = OmegaConf.load(CONF_DIR / "sim" / "external.yaml")
        enode.python, enode.worker = sys.executable, str(Path(__file__).resolve().parents[1] / "sim" / "worker_vista.py")
        enode.config = {k: v for k, v in OmegaConf.to_container(cfgs["vista"].sim).items() if k != "name"}
        cfgs["external"] = OmegaConf.create(OmegaConf.to_container(ncfg, resolve=True))
        cfgs["external"].sim = enode
        cfgs["external"] = OmegaConf.create(OmegaConf.to_container(cfgs["external"], resolve=True))
        warm = OmegaConf.create(OmegaConf.to_container(cfgs["roadsim"]))
        warm.simulate.steps = 2
        with torch.inference_mode():     # numba and torch's first calls, outside the timed drives
            simulate_policy(warm, build_policy(warm, size, device=device).eval(), device)
        for key, c in cfgs.items():
            torch.manual_seed(int(cfg.seed))
            policy = build_policy(c, size, device=device).eval()
            parts: dict = {}
            t0 = time.perf_counter()
            with torch.inference_mode():
                _, _, _, timing = simulate_policy(c, policy, device, parts)
            wall = time.perf_counter() - t0
            ms = per_step_ms(parts)
            n = max(int(parts.get("steps", 0)), 1)
            row = {"wall_s": wall, "car_steps": timing["car_steps"], "car_steps_per_s": timing["car_steps"] / wall,
                   "step_ms": 1e3 * parts.get("loop", 0.0) / n, "parts_ms_per_step": ms}
            if key == "external":
                st = last_stats()
                row.update({"worker_start_s": st.get("start_s"), "steps_timed": st.get("steps"),
                            "step_rtt_median_ms": 1e3 * st.get("rtt_median_s", float("nan")),
                            "step_work_median_ms": 1e3 * st.get("work_median_s", float("nan")),
                            "step_overhead_median_ms": 1e3 * st.get("overhead_median_s", float("nan"))})
            out[key] = row
    r, v, x = out["roadsim"], out["vista"], out["external"]
    console.out.print(f"{'VISTA':>14}: {name}, {e} cars x {steps} steps at {size[0]}x{size[1]}; ms per batched step: "
                      f"roadsim {r['step_ms']:.2f}, VISTA in-process {v['step_ms']:.2f} ({parts_line(parts_of(v))}), "
                      f"VISTA worker {x['step_ms']:.2f} (round trip {x['step_rtt_median_ms']:.2f}, worker "
                      f"{x['step_work_median_ms']:.2f}, protocol overhead {x['step_overhead_median_ms']:.2f} ms, "
                      f"target <= 1 ms; worker start {x['worker_start_s'] or float('nan'):.1f} s)", soft_wrap=True)
    return out


def parts_of(row: dict) -> dict:
    """A row's parts_ms_per_step back as parts_line's input (seconds over one step)."""
    return {**{k: v / 1e3 for k, v in row["parts_ms_per_step"].items()}, "steps": 1}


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
