"""Cells against reference implementations: ltc vs ncps.torch.LTCCell, lstm vs torch.nn.LSTM, cfc vs ncps CfCCell;
and gradcheck of every cell (and of the fused-LTC kernel)."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from ncps.torch import CfCCell, LTCCell   # ncps is in the test extra: missing, the suite fails
from ncps.wirings import Wiring as NcpsWiring
from omegaconf import OmegaConf

from synbench.config import CONF_DIR
from synbench.neurons import CELLS, build_network


def group(g: str, name: str, **over):
    return OmegaConf.merge(OmegaConf.load(CONF_DIR / g / f"{name}.yaml"), over)


def gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def ncps_twin(net, implicit: bool) -> LTCCell:
    """An ncps LTCCell on the same adjacency with our parameters copied in (float64)."""
    w = net.wiring
    nw = NcpsWiring(w.neurons)
    nw.set_output_dim(w.motor)
    nw.build(w.sensory)
    nw.adjacency_matrix = w.recurrent.astype(np.int32)
    nw.sensory_adjacency_matrix = w.sensory_block.astype(np.int32)
    ref = LTCCell(nw, implicit_param_constraints=implicit).double()
    ours = dict(net.named_parameters())
    with torch.no_grad():
        for name, p in ref.named_parameters():
            if name in ("sparsity_mask", "sensory_sparsity_mask"):
                continue
            p.copy_(ours[name if name.startswith(("input_", "output_")) else f"cell.{name}"])
    return ref


@pytest.mark.parametrize("constraint", ["softplus", "clamp"])
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("use_fast", [True, False])
def test_ltc_equals_ncps_outputs_and_gradients(constraint, seed, use_fast):
    net = build_network(group("model", "ltc", constraint=constraint), group("wiring", "ncp"), 19, 64, 1, seed).double()
    net.fast = use_fast
    with torch.no_grad():   # move every parameter off its init so the input/output maps are exercised too
        for p in net.parameters():
            p.add_(0.05 * torch.randn(p.shape, dtype=p.dtype, generator=gen(seed + 7)))
            if constraint == "clamp":
                p.abs_()    # clamp mode runs on raw values; keep them in the feasible region
    ref = ncps_twin(net, implicit=(constraint == "softplus"))
    B, T = 4, 6
    u = torch.randn(B, T, 64, dtype=torch.float64, generator=gen(seed))
    u1, u2 = u.clone().requires_grad_(), u.clone().requires_grad_()
    wy = torch.randn(B, T, 1, dtype=torch.float64, generator=gen(seed + 1))
    wx = torch.randn(B, T, 19, dtype=torch.float64, generator=gen(seed + 2))

    y, x, last = net(u1)
    h, ys, xs = torch.zeros(B, 19, dtype=torch.float64), [], []
    for t in range(T):
        o, h = ref(u2[:, t], h)
        ys.append(o)
        xs.append(h)
    y_ref, x_ref = torch.stack(ys, 1), torch.stack(xs, 1)
    torch.testing.assert_close(y, y_ref, rtol=1e-5, atol=1e-12)
    torch.testing.assert_close(x, x_ref, rtol=1e-5, atol=1e-12)
    torch.testing.assert_close(last, x_ref[:, -1], rtol=1e-5, atol=1e-12)

    ((y * wy).sum() + (x * wx).sum()).backward()
    ((y_ref * wy).sum() + (x_ref * wx).sum()).backward()
    torch.testing.assert_close(u1.grad, u2.grad, rtol=1e-5, atol=1e-12)
    ours = dict(net.named_parameters())
    for name, p in ref.named_parameters():
        if p.requires_grad:
            mine = ours[name if name.startswith(("input_", "output_")) else f"cell.{name}"].grad
            torch.testing.assert_close(mine, p.grad, rtol=1e-5, atol=1e-10, msg=lambda m: f"{name}: {m}")


def test_clamp_mode_projects_and_softplus_mode_does_not():
    for mode, expect_clamped in (("clamp", True), ("softplus", False)):
        net = build_network(group("model", "ltc", constraint=mode), group("wiring", "ncp"), 19)
        with torch.no_grad():
            net.cell.w.fill_(-1.0)
            net.cell.cm.fill_(-1.0)
        net.apply_constraints()
        assert bool((net.cell.w == 0).all()) == expect_clamped and bool((net.cell.cm == 0).all()) == expect_clamped


def test_lstm_equals_torch_lstm():
    net = build_network(group("model", "lstm"), group("wiring", "fully"), 8, 5, 1, 0).double()
    ref = torch.nn.LSTM(5, 8, batch_first=True).double()
    with torch.no_grad():
        net.cell.sensory_W.copy_(ref.weight_ih_l0.T)
        net.cell.W.copy_(ref.weight_hh_l0.T)
        net.cell.b.copy_(ref.bias_ih_l0 + ref.bias_hh_l0)
    u = torch.randn(3, 7, 5, dtype=torch.float64, generator=gen(0))
    _, x, state = net(u)
    h_ref, (hT, cT) = ref(u)
    torch.testing.assert_close(x, h_ref, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(state, torch.cat([hT[0], cT[0]], -1), rtol=1e-10, atol=1e-12)
    assert net.state_size == 16


def test_cfc_equals_ncps_cfc_cell_without_backbone():
    m, n = 6, 4
    net = build_network(group("model", "cfc"), group("wiring", "fully"), m, n, 1, 0).double()
    ref = CfCCell(n, m, mode="default", backbone_layers=0).double()
    heads = [ref.ff1, ref.ff2, ref.time_a, ref.time_b]
    with torch.no_grad():
        for k, lin in enumerate(heads):
            net.cell.sensory_W[:, k * m:(k + 1) * m].copy_(lin.weight[:, :n].T)   # ncps concatenates [input, h]
            net.cell.W[:, k * m:(k + 1) * m].copy_(lin.weight[:, n:].T)
            net.cell.b[k * m:(k + 1) * m].copy_(lin.bias)
    u = torch.randn(2, 5, n, dtype=torch.float64, generator=gen(1))
    _, x, _ = net(u)
    h, xs = torch.zeros(2, m, dtype=torch.float64), []
    for t in range(5):
        h, _ = ref(u[:, t], h, 1.0)
        xs.append(h)
    torch.testing.assert_close(x, torch.stack(xs, 1), rtol=1e-10, atol=1e-12)


def _tiny(name: str, solver: str | None = None, **over):
    cfg = {"ode_unfolds": 2, **over}
    if solver:
        cfg["solver"] = solver
    net = build_network(group("model", name, **cfg), group("wiring", "fully"), 4, 3, 1, 0).double()
    with torch.no_grad():   # sharpen nothing: keep sigmoid slopes moderate so finite differences are accurate
        for pname in ("sigma", "sensory_sigma"):
            if hasattr(net.cell, pname):
                getattr(net.cell, pname).mul_(0.3)
    return net


def _gradcheck(net):
    names = [k for k, p in net.named_parameters() if p.requires_grad]
    params = tuple(dict(net.named_parameters())[k].detach().clone().requires_grad_() for k in names)
    u = torch.randn(2, 3, 3, dtype=torch.float64, generator=gen(3), requires_grad=True)
    x0 = 0.3 * torch.randn(2, net.state_size, dtype=torch.float64, generator=gen(4)).requires_grad_()

    def f(u, x0, *ps):
        y, x, s = torch.func.functional_call(net, dict(zip(names, ps)), (u, x0))
        return y, x, s

    assert torch.autograd.gradcheck(f, (u, x0, *params), eps=1e-6, atol=1e-6, rtol=1e-4)


CASES = [("ltc", "fused"), ("ltc", "euler"), ("ltc", "rk4"), ("ctrnn", "euler"), ("ctrnn", "rk4"),
         ("sltc", "euler"), ("sltc", "saturated_euler"), ("sctrnn", "euler"), ("sctrnn", "saturated_euler"),
         ("eec", "fused"), ("eec", "rk4"), ("mixed", "fused"), ("cfc", None), ("lstm", None), ("lrc", None)]


@pytest.mark.parametrize("name,solver", CASES)
def test_gradcheck_every_cell(name, solver):
    net = _tiny(name, solver)
    net.fast = False
    _gradcheck(net)


def test_every_registered_cell_is_gradchecked():
    assert {c for c, _ in CASES} == set(CELLS.names())


@pytest.mark.parametrize("constraint", ["softplus", "clamp"])
def test_gradcheck_fast_ltc_kernel(constraint):
    net = _tiny("ltc", "fused", constraint=constraint)
    assert net.fast
    _gradcheck(net)


def test_fast_kernel_float32_matches_torch_path():
    net = build_network(group("model", "ltc"), group("wiring", "ncp"), 19, 64, 1, 4)
    u = torch.randn(8, 10, 64, generator=gen(5))
    y1, x1, _ = net(u)
    net.fast = False
    y2, x2, _ = net(u)
    assert x1.dtype == torch.float32
    torch.testing.assert_close(x1, x2, rtol=1e-4, atol=1e-5)


def test_ctrnn_fully_connected_does_not_start_saturated():
    """Electrical weights start zero-mean whatever the wiring's polarity (2/3 excitatory in fully):
    with positive features (the head's are mostly >= 0) the tanh arguments stay centred, so the
    network has gradient from the first step (a biased sign saturated every neuron of fully-64)."""
    from synbench.config import compose
    from synbench.neurons import build_network

    c = compose(["model=ctrnn", "wiring=fully", "size=64"])
    net = build_network(c.model, c.wiring, 64, seed=0)
    cell = net.cell
    u = torch.randn(32, 8, 64, generator=torch.Generator().manual_seed(0)).abs()
    with torch.no_grad():
        _, x, _ = net(u)
        pre = x[:, -1] @ (cell.W * cell.mask) + u[:, -1] @ (cell.sensory_W * cell.sensory_mask) + cell.b
    assert (pre.abs() > 2.5).float().mean() < 0.05          # tanh' > 0.03 for 95 % of the neurons
    assert abs(float(pre.mean())) < 0.5
