"""Batched closed loop: one render, one policy step per noise group, one vehicle step for all cars.

A *world* is any object with the Fleet protocol of ``synbench.roadsim.Fleet`` (the replay and VISTA
adapters provide it too)::

    world.observe() -> uint8 (N, H, W, 3)     world.step(kappa (N,))     world.state() -> dict of (N,)

with state keys t, x, y, yaw, lateral_offset, heading_error, road_curvature, crashed (sticky) and
distance, and optionally ``done`` or roadsim's ``at_end`` (the car reached the end of its road or
recording: its episode ends there, without a crash).

The N cars are G noise groups of E episodes: car g*E + e drives episode e at noise level g, from
the same spawn and with the same per-episode noise stream (``episode_generator(seed, e)``) in every
group, so the clean and noisy runs of an episode differ by the noise alone.
"""
from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import torch

from synbench import console
from synbench.errors import UserError
from synbench.metrics.activity import CONSTANT_POLICIES, activity_correlation
from synbench.metrics.driving import crash_likelihood, lipschitz, mean_std, position_gap, trajectory_similarity
from synbench.perception.noise import StepNoise, noise_std

#: per-step fields recorded from the world's state (before the action of that step)
STATE_FIELDS = ("t", "x", "y", "yaw", "lateral_offset", "heading_error", "road_curvature")
#: optional per-car flags a world's final state may carry (sim=vista): ``crashed_vista``, a second crash
#: rule reported beside ``crashed``; ``cut_short``, the episode hit the end of its recording early
EPISODE_FLAGS = ("crashed_vista", "cut_short")


@dataclass
class Rollout:
    """What one batched drive recorded. Arrays are (T, N) unless noted; N = G * E cars.

    ``alive[t, i]``: car i was on the road (not crashed, not done) when it acted at step t, so its
    episode is the rows where alive is true; ``crash_step[i]``: the step whose action crashed it
    (-1 if none); ``distance[i]``: metres driven; ``states``: (T, N, neurons) float32.
    """
    fields: dict[str, np.ndarray]
    kappa_pred: np.ndarray
    states: np.ndarray
    alive: np.ndarray
    crash_step: np.ndarray
    distance: np.ndarray
    dt: float
    flags: dict = field(default_factory=dict)   # EPISODE_FLAGS the world reported: name -> bool (N,)


#: the parts of a closed-loop step that ``drive(parts=...)`` times; ``policy`` is a reference
#: driver's whole step (a Policy's is split into input, head and cell), ``protocol`` everything else
PARTS = ("render", "input", "head", "cell", "policy", "vehicle", "protocol")


