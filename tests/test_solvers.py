"""Solvers and cells against mathematics: superposition, analytic fixed points, convergence orders."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from omegaconf import OmegaConf

from synbench.config import CONF_DIR
from synbench.neurons import build_network
from synbench.neurons.cells import CELLS
from synbench.neurons.network import Network
from synbench.neurons.wirings import Wiring, build_wiring


def group(g: str, name: str, **over):
    return OmegaConf.merge(OmegaConf.load(CONF_DIR / g / f"{name}.yaml"), over)


def gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def eec_net(solver: str, unfolds: int, elapsed: float = 1.0, seed: int = 0) -> Network:
    # epsilon 0: the fused denominator guard would shift the fixed point by O(eps)
    net = build_network(group("model", "eec", solver=solver, ode_unfolds=unfolds, elapsed_time=elapsed, epsilon=0.0),
                        group("wiring", "random", density=0.6), 5, 3, 1, seed).double()
    with torch.no_grad():     # stronger gap junctions: a visibly coupled linear system
        net.cell.g.mul_(10.0)
    return net


def eec_linear_system(net: Network):
    """The eec ODE as dx/dt = A x + Bu u + c (e_l term), all float64 (positivity applied)."""
    cell = net.cell
    G = F.softplus(cell.g) * cell.mask                          # (m, m) source x target
    Gs = F.softplus(cell.sensory_g) * cell.sensory_mask          # (n, m)
    gl = F.softplus(cell.gleak)
    A = G.T - torch.diag(gl + G.sum(0) + Gs.sum(0))
    return A.detach(), Gs.T.detach(), (gl * cell.vleak).detach()


@pytest.mark.parametrize("solver", ["fused", "euler", "rk4"])
def test_eec_superposition(solver):
    """With e_l = 0 the eec network is linear in (x0, u): F(a p + b q) = a F(p) + b F(q)."""
    net = eec_net(solver, 6)
    with torch.no_grad():
        net.cell.vleak.zero_()
        net.output_b.zero_()
    u1, u2 = (torch.randn(2, 8, 3, dtype=torch.float64, generator=gen(s)) for s in (1, 2))
    x1, x2 = (torch.randn(2, 5, dtype=torch.float64, generator=gen(s)) for s in (3, 4))
    a, b = 0.7, -1.3
    y12, x12, _ = net(a * u1 + b * u2, a * x1 + b * x2)
    ya, xa, _ = net(u1, x1)
    yb, xb, _ = net(u2, x2)
    torch.testing.assert_close(x12, a * xa + b * xb, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(y12, a * ya + b * yb, rtol=1e-10, atol=1e-12)


def test_eec_superposition_fails_for_chemical_synapses():
    """A control: the same identity does not hold for ltc (nonlinear synapses), so the test above can fail."""
    net = build_network(group("model", "ltc", fast=False), group("wiring", "fully"), 5, 3, 1, 0).double()
    with torch.no_grad():
        net.cell.vleak.zero_()
    u1, u2 = (torch.randn(2, 8, 3, dtype=torch.float64, generator=gen(s)) for s in (1, 2))
    _, x12, _ = net(u1 + u2)
    _, xa, _ = net(u1)
    _, xb, _ = net(u2)
    assert (x12 - xa - xb).abs().max() > 1e-3


@pytest.mark.parametrize("solver", ["fused", "euler", "rk4"])
def test_eec_fixed_point_is_the_linear_solve(solver):
    net = eec_net(solver, 6)
    A, Bu, c = eec_linear_system(net)
    u = torch.randn(3, dtype=torch.float64, generator=gen(9))
    x_star = torch.linalg.solve(A, -(Bu @ u + c))
    _, x, _ = net(u.expand(1, 400, 3).contiguous())
    torch.testing.assert_close(x[0, -1], x_star, rtol=1e-9, atol=1e-10)


def test_solver_convergence_orders_on_exact_linear_solution():
    """x(t) of dx/dt = A x + b is exp(t M) applied to [x0; 1] with M = [[A, b], [0, 0]]."""
    elapsed = 2.0
    x0 = torch.randn(1, 5, dtype=torch.float64, generator=gen(5))
    u = torch.randn(1, 1, 3, dtype=torch.float64, generator=gen(6))
    errors = {"euler": [], "rk4": [], "fused": []}
    steps = [32, 64, 128, 256]     # dt = 1/16 .. 1/128: inside the asymptotic regime of the stiffest mode
    for solver in errors:
        for k in steps:
            net = eec_net(solver, k, elapsed)
            A, Bu, c = eec_linear_system(net)
            M = torch.zeros(6, 6, dtype=torch.float64)
            M[:5, :5], M[:5, 5] = A, Bu @ u[0, 0] + c
            exact = (torch.linalg.matrix_exp(elapsed * M) @ torch.cat([x0[0], torch.ones(1, dtype=torch.float64)]))[:5]
            _, x, _ = net(u, x0)
            errors[solver].append(float((x[0, 0] - exact).abs().max().detach()))
    for solver, order in (("euler", 1), ("rk4", 4), ("fused", 1)):
        e = np.array(errors[solver])
        slopes = np.log2(e[:-1] / e[1:])
        assert np.all(np.abs(slopes - order) < 0.25), (solver, errors[solver], slopes)
    assert errors["rk4"][-1] < 1e-8


def _feedforward_wiring(m: int, n: int, seed: int = 0) -> Wiring:
    """Sensory -> every neuron, no neuron -> neuron synapses: the fixed point of each neuron is explicit."""
    rng = np.random.RandomState(seed)
    adj = np.zeros((m + n, m), dtype=np.int8)
    adj[m:] = rng.choice(np.array([-1, 1], dtype=np.int8), size=(n, m))
    return Wiring("ff", m, n, adj, {"all": list(range(1, m)), "motor": [0]}, seed)


def _net_on(name: str, wiring: Wiring, **cfg) -> Network:
    model = group("model", name, **cfg)
    gen_ = torch.Generator().manual_seed(0)
    return Network(CELLS.get(name)(wiring, model, gen_), wiring, model, 1).double()


@pytest.mark.parametrize("name", ["ltc", "ctrnn", "sctrnn", "sltc"])
def test_fixed_points_without_recurrence(name):
    w = _feedforward_wiring(4, 3)
    net = _net_on(name, w, fast=False) if name == "ltc" else _net_on(name, w, state_clip=0.0)
    c = net.cell
    u = torch.randn(3, dtype=torch.float64, generator=gen(11))
    _, x, _ = net(u.expand(1, 300, 3).contiguous())
    with torch.no_grad():
        if name == "ltc":
            a = F.softplus(c.sensory_w) * c.sensory_mask * torch.sigmoid(c.sensory_sigma * (u[:, None] - c.sensory_mu))
            gl = F.softplus(c.gleak)
            x_star = (gl * c.vleak + (a * c.sensory_erev).sum(0)) / (gl + a.sum(0))
        elif name == "ctrnn":
            x_star = F.softplus(c.tau) * torch.tanh(u @ (c.sensory_W * c.sensory_mask) + c.b)
        elif name == "sctrnn":
            gl = F.softplus(c.gleak)
            f = gl + (F.softplus(c.sensory_g) * c.sensory_mask).sum(0)
            x_star = torch.tanh(gl + u @ (c.sensory_h * c.sensory_mask)) * c.vleak / torch.sigmoid(f)
        else:
            s = torch.sigmoid(c.sensory_sigma * (u[:, None] - c.sensory_mu)) * c.sensory_mask
            gl = F.softplus(c.gleak)
            f, g = gl + (s * F.softplus(c.sensory_w)).sum(0), gl + (s * c.sensory_h).sum(0)
            x_star = torch.tanh(g) * c.vleak / torch.sigmoid(f)
    torch.testing.assert_close(x[0, -1], x_star, rtol=1e-8, atol=1e-10)


def test_saturated_euler_is_the_papers_update():
    """One unfold of saturated_euler from x0 equals (1 - S(f dt)) x0 + T(g dt) e_l computed by hand."""
    w = _feedforward_wiring(3, 2)
    net = _net_on("sctrnn", w, solver="saturated_euler", ode_unfolds=1, state_clip=0.0)
    c = net.cell
    u = torch.randn(1, 1, 2, dtype=torch.float64, generator=gen(2))
    x0 = torch.randn(1, 3, dtype=torch.float64, generator=gen(3))
    _, x, _ = net(u, x0)
    with torch.no_grad():
        gl = F.softplus(c.gleak)
        f = gl + (F.softplus(c.sensory_g) * c.sensory_mask).sum(0)
        g = gl + u[0, 0] @ (c.sensory_h * c.sensory_mask)
        expect = (1 - torch.sigmoid(f)) * x0[0] + torch.tanh(g) * c.vleak
    torch.testing.assert_close(x[0, 0], expect, rtol=1e-12, atol=1e-12)


LTCpos = ("w", "sensory_w", "gleak", "cm")    # positive ltc parameters


def test_mixed_with_zero_gap_junctions_is_ltc():
    ltc = build_network(group("model", "ltc", fast=False), group("wiring", "ncp"), 19, 64, 1, 3).double()
    mixed = build_network(group("model", "mixed", constraint="clamp"), group("wiring", "ncp"), 19, 64, 1, 3).double()
    state = {k: v for k, v in ltc.state_dict().items()}
    mixed.load_state_dict({**mixed.state_dict(), **state})
    with torch.no_grad():
        for p in (mixed.cell.gap, mixed.cell.sensory_gap):
            p.zero_()
        for name in LTCpos:
            getattr(mixed.cell, name).copy_(F.softplus(getattr(ltc.cell, name)))   # clamp mode runs on raw values
    u = torch.randn(2, 5, 64, dtype=torch.float64, generator=gen(0))
    torch.testing.assert_close(mixed(u)[1], ltc(u)[1], rtol=1e-12, atol=1e-12)
    with torch.no_grad():
        mixed.cell.gap.fill_(0.5)
    assert (mixed(u)[1] - ltc(u)[1]).abs().max() > 1e-3



def test_ctrnn_state_clip():
    net = build_network(group("model", "ctrnn", state_clip=0.5), group("wiring", "ncp"), 19, 64, 1, 0)
    with torch.no_grad():
        net.cell.tau.fill_(math.log(math.expm1(50.0)))     # slow leak: the state would grow past the clip
    with torch.no_grad():
        _, x, _ = net(3 * torch.ones(1, 30, 64))
    assert float(x.abs().max()) <= 0.5 + 1e-6 and float(x.abs().max()) > 0.49


def test_step_equals_sequence():
    for name in CELLS.names():
        net = build_network(group("model", name), group("wiring", "ncp"), 19, 64, 1, 0)
        u = torch.randn(2, 4, 64, generator=gen(1))
        y, x, s = net(u)
        state = net.initial_state(2)
        for t in range(4):
            yt, xt, state = net.step(u[:, t], state)
            torch.testing.assert_close(xt, x[:, t], rtol=1e-5, atol=1e-6)
            torch.testing.assert_close(yt, y[:, t], rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(state, s)


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().numpy().astype(np.float64)


def _recurrent_wiring(m: int = 3, n: int = 2) -> Wiring:
    """Every synapse present except 1 -> 0 and sensory 1 -> 2, mixed polarities."""
    adj = np.array([[1, -1, 1], [0, 1, -1], [-1, 1, 1], [1, 1, -1], [-1, 1, 0]], dtype=np.int8)
    return Wiring("hand", m, n, adj, {"all": [1, 2], "motor": [0]}, 0)


@pytest.mark.parametrize("name", ["sctrnn", "sltc"])
@pytest.mark.parametrize("constraint", ["softplus", "clamp"])
def test_saturated_cells_one_euler_step_by_hand_with_constrained_conductances(name, constraint):
    """One explicit Euler step (dt = 1) of paper eq. 4 (sctrnn) / eq. 6 (sltc), written out in numpy.

    Some raw conductances are set negative: softplus maps them to softplus(raw) > 0 at run time,
    clamp projects them to 0 (apply_constraints, as after an optimiser step)."""
    w = _recurrent_wiring()
    net = _net_on(name, w, constraint=constraint, ode_unfolds=1, elapsed_time=1.0, state_clip=0.0)
    c = net.cell
    cond = ("g", "sensory_g", "gleak") if name == "sctrnn" else ("w", "sensory_w", "gleak")
    with torch.no_grad():
        for p in cond:
            getattr(c, p).view(-1)[::2] *= -1.0           # every other conductance negative
    net.apply_constraints()
    u = torch.randn(1, 1, 2, dtype=torch.float64, generator=gen(5))
    x0 = torch.randn(1, 3, dtype=torch.float64, generator=gen(6))
    _, x, _ = net(u, x0)

    def cd(p):   # the conductance the paper's equation sees
        v = _np(getattr(c, p))
        return np.log1p(np.exp(v)) if constraint == "softplus" else v

    if constraint == "clamp":
        assert all((_np(getattr(c, p)) >= 0).all() for p in cond)
    A = np.abs(w.adjacency).astype(np.float64)              # (m + n, m) masks, rows = sources
    y = np.concatenate([_np(x0[0]), _np(u[0, 0])])          # sources [x, u]
    gl, el = cd("gleak"), _np(c.vleak)
    if name == "sctrnn":
        G = np.concatenate([cd("g"), cd("sensory_g")]) * A
        H = np.concatenate([_np(c.h), _np(c.sensory_h)]) * A
        f = gl + G.sum(0)                                     # f_i = g_l + sum_j g_ji
        g = gl + y @ H                                        # g_i = g_l + sum_j h_ji y_j
    else:
        Wc = np.concatenate([cd("w"), cd("sensory_w")]) * A
        H = np.concatenate([_np(c.h), _np(c.sensory_h)]) * A
        sig = np.concatenate([_np(c.sigma), _np(c.sensory_sigma)])
        mu = np.concatenate([_np(c.mu), _np(c.sensory_mu)])
        S = 1.0 / (1.0 + np.exp(-sig * (y[:, None] - mu)))   # S_ji = S(sigma_ji (y_j - mu_ji))
        f = gl + (Wc * S).sum(0)
        g = gl + (H * S).sum(0)
    x_np = _np(x0[0])
    expect = x_np + 1.0 * (-1.0 / (1.0 + np.exp(-f)) * x_np + np.tanh(g) * el)
    np.testing.assert_allclose(_np(x[0, 0]), expect, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["sctrnn", "sltc"])
@pytest.mark.parametrize("constraint", ["softplus", "clamp"])
def test_saturated_cells_start_with_conductances_in_the_papers_range(name, constraint):
    """Effective conductances in (0, 1] (paper: [0, 1]); per neuron, sum_j g_ji <= 1 (U[0.001, 1] / fan-in)."""
    w = build_wiring(group("wiring", "fully"), 19, 64, 0)
    c = _net_on(name, w, constraint=constraint).cell
    with torch.no_grad():
        for p in c.positive_names:
            v = _np(c.pos(getattr(c, p)))
            assert (v > 0).all() and (v <= 1).all(), p
        g = ("g", "sensory_g") if name == "sctrnn" else ("w", "sensory_w")
        total = sum((_np(c.pos(getattr(c, p))) * _np(m)).sum(0) for p, m in zip(g, (c.mask, c.sensory_mask)))
        assert (total <= 1 + 1e-6).all()
