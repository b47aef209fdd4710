"""Training: sampler, state-carrying validation, the recipe's schedule, best epoch, refusals, NaN stop."""
import math

import numpy as np
import pandas as pd
import pytest
import torch

from synbench.config import compose
from synbench.errors import UserError
from synbench.io import read_frames
from synbench.policy import build_policy, load_policy
from synbench.training import dataset_dirs, score_episodes, train
from synbench.training_data import load_datasets, to_float_frames
from synbench.io import write_parquet
from tests.test_train_support import SPLITS, make_dataset, tiny_overrides


def _data(root, **kw):
    d = make_dataset(root, **kw)
    return d, load_datasets([d], 1000.0)


def test_windows_cover_every_frame_both_ends_alike_and_are_seeded(root):
    _, data = _data(root, episodes=4, length=37)
    eps = data.select("train")
    ends = np.zeros(2)
    for epoch in range(20):
        w = data.train_windows(eps, 8, seed=0, epoch=epoch)
        assert set(w[:, 0]) <= set(eps)
        for e in eps:
            firsts = np.sort(w[w[:, 0] == e, 1])
            assert firsts[0] >= 0 and firsts[-1] + 8 <= 37                  # whole windows
            used = np.zeros(37, int)
            for f in firsts:
                used[f:f + 8] += 1
            assert used.min() >= 1 and used.max() <= 2                     # every frame, at most twice
            ends += used[[0, -1]]
    assert ends[0] == ends[1] == 20 * len(eps)                              # first and last frame once per epoch
    w0 = data.train_windows(eps, 8, seed=0, epoch=0)
    assert np.array_equal(w0, data.train_windows(eps, 8, seed=0, epoch=0))
    assert not np.array_equal(w0, data.train_windows(eps, 8, seed=0, epoch=1))


def test_gather_returns_the_stored_frames_and_scaled_labels(root):
    d, data = _data(root, episodes=3, length=20)
    images, df, _ = read_frames(d / "frames.parquet")
    frames, labels = data.gather(np.array([2, 0]), np.array([5, 17]), 6)
    for i, (ep, first) in enumerate([(2, 5), (0, 17)]):
        rows = [np.flatnonzero((df.episode == ep) & (df.frame == min(first + k, 19)))[0] for k in range(6)]
        assert np.array_equal(frames[i], images[rows])            # past the end: the last frame repeats
        np.testing.assert_allclose(labels[i], df.curvature.to_numpy()[rows] * 1000, rtol=1e-6)


def test_bad_data_is_a_one_line_error(root):
    d = make_dataset(root, episodes=2, length=10)
    images, df, meta = read_frames(d / "frames.parquet")
    from synbench.io import write_frames
    cols = {c: df[c].to_numpy() for c in df.columns}
    cols["frame"] = cols["frame"].copy()
    cols["frame"][13] = 7                       # episode 1 (rows 10..19): frame 3 missing, 7 twice
    write_frames(d / "frames.parquet", np.array(images), cols, meta)
    with pytest.raises(UserError, match=r"frames.parquet: row 14: episode 1 frame 4 breaks the sequence 0..n-1 \(expected frame 3\)"):
        load_datasets([d], 1000.0)
    cols["frame"][13] = 3
    cols["curvature"] = cols["curvature"].copy()
    cols["curvature"][4] = np.nan
    write_frames(d / "frames.parquet", np.array(images), cols, meta)
    with pytest.raises(UserError, match=r"row 4: column 'curvature' is nan"):
        load_datasets([d], 1000.0)