def drive(world, policy, noise_stds, episodes: int, steps: int, dt: float, seed: int,
          device: torch.device | str = "cpu", parts: dict | None = None, perturbs=None,
          batched: bool = False) -> Rollout:
    """Drive G = len(noise_stds) groups of ``episodes`` cars for at most ``steps`` steps of ``dt`` s.

    ``policy`` is copied once per group (each copy holds its group's recurrent state), so a single
    render serves every noise level; a driver with ``for_group(world, g, episodes)`` (the reference
    drivers, synbench.sim.reference; a Policy's view shares its modules and compiled head) is bound
    to its group's cars instead. Stops early once every car has crashed or finished.

    ``parts``, when a dict, gets seconds added per part of :data:`PARTS` (render = world.observe,
    input / head / cell = Policy.step's parts: uint8 -> float frames + camera noise, the conv head,
    the cell step and its outputs; vehicle = world.step + world.state, protocol = the
    rest of the loop); None (the default) times nothing. ``perturbs`` (one per group, None for none) are
    camera corruptions handed to each group's ``Policy.step`` (the stress stage). A group whose cars have
    all crashed or finished is not stepped any more (its rows are past every episode's end).

    ``batched`` (a Policy only): one head and cell call per step for the cars of every group still on the
    road (``Policy.advance`` on their rows), instead of one per group: the same noise draws, corruptions and
    recurrent states, at the cost of batch-size-dependent rounding in the head (a group's numbers then
    depend on which groups are still driving, deterministically); the stress stage's many small groups.
    """
    stds = [float(s) for s in noise_stds]
    perturbs = list(perturbs) if perturbs is not None else [None] * len(stds)
    n = len(stds) * episodes
    batched = batched and hasattr(policy, "advance")
    policies = [] if batched else [policy.for_group(world, g, episodes) if hasattr(policy, "for_group")
                                   else copy.deepcopy(policy) for g in range(len(stds))]
    noise = StepNoise(seed, episodes, device)     # one draw per step, shared by the noise groups
    for p in policies:
        p.reset(episodes)
    if batched:
        policy.reset(n)
    fields = {k: np.full((steps, n), np.nan) for k in STATE_FIELDS}
    kappa_pred = np.full((steps, n), np.nan)
    states = None
    alive = np.zeros((steps, n), dtype=bool)
    crash_step = np.full(n, -1, dtype=np.int64)
    on_road = np.ones(n, dtype=bool)
    distance = np.zeros(n)
    timed = parts is not None
    split = timed and all(hasattr(p, "timer") for p in policies or [policy])   # Policy: head and cell timed inside
    if timed:
        for p in (policies or [policy]) if split else ():
            p.timer = parts
        clock = time.perf_counter
        t_loop = clock()
    st = world.state()
    for t in range(steps):
        for k in STATE_FIELDS:
            fields[k][t] = st[k]
        alive[t] = on_road
        if timed:
            t1 = clock()
        frames = world.observe() if getattr(policy, "needs_frames", True) else np.zeros((n, 0, 0, 3), np.uint8)
        if timed:
            t2 = clock()
            parts["render"] = parts.get("render", 0.0) + (t2 - t1)
        kappa = np.empty(n)
        xs = []
        noise.next_step()
        if batched:
            kappa, x_all = _batched_step(policy, frames, stds, perturbs, noise, on_road, episodes)
            _check_finite(kappa, t, dt, "the stress ladders")
        for g, (p, std, f) in enumerate(zip(policies, stds, perturbs)):
            sl = slice(g * episodes, (g + 1) * episodes)
            if states is not None and not on_road[sl].any():    # the whole group is off the road: nothing to drive
                kappa[sl] = 0.0
                xs.append(np.zeros((episodes, states.shape[2]), np.float32))
                continue
            kw = {"perturb": f} if f is not None else {}
            k_g, x_g = p.step(frames[sl], noise_std=std, generators=noise if std > 0 else None, **kw)
            _check_finite(k_g, t, dt, f"camera noise std {std:g}")
            kappa[sl] = k_g
            xs.append(np.asarray(x_g, dtype=np.float32))
        if timed and not split:
            parts["policy"] = parts.get("policy", 0.0) + (clock() - t2)
        if not batched:
            x_all = np.concatenate(xs, axis=0)
        if states is None:
            states = np.full((steps, n, x_all.shape[1]), np.nan, dtype=np.float32)
        states[t] = x_all
        kappa_pred[t] = kappa
        if timed:
            t3 = clock()
        world.step(kappa)
        after = st = world.state()      # the state after step t is the state before step t+1
        if timed:
            parts["vehicle"] = parts.get("vehicle", 0.0) + (clock() - t3)
        crashed_now = on_road & np.asarray(after["crashed"], dtype=bool)
        crash_step[crashed_now] = t
        distance[on_road] = np.asarray(after["distance"], dtype=np.float64)[on_road]
        on_road &= ~np.asarray(after["crashed"], dtype=bool)
        for key in ("done", "at_end"):
            if key in after:
                on_road &= ~np.asarray(after[key], dtype=bool)
        if not on_road.any():
            steps = t + 1
            break
    if timed:
        for p in (policies or [policy]) if split else ():
            p.timer = None
        inside = sum(parts.get(k, 0.0) for k in PARTS if k != "protocol")
        parts["loop"] = parts.get("loop", 0.0) + (clock() - t_loop)
        parts["protocol"] = parts["loop"] - inside
        parts["steps"] = parts.get("steps", 0) + steps
    cut = slice(0, steps)
    flags = {k: np.asarray(st[k], dtype=bool).copy() for k in EPISODE_FLAGS if k in st}
    return Rollout({k: v[cut] for k, v in fields.items()}, kappa_pred[cut],
                   states[cut] if states is not None else np.zeros((0, n, 0), np.float32),
                   alive[cut], crash_step, distance, float(dt), flags)


