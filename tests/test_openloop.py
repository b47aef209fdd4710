"""Open-loop metrics against their definitions (docs/science.md §5), computed independently with plain Python."""
import math

import numpy as np
import pytest
import torch

from synbench.metrics.openloop import Accumulator, mse, mse_np, weights, wmse_np


def _ref(pred, target, alpha=0.1, by="target"):
    se = [(p - t) ** 2 for p, t in zip(pred, target)]
    w = [math.exp(alpha * abs(t if by == "target" else p)) for p, t in zip(pred, target)]
    return sum(se) / len(se), sum(a * b for a, b in zip(w, se)) / sum(w)


@pytest.mark.parametrize("by", ["target", "prediction"])
def test_mse_and_wmse_match_the_definition(by):
    pred, target = [1.0, -2.0, 0.5, 10.0], [0.0, -1.0, 3.0, 12.0]
    ref_mse, ref_wmse = _ref(pred, target, by=by)
    acc = Accumulator(0.1, by)
    acc.add(torch.tensor(pred), torch.tensor(target))
    r = acc.result()
    assert r["n_frames"] == 4
    assert r["mse"] == pytest.approx(ref_mse, rel=1e-12)
    assert r["wmse"] == pytest.approx(ref_wmse, rel=1e-12)
    assert wmse_np(pred, target, 0.1, by) == pytest.approx(ref_wmse, rel=1e-12)
    assert mse_np(pred, target) == pytest.approx(ref_mse, rel=1e-12)


def test_wmse_paper_is_the_papers_formula_on_a_hand_example():
    """MSE_W = 1 / (|V| W) sum_i exp(alpha |yhat_i|) (y_i - yhat_i)^2, W = sum_i exp(alpha |yhat_i|)
    (the paper's commented formula, a = 1): |V| = 2, yhat = (1, -2), y = (0, 0), alpha = 0.1."""
    acc = Accumulator(0.1, "prediction")
    acc.add(torch.tensor([1.0, -2.0]), torch.tensor([0.0, 0.0]))
    w1, w2 = math.exp(0.1), math.exp(0.2)
    r = acc.result()
    assert r["wmse_paper"] == pytest.approx((w1 * 1 + w2 * 4) / (2 * (w1 + w2)), rel=1e-12)
    assert r["wmse"] == pytest.approx((w1 * 1 + w2 * 4) / (w1 + w2), rel=1e-12)
    assert math.isnan(Accumulator().result()["wmse_paper"])


def test_mask_and_streaming_equal_one_shot_on_the_kept_frames():
    rng = np.random.default_rng(0)
    p, t = rng.normal(size=(3, 7)) * 5, rng.normal(size=(3, 7)) * 5
    m = rng.random((3, 7)) > 0.4
    acc = Accumulator()
    acc.add(torch.tensor(p[:2]), torch.tensor(t[:2]), torch.tensor(m[:2]))
    acc.add(torch.tensor(p[2:]), torch.tensor(t[2:]), torch.tensor(m[2:]))
    ref_mse, ref_wmse = _ref(p[m].tolist(), t[m].tolist())
    assert acc.result()["mse"] == pytest.approx(ref_mse, rel=1e-12)
    assert acc.result()["wmse"] == pytest.approx(ref_wmse, rel=1e-12)
    assert acc.result()["n_frames"] == int(m.sum())
    assert float(mse(torch.tensor(p), torch.tensor(t), torch.tensor(m))) == pytest.approx(ref_mse, rel=1e-12)


def test_weights_carry_no_gradient():
    pred = torch.tensor([1.0, 2.0], requires_grad=True)
    w = weights(pred, torch.zeros(2), weight_by="prediction")
    assert not w.requires_grad
    with pytest.raises(ValueError):
        weights(pred, torch.zeros(2), weight_by="nope")


def test_empty_accumulator_is_nan():
    assert math.isnan(Accumulator().result()["mse"])
