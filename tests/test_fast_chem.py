"""The fused chemical-synapse kernel (synbench.neurons.fast: ltc, mixed, sltc) against the torch path
(model.fast=false, the reference): outputs and every gradient (input, initial state, parameters) in float64,
batch lanes kept apart, gradcheck on a tiny instance, and float32 close to the torch path."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from synbench.config import CONF_DIR
from synbench.neurons import build_network
from synbench.neurons import fast

CASES = [("ltc", "fused"), ("mixed", "fused"), ("sltc", "euler"), ("sltc", "saturated_euler")]
WIRINGS = [("ncp", 19), ("fully", 8)]


def gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _net(name, solver, constraint="softplus", wiring="ncp", size=19, sensory=64, seed=0, dtype=torch.float64):
    cfg = OmegaConf.merge(OmegaConf.load(CONF_DIR / "model" / f"{name}.yaml"),
                          {"solver": solver, "constraint": constraint})
    net = build_network(cfg, OmegaConf.load(CONF_DIR / "wiring" / f"{wiring}.yaml"), size, sensory, 1, seed).to(dtype)
    with torch.no_grad():   # off the init, so that every parameter (and both maps) matters
        for pname, p in net.named_parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=gen(seed + 7)).to(dtype))
            if constraint == "clamp" and pname.removeprefix("cell.") in net.cell.positive_names:
                p.abs_()    # clamp mode runs on raw values: keep them feasible
    return net


def _run(net, fast_path: bool, u, x0, wy, wx):
    """Outputs and gradients of sum(wy y) + sum(wx x) on one path."""
    net.fast = fast_path
    if fast_path:
        assert net._fast_sequence(u, x0) is not None, "the fused kernel did not run"
    net.zero_grad(set_to_none=True)
    u, x0 = u.clone().requires_grad_(), x0.clone().requires_grad_()
    y, x, last = net(u, x0)
    ((y * wy).sum() + (x * wx).sum()).backward()
    grads = {n: p.grad for n, p in net.named_parameters() if p.grad is not None}
    return (y, x, last), (u.grad, x0.grad), grads


def test_every_chemical_kernel_is_tested():
    chem = {k for k in fast.KERNELS if k[0] in ("ltc", "mixed", "sltc")}
    assert chem == set(CASES)


@pytest.mark.parametrize("name,solver", CASES)
@pytest.mark.parametrize("constraint", ["softplus", "clamp"])
@pytest.mark.parametrize("wiring,size", WIRINGS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernel_equals_torch_path(name, solver, constraint, wiring, size, seed):
    net = _net(name, solver, constraint, wiring, size, seed=seed)
    B, T = 4, 6
    u = torch.randn(B, T, 64, dtype=torch.float64, generator=gen(seed))
    x0 = 0.3 * torch.randn(B, size, dtype=torch.float64, generator=gen(seed + 1))
    wy = torch.randn(B, T, 1, dtype=torch.float64, generator=gen(seed + 2))
    wx = torch.randn(B, T, size, dtype=torch.float64, generator=gen(seed + 3))
    out, gin, gp = _run(net, True, u, x0, wy, wx)
    ref_out, ref_gin, ref_gp = _run(net, False, u, x0, wy, wx)
    for a, b in zip(out + gin, ref_out + ref_gin):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-12)
    assert set(gp) == set(ref_gp) == {n for n, p in net.named_parameters() if p.requires_grad}
    for n, g in ref_gp.items():
        torch.testing.assert_close(gp[n], g, rtol=1e-5, atol=1e-10, msg=lambda m: f"{n}: {m}")


@pytest.mark.parametrize("name,solver", CASES)
def test_batch_lanes_do_not_mix(name, solver):
    """Each sample of a batch run equals that sample run alone (outputs, input and parameter gradients)."""
    net = _net(name, solver, seed=5)
    B, T = 11, 4          # odd batch: the vector loops and their scalar remainder
    u = torch.randn(B, T, 64, dtype=torch.float64, generator=gen(11))
    x0 = 0.3 * torch.randn(B, 19, dtype=torch.float64, generator=gen(12))
    wy = torch.randn(B, T, 1, dtype=torch.float64, generator=gen(13))
    wx = torch.randn(B, T, 19, dtype=torch.float64, generator=gen(14))
    out, gin, gp = _run(net, True, u, x0, wy, wx)
    acc = {n: torch.zeros_like(g) for n, g in gp.items()}
    for b in range(B):
        s = slice(b, b + 1)
        o, gi, g = _run(net, True, u[s], x0[s], wy[s], wx[s])
        torch.testing.assert_close(out[1][s], o[1], rtol=1e-12, atol=1e-14)
        torch.testing.assert_close(gin[0][s], gi[0], rtol=1e-11, atol=1e-13)
        torch.testing.assert_close(gin[1][s], gi[1], rtol=1e-11, atol=1e-13)
        for n in acc:
            acc[n] += g[n]
    for n, g in gp.items():
        torch.testing.assert_close(g, acc[n], rtol=1e-10, atol=1e-13, msg=lambda m: f"{n}: {m}")


@pytest.mark.parametrize("name,solver", CASES)
@pytest.mark.parametrize("constraint", ["softplus", "clamp"])
def test_gradcheck_kernel(name, solver, constraint):
    net = _net(name, solver, constraint, "fully", 4, sensory=3, seed=0)
    net.unfolds = 2
    with torch.no_grad():   # moderate sigmoid slopes keep finite differences accurate
        net.cell.sigma.mul_(0.3)
        net.cell.sensory_sigma.mul_(0.3)
    assert net.fast
    names = [k for k, p in net.named_parameters() if p.requires_grad]
    params = tuple(dict(net.named_parameters())[k].detach().clone().requires_grad_() for k in names)
    u = torch.randn(2, 3, 3, dtype=torch.float64, generator=gen(3), requires_grad=True)
    x0 = 0.3 * torch.randn(2, 4, dtype=torch.float64, generator=gen(4)).requires_grad_()
    assert net._fast_sequence(u, x0) is not None

    def f(u, x0, *ps):
        return torch.func.functional_call(net, dict(zip(names, ps)), (u, x0))

    assert torch.autograd.gradcheck(f, (u, x0, *params), eps=1e-6, atol=1e-6, rtol=1e-4)


@pytest.mark.parametrize("name,solver", CASES)
def test_float32_matches_torch_path(name, solver):
    net = _net(name, solver, seed=4, dtype=torch.float32)
    u = torch.randn(8, 10, 64, generator=gen(5))
    x0 = torch.zeros(8, 19)
    wy, wx = torch.ones(8, 10, 1), torch.randn(8, 10, 19, generator=gen(6))
    out, gin, gp = _run(net, True, u, x0, wy, wx)
    ref_out, ref_gin, ref_gp = _run(net, False, u, x0, wy, wx)
    assert out[1].dtype == torch.float32 and all(g.dtype == torch.float32 for g in gp.values())
    torch.testing.assert_close(out[1], ref_out[1], rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(gin[0], ref_gin[0], rtol=1e-3, atol=1e-4)
    for n, g in ref_gp.items():   # sums over the batch, steps and unfolds: relative to the largest entry
        torch.testing.assert_close(gp[n], g, rtol=1e-3, atol=1e-4 * float(g.abs().max()), msg=lambda m: f"{n}: {m}")


@pytest.mark.parametrize("name,solver", CASES)
def test_inference_reuses_parameters_only_while_they_are_unchanged(name, solver):
    """Without autograd the gathered parameters are kept on the cell: an in-place update (an optimiser
    step) or a load must still change the next closed-loop step's result, which equals the torch path's."""
    net = _net(name, solver, seed=2)
    u = torch.randn(5, 1, 64, dtype=torch.float64, generator=gen(8))
    for _ in range(3):
        with torch.inference_mode():
            got = net(u)[1]
            net.fast = False
            want = net(u)[1]
            net.fast = True
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-12)
        with torch.no_grad():
            for p in net.cell.parameters():
                p.mul_(1.01)
    state = {k: v + 0.01 for k, v in net.state_dict().items()}
    net.load_state_dict(state)
    with torch.no_grad():
        got = net(u)[1]
        net.fast = False
        torch.testing.assert_close(got, net(u)[1], rtol=1e-10, atol=1e-12)
    # writes that bump no version counter: through .data, and parameters replaced by load(assign=True)
    for change in (lambda: [p.data.mul_(0.97) for p in net.cell.parameters()],
                   lambda: net.load_state_dict({k: v * 1.02 for k, v in net.state_dict().items()}, assign=True)):
        change()
        with torch.no_grad():
            got = net(u)[1]
            net.fast = False
            torch.testing.assert_close(got, net(u)[1], rtol=1e-10, atol=1e-12)
            net.fast = True


@pytest.mark.parametrize("name,solver", CASES)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_closed_loop_path_equals_training_forward(name, solver, dtype):
    """Without autograd (closed loop: no graph node, cached parameter arrays) the kernel computes the very
    states that training's forward does, bit for bit."""
    net = _net(name, solver, seed=3, dtype=dtype)
    u = torch.randn(7, 5, 64, generator=gen(9)).to(dtype)
    x0 = 0.3 * torch.randn(7, 19, generator=gen(10)).to(dtype)
    assert net._fast_sequence(u, x0) is not None
    train = net(u, x0)
    assert train[1].requires_grad
    with torch.inference_mode():
        closed = net(u, x0)
    for a, b in zip(train, closed):
        assert torch.equal(a.detach(), b)