def _check_finite(k, t: int, dt: float, where: str) -> None:
    """Name a non-finite command here, not as a NaN deep in the world's step."""
    bad = ~np.isfinite(np.asarray(k, dtype=np.float64))
    if bad.any():
        raise UserError(f"the policy commanded a NaN or inf curvature at step {t} ({t * dt:g} s) for "
                        f"{int(bad.sum())} of {bad.size} cars at {where}: its weights (checkpoint) or its frames "
                        "there are not finite")


def _batched_step(policy, frames, stds, perturbs, noise, on_road, episodes: int) -> tuple[np.ndarray, np.ndarray]:
    """One Policy.advance for every group with a car on the road -> kappa (N,), states (N, neurons); the rows
    of groups no longer driving are 0. Each group's frames get its own noise (the step's shared draw) and
    corruption first, as Policy.step would give them."""
    xs, rows = [], []
    for g, (std, f) in enumerate(zip(stds, perturbs)):
        sl = slice(g * episodes, (g + 1) * episodes)
        if on_road[sl].any():
            xs.append(policy.inputs(frames[sl], std, noise if std > 0 else None, f))
            rows.append(np.arange(sl.start, sl.stop))
    n = on_road.size
    kappa = np.zeros(n)
    states = np.zeros((n, len(policy.neurons)), np.float32)
    if xs:
        idx = np.concatenate(rows)
        k, x = policy.advance(torch.cat(xs), torch.as_tensor(idx, device=xs[0].device))
        kappa[idx], states[idx] = k, x
    return kappa, states


