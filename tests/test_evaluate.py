"""evaluate: per-season MSE / wMSE of the best checkpoint on the held-out split, checked against a
direct forward of each whole episode; refusals and size mismatches are one-line UserErrors."""
import numpy as np
import pandas as pd
import pytest
import torch

from synbench.config import compose
from synbench.errors import UserError
from synbench.policy import load_policy
from synbench.stages import evaluate, train
from synbench.training_data import load_datasets, to_float_frames
from tests.test_train_support import make_dataset, tiny_overrides


def test_evaluate_per_season_on_the_test_split(root):
    make_dataset(root, name="sim-summer")
    make_dataset(root, name="sim-winter", season="winter", seed=3, length=33)
    cfg = compose(tiny_overrides(root, "season=all", "train.epochs=1"))
    train.run(cfg)
    s = evaluate.run(cfg)
    df = pd.read_parquet(root / "runs" / "ctrnn-ncp19-s0" / "evaluate.parquet")
    assert list(df.season) == ["summer", "winter"] and (df.split == "test").all() and s["split"] == "test"
    policy = load_policy(root / "runs" / "ctrnn-ncp19-s0" / "checkpoint.pt")
    for season, length in (("summer", 40), ("winter", 33)):
        data = load_datasets([root / "data" / f"sim-{season}"], 1000.0)
        (e,) = data.select("test")
        frames, labels = data.gather(np.array([e]), np.array([0]), length)
        with torch.no_grad():
            pred = policy.forward_sequence(to_float_frames(frames, torch.device("cpu")))[0][0].double().numpy()
        y = labels[0].astype(np.float64)
        w = np.exp(0.1 * np.abs(y))
        row = df[df.season == season].iloc[0]
        assert row.n_frames == length
        assert row.mse == pytest.approx(np.mean((pred - y) ** 2), rel=1e-5)
        assert row.wmse == pytest.approx(np.sum(w * (pred - y) ** 2) / np.sum(w), rel=1e-5)
        assert row.wmse_paper == pytest.approx(np.sum(w * (pred - y) ** 2) / (length * np.sum(w)), rel=1e-5)
    with pytest.raises(UserError, match="evaluate.parquet exists"):
        evaluate.run(cfg)


def test_evaluate_errors(root):
    with pytest.raises(UserError, match="no such checkpoint"):
        evaluate.run(compose(tiny_overrides(root)))
    make_dataset(root, splits=("train", "val"))
    cfg = compose(tiny_overrides(root, "train.epochs=1"))
    train.run(cfg)
    with pytest.raises(UserError, match="no episode has split 'test'"):
        evaluate.run(compose(tiny_overrides(root, "train.eval_split=test")))
    make_dataset(root, name="other", size=(20, 32), splits=("val",))
    with pytest.raises(UserError, match="frames are 20x32 but .* trained on 24x32"):
        evaluate.run(compose(tiny_overrides(root, "data.name=other", "overwrite=true")))
