"""Open-loop metrics (docs/science.md §5): MSE and weighted MSE on scaled labels (curvature x 1000, 1/km).

Weighted MSE = sum w (yhat - y)^2 / sum w with w = exp(alpha |z|), alpha = 0.1, where z is the target
(``weight_by="target"``, the 2020 lineage) or the prediction (``"prediction"``, the paper's text);
weights never carry gradient.

The paper's (commented-out) formula, MSE_W = a / (|V| W) sum_i w_i (y_i - yhat_i)^2 with
W = sum_i w_i, divides by |V| once more: :class:`Accumulator` reports it as ``wmse_paper`` =
wmse / n (a = 1, as for MSE). It is the only reading that puts the paper's weighted MSE (0.011)
below its MSE (0.173); it is a different quantity from ``wmse`` and shrinks with the set's size.
``mask`` (same shape, bool) selects the frames that count, so padded
frames of episodes of unequal length are left out exactly.
"""
from __future__ import annotations

import numpy as np
import torch

WEIGHT_BY = ("target", "prediction")


def weights(pred: torch.Tensor, target: torch.Tensor, alpha: float = 0.1, weight_by: str = "target") -> torch.Tensor:
    """w = exp(alpha |z|), z = target or prediction (detached); same shape as ``target``."""
    if weight_by not in WEIGHT_BY:
        raise ValueError(f"weight_by must be one of {WEIGHT_BY}, got {weight_by!r}")
    z = target if weight_by == "target" else pred
    return torch.exp(alpha * z.detach().abs())


def sums(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None, alpha: float = 0.1,
         weight_by: str = "target") -> tuple[float, float, float, int]:
    """Accumulators over any shape: (sum se, sum w*se, sum w, n) in float64, for streaming MSE/wMSE."""
    se = (pred.detach().double() - target.double()) ** 2
    w = weights(pred.double(), target.double(), alpha, weight_by)
    if mask is not None:
        m = mask.to(se.dtype)
        se, w = se * m, w * m
        n = int(mask.sum())
    else:
        n = se.numel()
    return float(se.sum()), float((w * se).sum()), float(w.sum()), n


def mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean of (pred - target)^2 over the frames in ``mask`` (all if None); differentiable."""
    se = (pred - target) ** 2
    if mask is None:
        return se.mean()
    m = mask.to(se.dtype)
    return (se * m).sum() / m.sum()


class Accumulator:
    """Streams (pred, target, mask) batches into exact MSE / weighted MSE over all frames seen."""

    def __init__(self, alpha: float = 0.1, weight_by: str = "target"):
        self.alpha, self.weight_by = float(alpha), str(weight_by)
        self.se = self.wse = self.w = 0.0
        self.n = 0

    def add(self, pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        se, wse, w, n = sums(pred, target, mask, self.alpha, self.weight_by)
        self.se += se
        self.wse += wse
        self.w += w
        self.n += n

    def result(self) -> dict:
        """{"mse", "wmse", "wmse_paper", "n_frames"} (wmse_paper = wmse / n_frames, the paper's
        formula); NaN metrics when no frame was added."""
        if self.n == 0:
            return {"mse": float("nan"), "wmse": float("nan"), "wmse_paper": float("nan"), "n_frames": 0}
        wmse = self.wse / self.w
        return {"mse": self.se / self.n, "wmse": wmse, "wmse_paper": wmse / self.n, "n_frames": int(self.n)}


def mse_np(pred: np.ndarray, target: np.ndarray) -> float:
    """Plain numpy MSE (float64), for callers without tensors."""
    return float(np.mean((np.asarray(pred, np.float64) - np.asarray(target, np.float64)) ** 2))


def wmse_np(pred: np.ndarray, target: np.ndarray, alpha: float = 0.1, weight_by: str = "target") -> float:
    """Plain numpy weighted MSE (float64), same definition as :func:`weights`."""
    p, t = np.asarray(pred, np.float64), np.asarray(target, np.float64)
    w = np.exp(alpha * np.abs(t if weight_by == "target" else p))
    return float(np.sum(w * (p - t) ** 2) / np.sum(w))


def prediction_slope(label, pred) -> float:
    """Least-squares slope of predicted on true label (1 = the prediction follows the curvature over
    its whole range; a ceiling on the output flattens it); NaN for fewer than 2 distinct labels."""
    x, y = np.asarray(label, np.float64), np.asarray(pred, np.float64)
    if x.size < 2 or np.ptp(x) == 0:
        return float("nan")
    xc = x - x.mean()
    return float(np.dot(xc, y - y.mean()) / np.dot(xc, xc))