def episode_rows(ro: Rollout, season: str, noise_levels, episodes: int, seed: int,
                 layers: dict | None = None, constant: str = "zero",
                 lipschitz_warmup: int = 0) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(steps table, episodes table) of one rollout; columns as CONTRIBUTING's artifact list.

    Similarity and position gap compare each episode with the same episode at noise 0 (the clean
    run, itself included: 1 and 0); without a noise-0 group they are NaN. The "driven curvature"
    of the similarity is the curvature the policy commanded at each step (kappa_pred, 1/m), as
    frames.parquet's curvature is the expert's command; Lipschitz is taken over the same series, twice:
    ``lipschitz`` over the whole episode (the paper's definition, docs/science.md §5) and ``lipschitz_warm`` after
    its first ``lipschitz_warmup`` steps (the network starts from a zero state, and its first outputs
    can jump while the state settles; NaN when fewer than 2 steps remain). ``offset_rms_m`` is how well the
    car kept its lane: the RMS of its lateral offset from the lane centre (m) over the episode's steps, the
    recovery from its spawn offset included (every driver starts from the same spawns).
    """
    levels = [float(v) for v in noise_levels]
    clean = levels.index(0.0) if 0.0 in levels else None
    ep_rows, step_frames = [], []
    n_neurons = ro.states.shape[2]

    def series(i):
        rows = np.flatnonzero(ro.alive[:, i])
        return rows, ro.kappa_pred[rows, i], np.stack([ro.fields["x"][rows, i], ro.fields["y"][rows, i]], 1)

    for g, level in enumerate(levels):
        for e in range(episodes):
            i = g * episodes + e
            rows, kp, xy = series(i)
            row = {"season": season, "noise": level, "episode": e, "crashed": bool(ro.crash_step[i] >= 0),
                   "steps": int(rows.size), "time_s": rows.size * ro.dt, "distance_m": float(ro.distance[i]),
                   "lipschitz": lipschitz(kp, ro.dt), "lipschitz_warm": lipschitz(kp[lipschitz_warmup:], ro.dt),
                   "offset_rms_m": lane_offset_rms(ro.fields["lateral_offset"][rows, i]),
                   "similarity": np.nan, "position_gap_m": np.nan}
            row.update({k: bool(v[i]) for k, v in ro.flags.items()})
            if clean is not None:
                _, kc, xyc = series(clean * episodes + e)
                row["similarity"] = trajectory_similarity(kc, kp)
                row["position_gap_m"] = position_gap(xyc, xy)
            row.update(activity_correlation(ro.states[rows, i], ro.fields["road_curvature"][rows, i], layers, constant))
            row["seed"] = int(seed)
            ep_rows.append(row)
            cols = {"season": season, "noise": level, "episode": np.full(rows.size, e, np.int32),
                    "t": ro.fields["t"][rows, i], "x": xy[:, 0], "y": xy[:, 1], "yaw": ro.fields["yaw"][rows, i],
                    "lateral_offset": ro.fields["lateral_offset"][rows, i],
                    "heading_error": ro.fields["heading_error"][rows, i], "kappa_pred": kp,
                    "kappa_road": ro.fields["road_curvature"][rows, i], "crashed": rows == ro.crash_step[i]}
            cols.update({f"x_{j}": ro.states[rows, i, j] for j in range(n_neurons)})
            step_frames.append(pd.DataFrame(cols))
    steps = pd.concat(step_frames, ignore_index=True) if step_frames else pd.DataFrame()
    return steps, pd.DataFrame(ep_rows)


def lane_offset_rms(offsets: np.ndarray) -> float:
    """RMS (m) of lateral offsets (m) from the lane centre; NaN for none."""
    offsets = np.asarray(offsets, np.float64)
    return float(np.sqrt(np.mean(offsets ** 2))) if offsets.size else math.nan


def conditions_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """One row per (season, noise): crash likelihood with Wilson interval and metric means/stds. With the
    flags of sim=vista: episodes flagged ``cut_short`` (the recording ended first) are left out of the crash
    counts and counted apart, km and crashes_per_km are added, and ``crashed_vista`` adds VISTA's own rule
    as crashes_vista, crash_rate_vista, wilson_lo/hi_vista and crashes_per_km_vista. The metric means use every
    episode: a cut-short episode's steps are valid driving, only its crash outcome is censored."""
    out = []
    for (season, noise), d in episodes.groupby(["season", "noise"], sort=False):
        cut = d["cut_short"].to_numpy(bool) if "cut_short" in d else np.zeros(len(d), bool)
        full = d[~cut]
        row = {"season": season, "noise": float(noise), **crash_likelihood(full["crashed"].to_numpy())}
        km = float(full["distance_m"].sum()) / 1000.0
        if "cut_short" in d or "crashed_vista" in d:     # sim=vista (the report computes roadsim's from episodes)
            row["km"], row["crashes_per_km"] = km, row["crashes"] / km if km > 0 else math.nan
        if "cut_short" in d:
            row["cut_short"] = int(cut.sum())
        if "crashed_vista" in d:
            v = crash_likelihood(full["crashed_vista"].to_numpy(bool))
            row.update({f"{k}_vista": v[k] for k in ("crashes", "crash_rate", "wilson_lo", "wilson_hi")})
            row["crashes_per_km_vista"] = v["crashes"] / km if km > 0 else math.nan
        for m in ("lipschitz", "lipschitz_warm", "offset_rms_m", "similarity", "activity_corr"):
            mean, std, _ = mean_std(d[m].to_numpy())
            row[f"{m}_mean"], row[f"{m}_std"] = mean, std
        out.append(row)
    return pd.DataFrame(out)


def closed_loop_frames(cfg, full_length: bool = False) -> int:
    """Frames the head sees in cfg's closed loop at most: seasons x noise levels x episodes x steps (with
    ``full_length``, the steps of simulate.seconds whatever simulate.steps says)."""
    sc = cfg.simulate
    dt = float(cfg.get("roadsim", {}).get("dt", 0.1))
    steps = int(sc.steps) if sc.get("steps") and not full_length else max(1, int(round(float(sc.seconds) / dt)))
    return len(sc.seasons) * len(sc.noise_levels) * int(sc.episodes) * steps


def compile_for_closed_loop(cfg, policy) -> str | None:
    """Compile a Policy's head (frozen inference graph) when cfg.perf says so for this closed loop's
    work (synbench.perception.compiled.decide); returns the reason, None for other drivers."""
    if not hasattr(policy, "compile_head") or policy.compiled is not None:
        return None
    from synbench.perception.compiled import compile_mode, decide
    yes, why = decide(cfg, closed_loop_frames(cfg))
    if yes:
        policy.compile_head("inference", strict=compile_mode(cfg) == "true", cfg=cfg)
    return why


def simulate_policy(cfg, policy, device, parts: dict | None = None) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame, dict]:
    """Drive ``policy`` on every world of cfg.sim -> (steps, episodes, conditions, timing).

    A Policy's head is compiled first where cfg.perf says so (:func:`compile_for_closed_loop`);
    timing["compile_s"] is the first compiled call's time (trace + compile or cache load), inside
    wall_s. ``parts`` (a dict) collects per-part seconds, see :func:`drive`."""
    sc = cfg.simulate
    levels = [float(v) for v in sc.noise_levels]
    if len(set(levels)) != len(levels) or any(v < 0 for v in levels):
        raise UserError(f"config key simulate.noise_levels={levels}: levels must be distinct and >= 0")
    if str(sc.constant_neuron) not in CONSTANT_POLICIES:
        raise UserError(f"config key simulate.constant_neuron={sc.constant_neuron!r}; valid: {', '.join(CONSTANT_POLICIES)}")
    try:
        stds = [noise_std(v, str(sc.noise_parameter)) for v in levels]
    except ValueError:
        raise UserError(f"config key simulate.noise_parameter={sc.noise_parameter!r}; valid: std, variance") from None
    if 0.0 not in levels:
        console.out.print("[yellow]warning[/] simulate.noise_levels has no 0.0: similarity and position gap are NaN")
    layers = {k: list(v) for k, v in getattr(getattr(policy, "net", None), "layers", {}).items()}
    steps, episodes = [], []
    t0, n_steps, n_eps = time.perf_counter(), 0, 0
    compile_why = compile_for_closed_loop(cfg, policy)
    from synbench.sim.worlds import WORLDS

    backend = WORLDS.get(str(cfg.sim.name))
    kw = {"contract": getattr(policy, "world", None)} if getattr(backend, "wants_contract", False) else {}
    if getattr(backend, "wants_frames", False):      # a world that can skip its camera for a driver that sees none
        kw["frames"] = bool(getattr(policy, "needs_frames", True))
    for spec in backend(cfg, policy.input_size, levels, **kw):
        try:
            ro = drive(spec.world, policy, stds, spec.episodes, spec.steps, spec.dt, int(cfg.seed), device, parts)
        except ValueError as e:  # the policy names both sizes when a world's frames do not fit it
            raise UserError(f"sim={cfg.sim.name}: {e}") from None
        s, e = episode_rows(ro, spec.season, levels, spec.episodes, int(cfg.seed), layers, str(sc.constant_neuron),
                            int(sc.lipschitz_warmup_steps))
        if not bool(sc.write_steps):
            s = s.iloc[0:0]
        steps.append(s)
        episodes.append(e)
        n_steps += int(ro.alive.sum())
        n_eps += len(e)
    wall = time.perf_counter() - t0
    if not episodes:
        raise UserError(f"sim={cfg.sim.name}: no episodes to drive (check simulate.seasons / the recording)")
    eps = pd.concat(episodes, ignore_index=True)
    timing = {"wall_s": wall, "episodes": n_eps, "car_steps": n_steps,
              "episodes_per_s": n_eps / wall if wall > 0 else math.nan,
              "car_steps_per_s": n_steps / wall if wall > 0 else math.nan}
    compiled = getattr(policy, "compiled", None)
    if compile_why is not None:
        timing["compile"] = compile_why
        timing["compiled"] = bool(compiled is not None and compiled.active)
        timing["compile_s"] = compiled.compile_s if compiled is not None else None
    return pd.concat(steps, ignore_index=True), eps, conditions_table(eps), timing
