"""The fused-LTC kernel keeps the batch as its innermost (vector) axis: samples must not leak into each other.
A batch run must equal each sample run alone, outputs and gradients (input and parameters), in float64."""
from __future__ import annotations

import torch
from omegaconf import OmegaConf

from synbench.config import CONF_DIR
from synbench.neurons import build_network
from synbench.neurons import fast


def test_the_kernel_is_available():
    """numba is a core dependency (pyproject): without it the fused kernel's tests must fail, not skip."""
    assert fast.available()


def _net():
    cfg = OmegaConf.load(CONF_DIR / "model" / "ltc.yaml")
    net = build_network(cfg, OmegaConf.load(CONF_DIR / "wiring" / "ncp.yaml"), 19, 64, 1, 3).double()
    assert net.fast
    return net


def test_batch_equals_samples_run_alone():
    net = _net()
    g = torch.Generator().manual_seed(11)
    B, T = 11, 5          # odd batch: exercises the vector loop and its scalar remainder
    u = torch.randn(B, T, 64, dtype=torch.float64, generator=g)
    w = torch.randn(B, T, 19, dtype=torch.float64, generator=g)

    ub = u.clone().requires_grad_()
    net.zero_grad()
    _, xb, _ = net(ub)
    (xb * w).sum().backward()
    gparams = {n: p.grad.clone() for n, p in net.named_parameters() if p.grad is not None}

    acc = {n: torch.zeros_like(v) for n, v in gparams.items()}
    for b in range(B):
        ui = u[b:b + 1].clone().requires_grad_()
        net.zero_grad()
        _, xi, _ = net(ui)
        (xi * w[b:b + 1]).sum().backward()
        torch.testing.assert_close(xb[b:b + 1].detach(), xi.detach(), rtol=1e-13, atol=1e-15)
        torch.testing.assert_close(ub.grad[b:b + 1], ui.grad, rtol=1e-12, atol=1e-14)
        for n, p in net.named_parameters():
            if p.grad is not None:
                acc[n] += p.grad
    for n, v in gparams.items():
        torch.testing.assert_close(v, acc[n], rtol=1e-10, atol=1e-13, msg=lambda m: f"{n}: {m}")
