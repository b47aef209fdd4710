"""The training loop (docs/science.md §4): open-loop imitation on sequences, resumable to the bit.

Recipe: sequences of T = 32 frames from a zero state, batch 32, AdamW (lr 1e-3, weight decay 1e-6)
with the learning rate cosine-decayed to 0 over every optimiser step of the run, after a linear rise over the
first ``train.warmup_steps`` (so that Adam's first steps at the peak cannot switch off the conv head's ReLUs,
decision D41), gradient-norm clip 10, MSE on curvature x 1000 (taken on the normalised labels of
``init_output_map``, reported in curvature x 1000). Each training sequence gets fresh photometric factors every epoch
(``train.photometric``). After each epoch the whole validation split is scored with the state
carried across consecutive chunks of each episode; the epoch with the lowest validation MSE is kept.

Files in the run folder (all written atomically):
  last.pt          every epoch and every train.checkpoint_every optimiser steps: weights + optimizer,
                   scheduler, RNG state, history and the position in the epoch (for --resume)
  checkpoint.pt    the best epoch so far (what evaluate / simulate / saliency load)
  history.parquet  one row per epoch: epoch, train_loss, val_loss, val_wmse, lr, seconds, ...
  metrics.json     written last; its presence marks the run finished
A resumed run restarts at the optimiser step after last.pt's; since the batches and their photometric
factors depend only on (seed, epoch, step) and all optimiser state is restored, it ends with the same
numbers as an uninterrupted run. A run killed before its first last.pt simply starts again.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from omegaconf import DictConfig, OmegaConf
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from synbench import console
from synbench.contract import contract_of_data
from synbench.errors import UserError
from synbench.io import atomic_path, load_checkpoint, provenance, write_json, write_parquet
from synbench.metrics.openloop import Accumulator, mse
from synbench.perception.compiled import compile_mode, decide
from synbench.policy import Policy, build_policy, wiring_lists
from synbench.seeding import kept_heap, resolve_device, seed_everything
from synbench.data.augment import photometric_batch
from synbench.training_data import SequenceData, load_datasets, to_float_frames

RUN_FILES = ("checkpoint.pt", "last.pt", "history.parquet", "metrics.json", "evaluate.parquet")
#: config entries that must match for --resume to continue a run (they change the numbers)
RECIPE_KEYS = ("model", "wiring", "size", "seed", "season", "source", "data", "precision", "memory_format")


# ----------------------------------------------------------------------------- scoring
@torch.no_grad()
def score_episodes(policy: Policy, data: SequenceData, eps: np.ndarray, seq_len: int, group: int,
                   alpha: float, weight_by: str, device: torch.device, frames_out: list | None = None) -> dict[str, dict]:
    """MSE / weighted MSE (scaled labels) over every frame of episodes ``eps``, each run from a zero
    state with the state carried across consecutive chunks of ``seq_len`` frames.
    Returns {"all": {...}, <season>: {...}} of {"mse", "wmse", "wmse_paper", "n_frames"}. ``frames_out``, when given,
    receives one dict of (n,) arrays per chunk: season, episode, frame, label, pred (scaled units)."""
    policy.eval()
    accs = {"all": Accumulator(alpha, weight_by)}
    eps = eps[np.argsort(-data.episodes.length[eps], kind="stable")]   # similar lengths side by side
    for g in data.episode_groups(eps, group):
        length = data.episodes.length[g]
        seasons = data.episodes.season[g]
        state = None
        for t0 in range(0, int(length.max()), seq_len):
            t = min(seq_len, int(length.max()) - t0)
            frames, labels = data.gather(g, np.full(len(g), t0), t)
            valid = torch.from_numpy((t0 + np.arange(t))[None, :] < length[:, None])
            pred, _, state = policy.forward_sequence(to_float_frames(frames, device), state, return_state=True)
            pred, y = pred.float().cpu(), torch.from_numpy(labels)
            accs["all"].add(pred, y, valid)
            if frames_out is not None:
                v = valid.numpy()
                frames_out.append({"season": np.repeat(seasons[:, None], t, 1)[v],
                                   "episode": np.repeat(g[:, None], t, 1)[v],
                                   "frame": np.broadcast_to(t0 + np.arange(t), v.shape)[v],
                                   "label": y.numpy()[v], "pred": pred.numpy()[v]})
            for s in np.unique(seasons):
                m = valid & torch.from_numpy(seasons == s)[:, None]
                accs.setdefault(str(s), Accumulator(alpha, weight_by)).add(pred, y, m)
    return {k: a.result() for k, a in accs.items()}


# ----------------------------------------------------------------------------- run folder
def prepare_run_dir(cfg: DictConfig, out: Path) -> str:
    """'fresh', 'resume' or 'finished'; refuses to touch a started or finished run unless told."""
    finished, started = (out / "metrics.json").exists(), (out / "last.pt").exists()
    if bool(cfg.overwrite):
        for f in RUN_FILES:
            (out / f).unlink(missing_ok=True)
        return "fresh"
    if bool(cfg.resume):
        if finished:
            return "finished"
        if not started:
            console.err.print(f"{out}: no checkpoint yet (killed before the first one was written): starting the run",
                              soft_wrap=True)
            return "fresh"
        return "resume"
    if finished:
        raise UserError(f"{out}: a finished run is there; pass overwrite=true to train it again")
    if started:
        raise UserError(f"{out}: an interrupted run is there; pass --resume to continue it or overwrite=true to restart")
    return "fresh"


def _recipe(cfg) -> dict:
    c = OmegaConf.to_container(cfg, resolve=True) if not isinstance(cfg, dict) else cfg
    train = {k: v for k, v in (c.get("train") or {}).items() if k != "progress"}
    return _plain({"train": train, **{k: c.get(k) for k in RECIPE_KEYS}})


def dataset_dirs(cfg: DictConfig) -> list[tuple[Path, bool]]:
    """(folder, is_augmented) of the datasets to train on: data.name, or <source>-<season> for the
    season(s) asked (all = summer + winter), each with its -aug sibling when train.use_augmented."""
    base = Path(cfg.paths.data)
    seasons = ["summer", "winter"] if str(cfg.season) == "all" else [str(cfg.season)]
    names = [str(cfg.data.name)] if cfg.data.get("name") else [f"{cfg.source}-{s}" for s in seasons]
    out = []
    for n in names:
        out.append((base / n, False))
        if bool(cfg.train.use_augmented) and (base / f"{n}-aug" / "frames.parquet").exists():
            out.append((base / f"{n}-aug", True))
    return out


OUTPUT_SCALINGS = ("range", "std", "none")


def init_output_map(policy: Policy, labels: np.ndarray, mode: str = "range", fill: float = 0.5,
                    quantiles=(0.005, 0.995), motor_start: float | None = None) -> dict:
    """Set the label normalisation and the output map y = w x_motor + b before training; returns them.

    ``range`` (default): the network predicts z = (label - c) / h, with c and h the centre and half
    width of the labels' [q_lo, q_hi] quantile range. The output map puts the motor neuron's state at
    init, ``motor_start`` (its mean over a training batch; the middle of its invariant interval
    [lo, hi] of synbench.neurons.bounds when None), at z = 0, and scales so that the nearer end of
    [lo, hi] is 1 / fill away: w = 1 / (fill d), d = min(x0 - lo, hi - x0), b = -w x0. So the first
    prediction is the labels' centre and the reachable output contains c +- h / fill, the labels'
    tails with margin, from the first step, for any cell and any curvature range. (A fully-connected
    LTC's motor state starts pinned near +0.25..+0.5 by its 83 synapses: centring on the interval's
    middle instead started it at the 80-100 % label quantile, which cost it epochs.) The distance d
    is floored at (hi - lo) / 16, so w is at most 8 times the centred map's 2 / (fill (hi - lo)).
    ``std``: no normalisation, w = std, b = mean of the labels (reachable: mean +- std x motor scale,
    which does not cover curvature tails). ``none``: ncps' w = 1, b = 0 on the raw scaled labels.
    """
    from synbench.neurons.bounds import motor_bound

    if mode not in OUTPUT_SCALINGS:
        raise UserError(f"config key train.output_scaling={mode!r} is not valid; valid: {', '.join(OUTPUT_SCALINGS)}")
    labels = np.asarray(labels, np.float64)
    c, h, w, b = 0.0, 1.0, 1.0, 0.0
    if mode == "std" and labels.size:
        w, b = float(np.std(labels)) or 1.0, float(np.mean(labels))
    elif mode == "range":
        if not 0.0 < float(fill) <= 1.0:
            raise UserError(f"config key train.output_fill={fill} must be in (0, 1]")
        q_lo, q_hi = (np.quantile(labels, [float(q) for q in quantiles]) if labels.size else (-1.0, 1.0))
        c, h = 0.5 * (q_lo + q_hi), max(0.5 * (q_hi - q_lo), 1e-6)
        lo, hi = motor_bound(policy.net)
        width = max(hi - lo, 1e-6)
        x0 = 0.5 * (lo + hi) if motor_start is None else min(max(float(motor_start), lo), hi)
        d = max(min(x0 - lo, hi - x0), width / 16.0)
        w = 1.0 / (float(fill) * d)
        b = -w * x0
    with torch.no_grad():
        policy.label_center.fill_(c)
        policy.label_spread.fill_(h)
        policy.net.output_w.fill_(w)
        policy.net.output_b.fill_(b)
    return {"label_center": c, "label_spread": h, "output_w": w, "output_b": b}


@torch.no_grad()
def _motor_start(policy: Policy, data: SequenceData, eps: np.ndarray, T: int, B: int, seed: int, device) -> float:
    """Mean state of the first motor neuron over the first training batch, at init (no RNG is drawn)."""
    w = data.train_windows(eps, T, seed, 0)[:B]
    frames, _ = data.gather(w[:, 0], w[:, 1], T)
    _, xs = policy.forward_sequence(to_float_frames(frames, device))
    return float(xs[..., 0].float().mean())


def _save(path: Path, obj: dict) -> None:
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


# ----------------------------------------------------------------------------- the loop
class _Run:
    """Mutable state of one training run: what last.pt stores and --resume restores."""

    def __init__(self):
        self.history: list[dict] = []
        self.best, self.best_epoch = math.inf, 0
        self.epoch, self.step_in_epoch = 0, 0        # resume point: epoch (0-based), optimiser steps done in it
        self.epoch_losses: list[float] = []          # training losses of the epoch in progress (scaled units)
        self.epoch_seconds = 0.0                     # seconds spent in the epoch in progress before a resume


def _restore(out: Path, cfg, policy, opt, sched, run: _Run, device) -> None:
    last = load_checkpoint(out / "last.pt")
    if _recipe(last["config"]) != _recipe(cfg):
        raise UserError(f"{out / 'last.pt'}: was trained with another config (model/wiring/size/seed/train/"
                        "data); resume with the same overrides or pass overwrite=true")
    policy.load_state_dict({k: v.to(device) for k, v in last["model"].items()})
    opt.load_state_dict(last["optimizer"])
    sched.load_state_dict(last["scheduler"])
    torch.set_rng_state(last["rng"]["torch"])
    run.history, run.best, run.best_epoch = list(last["history"]), float(last["best_val_loss"]), int(last["best_epoch"])
    run.epoch, run.step_in_epoch = int(last["resume_epoch"]), int(last["resume_step"])
    run.epoch_losses, run.epoch_seconds = list(last["epoch_losses"]), float(last["epoch_seconds"])
    console.err.print(f"resuming {out} at epoch {run.epoch + 1} step {run.step_in_epoch} "
                      f"(best so far: epoch {run.best_epoch}, val {run.best:.5f})", soft_wrap=True)


def _save_last(out: Path, base: dict, policy, opt, sched, run: _Run) -> None:
    _save(out / "last.pt", {**base, "model": _cpu_state(policy), "epoch": len(run.history), "optimizer": opt.state_dict(),
                            "scheduler": sched.state_dict(), "rng": {"torch": torch.get_rng_state()},
                            "history": run.history, "best_val_loss": run.best, "best_epoch": run.best_epoch,
                            "resume_epoch": run.epoch, "resume_step": run.step_in_epoch,
                            "epoch_losses": run.epoch_losses, "epoch_seconds": run.epoch_seconds})


def _frames(frames: np.ndarray, pcfg, seed: int, epoch: int, batch: int, device) -> torch.Tensor:
    """uint8 (B, T, H, W, 3) -> float (B, T, 3, H, W) in [0, 1], with fresh photometric factors per
    sequence when ``pcfg`` (synbench.data.augment's TF semantics); the draws depend only on (seed,
    epoch, batch), so a resume replays them."""
    if pcfg is None:
        return to_float_frames(frames, device)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(epoch), int(batch), 0xA06]))
    x = torch.from_numpy(photometric_batch(frames, rng, pcfg))
    return x.to(device, non_blocking=True).permute(0, 1, 4, 2, 3)


def peak_lr(cfg) -> float:
    """The run's peak learning rate: the cell's own ``model.lr`` where its config sets one, else ``train.lr``."""
    own = cfg.model.get("lr") if cfg.get("model") is not None else None
    return float(own if own is not None else cfg.train.lr)


def lr_factor(step: int, total: int, warmup: int = 0) -> float:
    """The learning rate of optimiser step ``step`` (0-based) of ``total``, as a share of the peak: a linear rise
    over the first ``warmup`` steps ((step + 1) / warmup) times the cosine from 1 to 0 over all ``total`` steps.
    Closed-form (not the recursive CosineAnnealingLR), so lr(step) is exact after a resume."""
    rise = min(1.0, (step + 1) / warmup) if warmup > 0 else 1.0
    return rise * 0.5 * (1.0 + math.cos(math.pi * min(step, total) / total))


def train(cfg: DictConfig, out: Path) -> dict:
    """Train the policy of ``cfg`` into ``out``; returns the figures of metrics.json. The process's heap is kept
    meanwhile where cfg.perf.keep_heap says so (synbench.seeding.keep_heap: no page faults for each step's
    activations; the same numbers)."""
    with kept_heap(bool(cfg.perf.keep_heap)):
        return _train(cfg, Path(out))


def _train(cfg: DictConfig, out: Path) -> dict:
    out = Path(out)
    mode = prepare_run_dir(cfg, out)
    if mode == "finished":
        console.err.print(f"[green]{out}[/] is finished already; nothing to resume")
        return json.loads((out / "metrics.json").read_text())
    tc = cfg.train
    T, B = int(tc.seq_len), int(tc.batch_size)
    device = resolve_device(str(cfg.device))
    dirs = dataset_dirs(cfg)
    data = load_datasets([d for d, _ in dirs], float(tc.label_scale), [a for _, a in dirs])
    train_eps, val_eps = data.select("train"), data.select("val")
    where = ", ".join(str(d) for d, _ in dirs)
    if len(val_eps) == 0:
        raise UserError(f"{where}: no episode has split 'val' in episodes.parquet (needed to pick the best epoch)")
    counts = [len(data.train_windows(train_eps, T, int(cfg.seed), e)) for e in range(int(tc.epochs))]
    if not train_eps.size or min(counts) == 0:
        raise UserError(f"{where}: no 'train' episode has train.seq_len={T} frames")
    cap = int(tc.max_steps_per_epoch) if tc.get("max_steps_per_epoch") else None
    steps = [min(math.ceil(n / B), cap or math.inf) for n in counts]
    total = sum(steps)

    seed_everything(int(cfg.seed))
    policy = build_policy(cfg, data.input_size, device)
    scaling = init_output_map(policy, data.labels_of(train_eps), str(tc.output_scaling), float(tc.output_fill),
                              tuple(tc.label_quantiles), _motor_start(policy, data, train_eps, T, B, int(cfg.seed), device))
    params = [p for p in policy.parameters() if p.requires_grad]
    lr = peak_lr(cfg)
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=float(tc.weight_decay))
    warmup = int(tc.warmup_steps)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(s, total, warmup))
    run = _Run()
    if mode == "resume":
        _restore(out, cfg, policy, opt, sched, run, device)
    base = _checkpoint_base(cfg, policy, data, train_eps, val_eps, scaling)
    alpha, weight_by = float(tc.wmse_alpha), str(tc.wmse_weight_by)
    # the compiled head (forward + backward; the cell stays eager), where the run repays the compile
    compile_yes, compile_why = decide(cfg, (total - sum(steps[:run.epoch]) - run.step_in_epoch) * B * T)
    if compile_yes:
        policy.compile_head("training", strict=compile_mode(cfg) == "true", cfg=cfg)
    console.err.print(f"training {out.name}: {policy.describe()} [{compile_why}]")
    console.err.print(f"data: {where}; {len(train_eps)} train episodes ({base['n_train_frames']} frames), "
                      f"{len(val_eps)} val ({base['n_val_frames']} frames); {total} steps of {B}x{T}")
    t_run = time.perf_counter()
    columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("loss {task.fields[loss]:.4f}"), TextColumn("{task.fields[fps]:.0f} frames/s"),
               TextColumn("ETA"), TimeRemainingColumn()]
    with Progress(*columns, console=console.err, disable=not bool(tc.progress)) as bar:
        task = bar.add_task("", total=total, completed=sum(steps[:run.epoch]) + run.step_in_epoch,
                            loss=float("nan"), fps=0.0)
        for epoch in range(run.epoch, int(tc.epochs)):
            run.epoch = epoch
            t0 = time.perf_counter() - run.epoch_seconds
            lr0 = lr * sched.lr_lambdas[0](sum(steps[:epoch]))
            windows = data.train_windows(train_eps, T, int(cfg.seed), epoch)[: steps[epoch] * B]
            _train_epoch(cfg, out, base, policy, opt, sched, params, run, data, windows, steps[epoch], t0, device,
                         bar, task)
            _end_epoch(cfg, out, base, policy, opt, sched, run, data, val_eps, steps[epoch], lr0,
                       time.perf_counter() - t0, alpha, weight_by, device, bar)
    h = run.history[-1]
    summary = {"run": out.name, "run_dir": str(out), "epochs": len(run.history), "best_epoch": run.best_epoch,
               "best_val_loss": run.best, "best_val_wmse": run.history[run.best_epoch - 1]["val_wmse"],
               "final_train_loss": h["train_loss"], "final_val_loss": h["val_loss"],
               "seconds_this_session": time.perf_counter() - t_run,
               "train_frames_per_s_median": float(np.median([r["train_frames_per_s"] for r in run.history])),
               "counts": base["counts"], "n_train_frames": base["n_train_frames"], "n_val_frames": base["n_val_frames"],
               "input_size": base["input_size"], "head_path": policy.perf.describe(), "output_scaling": scaling,
               "compile": compile_why, "compiled": bool(policy.compiled is not None and policy.compiled.active),
               "compile_s": policy.compiled.compile_s if policy.compiled is not None else None,
               "epoch_seconds_median": float(np.median([r["seconds"] for r in run.history]))}
    write_json(summary, out / "metrics.json")
    return summary


def _checkpoint_base(cfg, policy: Policy, data: SequenceData, train_eps, val_eps, scaling: dict) -> dict:
    """What every checkpoint of the run stores besides its weights: sizes, counts, wiring, output
    scaling, versions, world contract and the resolved config."""
    # plain JSON types only, so checkpoints load with torch.load(weights_only=True)
    # (the config keeps its own key types: wiring presets are keyed by int size)
    base = _plain({"input_size": list(data.input_size),
                   "counts": dict(policy.net.counts()), "wiring": wiring_lists(policy.net),
                   "layers": {k: [int(i) for i in v] for k, v in policy.net.layers.items()},
                   "label_scale": policy.label_scale, "output_scaling": scaling, "versions": provenance(),
                   "n_train_frames": data.n_frames(train_eps), "n_val_frames": data.n_frames(val_eps)})
    base["world"] = contract_of_data(data.parts[0].path)   # dt, camera, image size, crop/resize (synbench.contract)
    base["config"] = OmegaConf.to_container(cfg, resolve=True)
    return base


def _train_epoch(cfg, out, base, policy, opt, sched, params, run: _Run, data, windows: np.ndarray, n_steps: int,
                 t0: float, device, bar, task) -> None:
    """Optimiser steps run.step_in_epoch .. n_steps - 1 of epoch run.epoch, batch b on windows[b B:(b + 1) B]
    ((episode, start) rows); last.pt every train.checkpoint_every steps before the epoch's last."""
    tc = cfg.train
    T, B = int(tc.seq_len), int(tc.batch_size)
    every = int(tc.get("checkpoint_every") or 0)
    spread2 = float(policy.label_spread) ** 2          # the loss is taken on normalised labels
    photometric = tc.photometric if bool(tc.photometric.enabled) else None
    policy.train()
    b0, t_session = run.step_in_epoch, time.perf_counter()
    for b in range(run.step_in_epoch, n_steps):
        w = windows[b * B:(b + 1) * B]
        frames, labels = data.gather(w[:, 0], w[:, 1], T)
        x = _frames(frames, photometric, int(cfg.seed), run.epoch, b, device)
        loss = _train_step(policy, opt, sched, params, x, torch.from_numpy(labels).to(device), spread2,
                           float(tc.grad_clip), run.epoch, b, out)
        run.epoch_losses.append(loss)
        run.step_in_epoch = b + 1
        bar.update(task, advance=1, loss=run.epoch_losses[-1],
                   fps=(b + 1 - b0) * B * T / max(time.perf_counter() - t_session, 1e-9),
                   description=f"epoch {run.epoch + 1}/{tc.epochs} batch {b + 1}/{n_steps}")
        if every and run.step_in_epoch % every == 0 and run.step_in_epoch < n_steps:
            run.epoch_seconds = time.perf_counter() - t0
            _save_last(out, base, policy, opt, sched, run)


