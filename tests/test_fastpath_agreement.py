"""The fast path (auto, and bf16 forced) computes and learns what fp32 does, on a small case.

Tolerances were measured (3 seeds) and given a margin: head outputs under bf16 autocast differ
from fp32 by the bf16 rounding of every conv input (8-bit mantissa, relative 2^-9 per value),
at most 0.5 % of the feature scale after five layers (measured, seeds 0-2), tested at 2 %. A 60-step training of head + readout on a
fixed synthetic regression (bar position) is compared on its mean training loss (final losses
near zero differ chaotically even between fp32 layouts, so they are compared against the target
variance instead).
"""
from __future__ import annotations

import functools

import pytest
import torch

from synbench.perception.head import ConvHead
from synbench.perception.precision import resolve_perf

SIZE = (33, 64)


def bar_images(n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Frames (n, 3, H, W) with one bright vertical bar on noise; target = bar centre in [-1, 1]."""
    g = torch.Generator().manual_seed(seed)
    h, w = SIZE
    x = 0.3 * torch.rand(n, 3, h, w, generator=g)
    pos = torch.randint(2, w - 2, (n,), generator=g)
    cols = torch.arange(w)
    bar = ((cols[None] - pos[:, None]).abs() <= 1).float()      # (n, W)
    x = x + 0.6 * bar[:, None, None, :]
    return x, (2.0 * pos.float() / (w - 1) - 1.0)[:, None]


def train(perf_args: tuple[str, str], steps: int = 60, seed: int = 0) -> tuple[float, float]:
    """Train ConvHead + Linear(64, 1) with Adam; return (mean training loss over the steps, the final
    MSE on held-out frames in fp32)."""
    perf = resolve_perf(*perf_args, "cpu")
    torch.manual_seed(seed)
    head, readout = perf.prepare(ConvHead(input_size=SIZE)), torch.nn.Linear(64, 1)
    opt = torch.optim.Adam([*head.parameters(), *readout.parameters()], lr=2e-3)
    x, y = bar_images(256, seed=1000 + seed)
    xv, yv = bar_images(128, seed=2000 + seed)
    losses = []
    for i in range(steps):
        idx = slice((i * 32) % 256, (i * 32) % 256 + 32)
        with perf.autocast():
            feats = head(perf.prepare_input(x[idx]))
        loss = torch.nn.functional.mse_loss(readout(perf.features(feats)), y[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    with torch.no_grad():
        return sum(losses) / len(losses), torch.nn.functional.mse_loss(readout(head(xv)), yv).item()


@pytest.mark.parametrize("fast,tol", [(("auto", "auto"), None), (("bf16", "channels_last"), 0.02)])
def test_outputs_agree(fast, tol):
    torch.manual_seed(0)
    head = ConvHead(input_size=SIZE).eval()
    x, _ = bar_images(8, seed=0)
    with torch.no_grad():
        want = head(x)
        perf = resolve_perf(*fast, "cpu")
        fast_head = perf.prepare(ConvHead(input_size=SIZE).eval())
        fast_head.load_state_dict(head.state_dict())
        with perf.autocast():
            got = perf.features(fast_head(perf.prepare_input(x)))
    assert got.dtype == torch.float32 and want.abs().max() > 0
    if tol is None:  # auto resolves to bf16 only on bf16 hardware; then bf16's tolerance applies
        tol = 0.02 if perf.dtype is not None else 1e-5
    # relative to the feature scale: ReLU zeros make element-wise relative errors meaningless
    err = (got - want).abs().max() / want.abs().max()
    assert err <= tol, f"{perf.describe()}: max error {err:.2e} of the feature scale > {tol}"


@functools.lru_cache(maxsize=None)
def fp32_reference(seed: int = 0) -> tuple[float, float]:
    return train(("fp32", "contiguous"), seed=seed)


@pytest.mark.parametrize("fast", [("auto", "auto"), ("bf16", "channels_last")])
def test_short_training_reaches_fp32_loss(fast):
    """Mean training loss within 7 % of fp32's (measured, seeds 0-2: bf16 1.4 %, 1.3 %, 4.5 %) and the
    held-out loss within 0.5 % of the target variance of fp32's (measured: at most 0.19 %)."""
    ref_train, ref_val = fp32_reference()
    start = bar_images(128, seed=2000)[1].pow(2).mean().item()   # MSE of predicting 0, ~1/3
    assert ref_val < 0.05 * start, "fp32 did not learn: the comparison would be vacuous"
    got_train, got_val = train(fast)
    assert abs(got_train - ref_train) <= 0.07 * ref_train, f"{fast}: mean train loss {got_train:.4f} vs fp32 {ref_train:.4f}"
    assert abs(got_val - ref_val) <= 0.005 * start, f"{fast}: held-out loss {got_val:.5f} vs fp32 {ref_val:.5f}"