def test_validation_carries_state_across_chunks(root):
    """Chunked scoring with carried state == one forward over each whole episode (unequal lengths)."""
    make_dataset(root, name="a", episodes=2, length=29, splits=("val",))
    make_dataset(root, name="b", episodes=1, length=13, splits=("val",), seed=1, season="winter")
    data = load_datasets([root / "data" / "a", root / "data" / "b"], 1000.0)
    cfg = compose(tiny_overrides(root))
    policy = build_policy(cfg, data.input_size).double()
    eps = data.select("val")
    got = score_episodes(policy, data, eps, 8, 2, 0.1, "target", torch.device("cpu"))
    se, w, wse, n = {}, {}, {}, {}
    with torch.no_grad():
        for e in eps:
            L = int(data.episodes.length[e])
            frames, labels = data.gather(np.array([e]), np.array([0]), L)
            pred = policy.forward_sequence(to_float_frames(frames, torch.device("cpu")).double())[0][0].numpy()
            s = str(data.episodes.season[e])
            for k in ("all", s):
                err = (pred - labels[0]) ** 2
                wt = np.exp(0.1 * np.abs(labels[0]))
                se[k], wse[k] = se.get(k, 0) + err.sum(), wse.get(k, 0) + (wt * err).sum()
                w[k], n[k] = w.get(k, 0) + wt.sum(), n.get(k, 0) + L
    assert set(got) == {"all", "summer", "winter"}
    for k in got:
        assert got[k]["n_frames"] == n[k]
        assert got[k]["mse"] == pytest.approx(se[k] / n[k], rel=1e-6)
        assert got[k]["wmse"] == pytest.approx(wse[k] / w[k], rel=1e-6)


def test_recipe_schedule_best_epoch_and_checkpoint(root):
    make_dataset(root)
    cfg = compose(tiny_overrides(root, "train.epochs=4", "train.warmup_steps=5"))
    out = root / "runs" / "x"
    s = train(cfg, out)
    h = pd.read_parquet(out / "history.parquet")
    assert list(h.epoch) == [1, 2, 3, 4] and (h.steps == 3).all()
    total = 12
    lr = float(cfg.train.lr)
    # an epoch's first step is step 3e: a linear rise (s + 1) / 5 over the first 5 steps, times the cosine to 0
    expect = [lr * min(1, (3 * e + 1) / 5) * 0.5 * (1 + math.cos(math.pi * 3 * e / total)) for e in range(4)]
    np.testing.assert_allclose(h.lr, expect, rtol=1e-12)
    assert expect[0] == pytest.approx(lr / 5) and expect[2] < expect[1]     # the rise, then the decay
    best = int(h.val_loss.idxmin()) + 1
    assert s["best_epoch"] == best and s["best_val_loss"] == pytest.approx(h.val_loss.min(), rel=1e-12)
    ck = torch.load(out / "checkpoint.pt", weights_only=True)
    assert {"model", "config", "input_size", "counts", "wiring", "versions", "epoch", "val_loss"} <= set(ck)
    assert ck["epoch"] == best and ck["counts"]["synapses"] == 444 and ck["config"]["model"]["name"] == "ctrnn"
    last = torch.load(out / "last.pt", weights_only=True)
    assert last["epoch"] == 4 and {"optimizer", "scheduler", "rng", "history"} <= set(last)
    # the best checkpoint, reloaded, scores exactly its recorded validation loss
    policy = load_policy(out / "checkpoint.pt")
    data = load_datasets([d for d, _ in dataset_dirs(cfg)], 1000.0)
    v = score_episodes(policy, data, data.select("val"), 8, 8, 0.1, "target", torch.device("cpu"))["all"]
    assert v["mse"] == pytest.approx(ck["val_loss"], rel=1e-6)


def test_a_cell_with_its_own_learning_rate_trains_at_it(root):
    """model.lr (conf/model/lrc.yaml) replaces train.lr as the peak of the cosine schedule; the other cells keep
    train.lr."""
    from synbench.training import peak_lr
    make_dataset(root)
    cfg = compose(tiny_overrides(root, "model=lrc", "train.epochs=2", "train.lr=3e-3"))
    assert float(cfg.model.lr) == 1e-3 and peak_lr(cfg) == 1e-3
    assert peak_lr(compose(tiny_overrides(root, "train.lr=3e-3"))) == 3e-3            # ctrnn: no lr of its own
    out = root / "runs" / "lrc"
    train(cfg, out)
    h = pd.read_parquet(out / "history.parquet")
    np.testing.assert_allclose(h.lr, [1e-3, 1e-3 * 0.5 * (1 + math.cos(math.pi * 3 / 6))], rtol=1e-12)


