"""evaluate stage: a checkpoint -> runs/<run>/evaluate.parquet, open-loop MSE / weighted MSE per season
(``wmse`` = sum w se / sum w; ``wmse_paper`` = the paper's formula, wmse / n_frames: see synbench.metrics.openloop),
and runs/<run>/predictions.parquet, every scored frame's true and predicted label (the report's
predicted-against-true figure; ``slope`` in evaluate.parquet is the least-squares slope of the two).

Scores every frame of the held-out episodes (train.eval_split; auto = the test roads when the data
has them, else the validation roads) of the datasets that train would use for ``season`` (augmented
data excluded), each episode from a zero state with the state carried through the whole episode.
Labels are curvature x label_scale (1/km), as the paper's Table II reports them.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from omegaconf import DictConfig

from synbench import console
from synbench.errors import UserError
from synbench.io import provenance, refuse_overwrite, write_parquet
from synbench.metrics.openloop import prediction_slope
from synbench.paths import checkpoint_path
from synbench.policy import load_policy
from synbench.seeding import resolve_device
from synbench.training import dataset_dirs, score_episodes
from synbench.training_data import load_datasets


def run(cfg: DictConfig) -> dict:
    ckpt = checkpoint_path(cfg)
    out = ckpt.parent / "evaluate.parquet"
    refuse_overwrite(out, bool(cfg.overwrite))
    device = resolve_device(str(cfg.device))
    policy = load_policy(ckpt, device=device)
    dirs = [d for d, aug in dataset_dirs(cfg) if not aug]
    data = load_datasets(dirs, policy.label_scale)
    if tuple(data.input_size) != tuple(policy.input_size):
        raise UserError(f"{dirs[0]}: frames are {data.input_size[0]}x{data.input_size[1]} but {ckpt} was trained "
                        f"on {policy.input_size[0]}x{policy.input_size[1]}")
    split = str(cfg.train.eval_split)
    if split == "auto":
        split = "test" if len(data.select("test")) else "val"
    eps = data.select(split)
    if len(eps) == 0:
        raise UserError(f"{dirs[0]}: no episode has split {split!r} (train.eval_split)")
    tc = cfg.train
    from synbench.perception.compiled import compile_mode, decide
    compile_yes, compile_why = decide(cfg, data.n_frames(eps))
    if compile_yes:   # frozen inference graph of the head (docs/decisions.md D30)
        policy.compile_head("inference", strict=compile_mode(cfg) == "true", cfg=cfg)
    chunks: list[dict] = []
    scores = score_episodes(policy, data, eps, int(tc.seq_len), int(tc.val_batch), float(tc.wmse_alpha),
                            str(tc.wmse_weight_by), device, frames_out=chunks)
    frames = pd.DataFrame({k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]})
    frames["season"] = frames["season"].astype(str)
    rows = [{"season": s, **v, "split": split, "episodes": int(np.sum(data.episodes.season[eps] == s)),
             "slope": prediction_slope(frames.loc[frames["season"] == s, "label"], frames.loc[frames["season"] == s, "pred"])}
            for s, v in scores.items() if s != "all"]
    df = pd.DataFrame(rows, columns=["season", "mse", "wmse", "wmse_paper", "n_frames", "split", "episodes", "slope"])
    write_parquet(frames, ckpt.parent / "predictions.parquet", {"kind": "predictions", "checkpoint": str(ckpt),
                                                                 "units": "curvature x label_scale", **provenance()})
    write_parquet(df, out, {"kind": "evaluate", "checkpoint": str(ckpt), "wmse_alpha": float(tc.wmse_alpha),
                            "wmse_weight_by": str(tc.wmse_weight_by), **provenance()})
    for r in rows:
        console.out.print(f"{ckpt.parent.name} {r['season']}: MSE {r['mse']:.5f}  wMSE {r['wmse']:.5f}  "
                          f"slope {r['slope']:.3f}  "
                          f"({r['n_frames']} frames, {r['episodes']} {split} episodes)")
    return {"evaluate": str(out), "split": split, "checkpoint": str(ckpt), "compile": compile_why,
            "compile_s": policy.compiled.compile_s if policy.compiled is not None else None,
            "seasons": {r["season"]: {k: r[k] for k in ("mse", "wmse", "wmse_paper", "n_frames")} for r in rows},
            "all": scores["all"]}
