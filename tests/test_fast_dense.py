"""The fused electrical/dense kernels (synbench.neurons.fast_dense) against the torch path, their reference.

Each (cell, solver) runs the same parameters through both paths: outputs, final state and every gradient
(input, initial state, each parameter) agree in float64 to rtol 1e-5, over seeds, both constraint modes
where a cell has positive parameters, both wirings, with the state clip on. The hand-derived backward
passes gradcheck, batch lanes never mix, and float32 agrees at float32's precision.
"""
from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf

from synbench.config import CONF_DIR
from synbench.neurons import build_network, fast, fast_dense

CASES = {   # id -> (cell, model overrides); the kernel each runs is checked to be the one registered
    "ctrnn": ("ctrnn", {}),                                    # default clip 10 (inactive)
    "ctrnn-clip": ("ctrnn", {"state_clip": 0.3}),              # clip active
    "sctrnn": ("sctrnn", {}),
    "sctrnn-clamp": ("sctrnn", {"constraint": "clamp"}),
    "sctrnn-sat": ("sctrnn", {"solver": "saturated_euler"}),
    "sctrnn-sat-clamp": ("sctrnn", {"solver": "saturated_euler", "constraint": "clamp"}),
    "eec": ("eec", {}),
    "eec-clamp": ("eec", {"constraint": "clamp"}),
    "cfc": ("cfc", {}),
    "lstm": ("lstm", {}),
}
WIRINGS = {"ncp": (19, 64), "fully": (8, 6)}   # name -> (neurons, sensory features)


def _pair(name, over, wiring, seed, dtype=torch.float64):
    """(fused network, torch-path network) with identical parameters."""
    size, sensory = WIRINGS[wiring]
    nets = []
    for fast_flag in (True, False):
        cfg = OmegaConf.merge(OmegaConf.load(CONF_DIR / "model" / f"{name}.yaml"), over, {"fast": fast_flag})
        nets.append(build_network(cfg, OmegaConf.load(CONF_DIR / "wiring" / f"{wiring}.yaml"), size, sensory, 1,
                                  seed).to(dtype))
    return nets


def _run(net, u, x0, w):
    """Outputs and every gradient of a loss on all states and the final state."""
    u, x0 = u.clone().requires_grad_(), x0.clone().requires_grad_()
    net.zero_grad(set_to_none=True)
    y, x, s = net(u, x0)
    ((x * w).sum() + (s ** 2).sum() + y.sum()).backward()
    grads = {n: p.grad for n, p in net.named_parameters()}
    return {"y": y.detach(), "x": x.detach(), "final": s.detach(), "u.grad": u.grad, "x0.grad": x0.grad}, grads


def _inputs(net, seed, B=5, T=7, dtype=torch.float64):
    g = torch.Generator().manual_seed(100 + seed)
    u = torch.randn(B, T, net.sensory, generator=g).to(dtype)
    x0 = 0.3 * torch.randn(B, net.state_size, generator=g).to(dtype)
    w = torch.randn(B, T, net.neurons, generator=g).to(dtype)
    return u, x0, w


@pytest.mark.parametrize("wiring", sorted(WIRINGS))
@pytest.mark.parametrize("case", sorted(CASES))
def test_fused_equals_torch_path_float64(case, wiring):
    name, over = CASES[case]
    for seed in (0, 1, 2):
        fused, ref = _pair(name, over, wiring, seed)
        solver = None if fused.cell.discrete else fused.solver_name
        assert fast.KERNELS[(name, solver)].__module__ == fast_dense.__name__
        u, x0, w = _inputs(fused, seed)
        assert fused._fast_sequence(u, x0) is not None and ref._fast_sequence(u, x0) is None
        out_f, g_f = _run(fused, u, x0, w)
        out_r, g_r = _run(ref, u, x0, w)
        for k in out_r:
            torch.testing.assert_close(out_f[k], out_r[k], rtol=1e-5, atol=1e-12, msg=lambda m: f"{case} {k}: {m}")
        assert {n for n, v in g_r.items() if v is not None} == {n for n, v in g_f.items() if v is not None}
        for n, v in g_r.items():
            if v is not None:
                assert v.abs().max() > 0 or n in ("b",), f"{case} {n}: zero gradient, the comparison is vacuous"
                torch.testing.assert_close(g_f[n], v, rtol=1e-5, atol=1e-12, msg=lambda m: f"{case} grad {n}: {m}")
        if case == "ctrnn-clip":   # the clip must actually bind somewhere, or the case tests nothing
            assert (out_r["x"].abs() == 0.3).any() and (out_r["x"].abs() < 0.3).any()