@pytest.mark.parametrize("dtype,rtol", [(np.float32, 3e-7), (np.float64, 2e-15)])
def test_kernel_sigmoid_is_exact_to_its_precision(dtype, rtol):
    """The kernels' sigmoid against the exact value (float64 numpy on float64 inputs): float32 data takes the
    float32 polynomial (torch's own float32 sigmoid errs by ~1.5e-7 here), float64 the float64 one. Beyond
    |z| = 87 the exponent is capped (S <= 1.7e-38, i.e. 0 for the kernel's purposes); NaN stays NaN."""
    from numba import njit

    from synbench.neurons.fast import _sigmoid

    @njit
    def sig(z, out):
        for i in range(z.shape[0]):
            out[i] = _sigmoid(z[i])

    z = np.linspace(-87.0, 87.0, 1_000_001).astype(dtype)
    out = np.empty_like(z)
    sig(z, out)
    assert out.dtype == dtype
    exact = 1.0 / (1.0 + np.exp(-z.astype(np.float64)))
    assert np.max(np.abs(out - exact) / exact) < rtol
    edge = np.array([-1e4, -88.0, 0.0, 40.0, 1e4, np.inf, -np.inf, np.nan], dtype)
    got = np.empty_like(edge)
    sig(edge, got)
    assert np.all(got[:2] <= 1.7e-38) and got[2] == 0.5 and np.all(got[3:6] == 1.0) and got[6] <= 1.7e-38
    assert np.isnan(got[7])