def _train_step(policy, opt, sched, params, x: torch.Tensor, labels: torch.Tensor, spread2: float, grad_clip: float,
                epoch: int, batch: int, out: Path, timer: dict | None = None) -> float:
    """One optimiser step on frames x float (B, T, 3, H, W) and scaled labels (B, T): MSE on the
    normalised labels, gradient-norm clip, AdamW, lr schedule, cell constraints. Returns the loss
    in scaled units (curvature x label_scale)^2. ``timer`` (dict part -> seconds, added to; bench train):
    the forward's parts (policy.timer: head, cell), ``loss``, ``backward`` and ``optimiser``."""
    policy.timer = timer
    stamp = _Stamp(timer)
    pred, _ = policy.forward_sequence(x)
    policy.timer = None
    stamp.reset()
    loss = mse(pred.float(), labels) / spread2
    _check_finite(loss, "training loss", epoch, batch, out)
    stamp("loss")
    opt.zero_grad(set_to_none=True)
    loss.backward()
    stamp("backward")
    gnorm = torch.nn.utils.clip_grad_norm_(params, grad_clip)
    _check_finite(gnorm, "gradient norm", epoch, batch, out)
    opt.step()
    sched.step()
    policy.net.apply_constraints()
    stamp("optimiser")
    return float(loss.detach()) * spread2


