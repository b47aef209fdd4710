"""The fast path (auto, and bf16 forced) computes and learns what fp32 does, on a small case.

Tolerances were measured (3 seeds) and given a margin: head outputs under bf16 autocast differ
from fp32 by the bf16 rounding of every conv input (8-bit mantissa, relative 2^-9 per value),
at most 0.5 % of the feature scale after five layers (measured, seeds 0-2), tested at 2 %. A 60-step training of head + readout on a
fixed synthetic regression (bar position) is compared on its held-out loss, one-sided and relative
to the target variance (see the test for how the tolerance was derived).
"""
from __future__ import annotations

import functools

import pytest
import torch

from synbench.perception.head import ConvHead
from synbench.perception.precision import cpu_bf16, resolve_perf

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
def fp32_reference(seed: int) -> tuple[float, float]:
    return train(("fp32", "contiguous"), seed=seed)


SEEDS = (0, 1, 2)


@pytest.mark.slow   # bf16 forced trains at emulated speed where the CPU has no native bf16 (~30 s a seed)
@pytest.mark.parametrize("fast", [("auto", "auto"), ("bf16", "channels_last")])
def test_short_training_reaches_fp32_loss(fast):
    """The fast path learns as well as fp32: its held-out MSE, averaged over 3 seeds, is at most fp32's
    plus 1 % of the target variance (one-sided: a lower loss is fine).

    Why 1 %: bf16 keeps 8 significant bits (relative rounding 2^-9 per value), and the head's output
    under autocast stays within 0.5 % of the feature scale of fp32's (test_outputs_agree), which moves
    the MSE of a fit of a target in [-1, 1] by far less than 0.1 % of its variance. What differs is the
    trajectory: 60 Adam steps from the same start diverge by rounding, so the held-out losses differ as
    between two fp32 runs of different seeds. Measured (fast - fp32) / variance, seeds 0-2, on a
    bf16-native Xeon: +0.06 %, +0.93 %, -0.08 % (mean 0.3 %); on a CPU without bf16, auto is fp32
    (difference 0). A broken fast path (no gradient through the head, features in the wrong layout)
    stays near the variance itself, 100 times the tolerance.

    bf16 forced on a CPU without native bf16 (oneDNN emulates it, ~6x slower than fp32) trains seed 0 only,
    against 2 % (twice the largest single seed measured): still 50 times below a broken path."""
    start = bar_images(128, seed=2000)[1].pow(2).mean().item()   # MSE of predicting 0, ~1/3
    emulated = fast[0] == "bf16" and not cpu_bf16()[0]
    seeds, tol = ((0,), 0.02) if emulated else (SEEDS, 0.01)
    refs = [fp32_reference(s)[1] for s in seeds]
    assert max(refs) < 0.05 * start, "fp32 did not learn: the comparison would be vacuous"
    got = [train(fast, seed=s)[1] for s in seeds]
    excess = (sum(got) - sum(refs)) / len(seeds) / start
    assert excess <= tol, f"{fast}: held-out MSE {got} vs fp32 {refs}: {excess:.2%} of the variance above fp32"