def test_refuses_finished_and_interrupted_runs(root):
    make_dataset(root)
    cfg = compose(tiny_overrides(root, "train.epochs=1"))
    out = root / "runs" / "x"
    train(cfg, out)
    with pytest.raises(UserError, match="finished run.*overwrite=true"):
        train(cfg, out)
    (out / "metrics.json").unlink()
    with pytest.raises(UserError, match="interrupted run.*--resume"):
        train(cfg, out)
    s = train(compose(tiny_overrides(root, "train.epochs=1", "overwrite=true")), out)
    assert (out / "metrics.json").exists()
    assert train(compose(tiny_overrides(root, "train.epochs=1", "resume=true")), out) == s   # finished: no-op
    with pytest.raises(UserError, match="another config"):
        (out / "metrics.json").unlink()
        train(compose(tiny_overrides(root, "train.epochs=1", "resume=true", "train.lr=0.01")), out)


def test_nan_loss_stops_with_epoch_and_batch_and_keeps_the_last_checkpoint(root, monkeypatch):
    import synbench.training as tr
    make_dataset(root)
    calls = {"n": 0}
    real = tr.mse

    def poisoned(pred, target, mask=None):
        calls["n"] += 1
        loss = real(pred, target, mask)
        return loss * float("nan") if calls["n"] == 5 else loss   # epoch 2 (3 steps each), batch 2
    monkeypatch.setattr(tr, "mse", poisoned)
    out = root / "runs" / "x"
    with pytest.raises(UserError, match=r"non-finite training loss \(nan\) at epoch 2 batch 2.*epoch 1\) kept"):
        train(compose(tiny_overrides(root)), out)
    assert torch.load(out / "last.pt", weights_only=True)["epoch"] == 1
    assert (out / "checkpoint.pt").exists() and not (out / "metrics.json").exists()


def test_season_all_reads_both_seasons_and_augmented_training_data(root):
    make_dataset(root, name="sim-summer")
    make_dataset(root, name="sim-winter", season="winter", seed=1)
    aug = make_dataset(root, name="sim-winter-aug", season="winter", seed=2, episodes=6, splits=SPLITS + ("train",))
    eps = pd.read_parquet(aug / "episodes.parquet")
    eps["kind"] = ["recorded", "photometric", "gpl", "photometric", "photometric", "gpl"]   # as augment writes
    write_parquet(eps, aug / "episodes.parquet", {"kind": "episodes"})
    cfg = compose(tiny_overrides(root, "season=all"))
    dirs = dataset_dirs(cfg)
    assert [(d.name, a) for d, a in dirs] == [("sim-summer", False), ("sim-winter", False), ("sim-winter-aug", True)]
    data = load_datasets([d for d, _ in dirs], 1000.0, [a for _, a in dirs])
    part = data.episodes.part
    assert set(part[data.select("val")]) == {0, 1}                 # validation never on augmented data
    # aug episodes: 0 recorded (already in sim-winter), 3 val- and 4 test-derived: excluded
    assert list(data.episodes.split[part == 2]) == ["excluded", "train", "train", "excluded", "excluded", "train"]
    s = train(cfg, root / "runs" / "all")
    assert s["n_train_frames"] == (3 + 3 + 3) * 40 and s["n_val_frames"] == 2 * 40


def test_missing_data_names_the_file(root):
    with pytest.raises(UserError, match=r"sim-summer/frames.parquet: no such file"):
        train(compose(tiny_overrides(root)), root / "runs" / "x")