class _Stamp:
    """stamp(part) adds the seconds since the last stamp (or reset) to timer[part]; a no-op without a timer."""

    def __init__(self, timer: dict | None):
        self.timer, self.t = timer, time.perf_counter()

    def reset(self) -> None:
        self.t = time.perf_counter()

    def __call__(self, part: str) -> None:
        if self.timer is not None:
            now = time.perf_counter()
            self.timer[part] = self.timer.get(part, 0.0) + (now - self.t)
            self.t = now


def _end_epoch(cfg, out, base, policy, opt, sched, run: _Run, data, val_eps, n_steps: int, lr0: float,
               seconds: float, alpha: float, weight_by: str, device, bar) -> None:
    """Score the validation split, keep the best epoch, write last.pt and history.parquet."""
    tc = cfg.train
    T = int(tc.seq_len)
    epoch = run.epoch
    val = score_episodes(policy, data, val_eps, T, int(tc.val_batch), alpha, weight_by, device)["all"]
    _check_finite(torch.tensor(val["mse"]), "validation loss", epoch, n_steps - 1, out)
    row = {"epoch": epoch + 1, "train_loss": float(np.mean(run.epoch_losses)), "val_loss": val["mse"],
           "val_wmse": val["wmse"], "lr": lr0, "seconds": seconds, "steps": n_steps,
           "train_frames_per_s": n_steps * int(tc.batch_size) * T / seconds}
    run.history.append(row)
    improved = val["mse"] < run.best
    if improved:
        run.best, run.best_epoch = val["mse"], epoch + 1
        _save(out / "checkpoint.pt", {**base, "model": _cpu_state(policy), "epoch": epoch + 1,
                                      "val_loss": val["mse"], "val_wmse": val["wmse"]})
    run.epoch, run.step_in_epoch, run.epoch_losses, run.epoch_seconds = epoch + 1, 0, [], 0.0
    _save_last(out, base, policy, opt, sched, run)
    write_parquet(pd.DataFrame(run.history), out / "history.parquet", {"kind": "history", **provenance()})
    bar.console.print(f"epoch {epoch + 1}/{tc.epochs}: train {row['train_loss']:.5f}  val {val['mse']:.5f}  "
                      f"wmse {val['wmse']:.5f}  lr {lr0:.2e}  {seconds:.1f} s" + ("  [green]best[/]" if improved else ""))


def _plain(obj):
    """JSON round trip: numpy scalars and version objects become plain ints, floats and strings."""
    return json.loads(json.dumps(obj, default=lambda o: o.item() if hasattr(o, "item") else str(o)))


def _cpu_state(policy: torch.nn.Module) -> dict:
    return {k: v.detach().to("cpu", copy=True).contiguous() for k, v in policy.state_dict().items()}


def _check_finite(value: torch.Tensor, what: str, epoch: int, batch: int, out: Path) -> None:
    """Stop with the epoch and batch named (1-based), keeping the last good checkpoint."""
    if bool(torch.isfinite(value).all()):
        return
    kept = f"{out / 'last.pt'} (epoch {epoch}) kept" if epoch > 0 else "no checkpoint written yet"
    raise UserError(f"non-finite {what} ({float(value.detach())}) at epoch {epoch + 1} batch {batch + 1}; stopped, {kept}; "
                    "lower train.lr (or the cell's model.lr) or check the labels")