@pytest.mark.parametrize("case", ["ctrnn", "sctrnn", "eec", "cfc"])
def test_masked_out_weights_get_exactly_zero_gradient(case):
    name, over = CASES[case]
    fused, _ = _pair(name, over, "ncp", 0)
    u, x0, w = _inputs(fused, 0)
    _, g = _run(fused, u, x0, w)
    W = "cell." + {"ctrnn": "W", "sctrnn": "h", "eec": "g", "cfc": "W"}[case]
    mask = fused.cell.mask.repeat(1, 4) if case == "cfc" else fused.cell.mask
    assert (mask == 0).any() and (g[W][mask == 0] == 0).all() and (g[W][mask != 0] != 0).any()


@pytest.mark.parametrize("case", sorted(CASES))
def test_batch_lanes_never_mix(case):
    """Perturbing one sample's input changes nothing, bit for bit, in the other samples' states and input gradients."""
    name, over = CASES[case]
    fused, _ = _pair(name, over, "fully", 4)
    u, x0, w = _inputs(fused, 4, B=9)
    a, _ = _run(fused, u, x0, w)
    u2 = u.clone()
    u2[3] += 0.5
    b, _ = _run(fused, u2, x0, w)
    keep = [i for i in range(9) if i != 3]
    assert not torch.equal(a["x"][3], b["x"][3])
    for k in ("x", "final", "u.grad", "x0.grad"):
        assert torch.equal(a[k][keep], b[k][keep]), k


@pytest.mark.parametrize("act,clip", [(1, 0.0), (0, 0.0), (1, 0.3), (0, 0.3)])   # 0.3: the clip binds
def test_affine_kernel_gradcheck(act, clip):
    g = torch.Generator().manual_seed(0)
    B, T, m = 3, 4, 5
    args = (torch.randn(B, T, m, generator=g, dtype=torch.float64), 0.5 * torch.randn(B, m, generator=g, dtype=torch.float64),
            0.5 * torch.randn(m, m, generator=g, dtype=torch.float64), 0.5 + 0.3 * torch.rand(m, generator=g, dtype=torch.float64),
            0.1 + 0.2 * torch.rand(m, generator=g, dtype=torch.float64))
    args = tuple(a.requires_grad_() for a in args)
    assert torch.autograd.gradcheck(lambda *a: fast_dense._Affine.apply(*a, clip, act, 3), args)


@pytest.mark.parametrize("kind", [0, 1])
def test_gated_kernel_gradcheck(kind):
    g = torch.Generator().manual_seed(1)
    B, T, m = 3, 4, 3
    s = 2 * m if kind == 0 else m
    args = (torch.randn(B, T, 4 * m, generator=g, dtype=torch.float64), 0.5 * torch.randn(B, s, generator=g, dtype=torch.float64),
            0.5 * torch.randn(m, 4 * m, generator=g, dtype=torch.float64))
    args = tuple(a.requires_grad_() for a in args)
    assert torch.autograd.gradcheck(lambda *a: fast_dense._Gated.apply(*a, kind, 0.7), args)


@pytest.mark.parametrize("case", ["ctrnn", "sctrnn-sat", "eec", "cfc", "lstm"])
def test_network_gradcheck_tiny(case):
    """The glue (parameter products, expands, dtype casts) too: gradcheck of the fused network in u and x0."""
    name, over = CASES[case]
    fused, _ = _pair(name, over, "fully", 2)
    u, x0, _ = _inputs(fused, 2, B=2, T=3)
    assert torch.autograd.gradcheck(lambda a, b: fused(a, b)[1], (u.requires_grad_(), x0.requires_grad_()))


@pytest.mark.parametrize("case", sorted(CASES))
def test_fused_equals_torch_path_float32(case):
    """float32: both paths round differently (BLAS order, the kernel's tanh); agreement to ~1e-6 of the scale."""
    name, over = CASES[case]
    fused, ref = _pair(name, over, "ncp", 0, torch.float32)
    u, x0, w = _inputs(fused, 0, B=8, T=16, dtype=torch.float32)
    out_f, g_f = _run(fused, u, x0, w)
    out_r, g_r = _run(ref, u, x0, w)
    assert out_f["x"].dtype == torch.float32
    pairs = [(k, out_f[k], out_r[k]) for k in out_r] + [(n, g_f[n], v) for n, v in g_r.items() if v is not None]
    for k, a, b in pairs:
        scale = b.abs().max().clamp(min=1e-6)
        assert (a - b).abs().max() <= 1e-4 * scale, f"{case} {k}: {(a - b).abs().max():.2e} vs scale {scale:.2e}"
