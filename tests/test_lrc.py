"""The LRC cell (synbench.neurons.lrc) against a numpy reference written from its equations (docs/science.md §1.3),
every variant; its gradients (gradcheck); an NCP wiring's absent synapses get exactly zero gradient."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from synbench.config import compose
from synbench.errors import UserError
from synbench.neurons import build_network

VARIANTS = [dict(zip(("elastance", "forget_gate", "update", "ode_unfolds"), v)) for v in
            itertools.product(("interp", "asymmetric", "symmetric"), (True, False), ("explicit", "hybrid"), (1, 3))
            if not (v[2] == "hybrid" and not v[1])]


def _net(variant: dict, wiring: str = "ncp", size: int = 19, sensory: int = 6, seed: int = 0, fast: bool = True):
    c = compose(["model=lrc", f"wiring={wiring}", f"model.fast={str(fast).lower()}"]
                + [f"model.{k}={str(v).lower()}" for k, v in variant.items()])
    return build_network(c.model, c.wiring, size=size, sensory_size=sensory, output_size=1, seed=seed).double()


def _moved(net):
    """net with every parameter moved off its init, so that no term is trivially 0 or 1."""
    with torch.no_grad():
        for p in net.cell.parameters():
            p.add_(0.3 * torch.rand_like(p, generator=torch.Generator().manual_seed(p.numel())))
    return net


def _sig(z):
    return 1.0 / (1.0 + np.exp(-z))


def reference(net, u: np.ndarray) -> np.ndarray:
    """States (B, T, m) from the equations, one loop per neuron pair, float64, from the cell's parameters."""
    c = net.cell
    P = {k: v.detach().numpy().astype(np.float64) for k, v in c.named_parameters()}
    mask, smask = c.mask.numpy(), c.sensory_mask.numpy()
    m, n = c.neurons, c.sensory
    B, T, _ = u.shape
    dt = net.elapsed / c.unfolds
    x = u * net.input_w.detach().numpy() + net.input_b.detach().numpy()        # x~ (B, T, n)
    v = np.zeros((B, m))
    out = np.zeros((B, T, m))
    for t in range(T):
        xt = x[:, t]
        hs, ws = np.zeros((B, m)), np.zeros((B, m))
        for k in range(n):
            for i in range(m):
                if smask[k, i]:
                    s = _sig(P["sensory_sigma"][k, i] * (xt[:, k] - P["sensory_mu"][k, i]))
                    hs[:, i] += P["sensory_h"][k, i] * s
                    if c.forget_gate:
                        ws[:, i] += P["sensory_w"][k, i] * s
        for _ in range(c.unfolds):
            if c.elastance == "interp":
                eps = np.full((B, m), dt)
            else:
                emask = np.concatenate([smask, mask])
                z = np.concatenate([xt, v], axis=1) @ (P["elastance_w"] * emask) + P["elastance_b"]
                eps = _sig(z) * dt if c.elastance == "asymmetric" else \
                    (_sig(z + P["delta"]) - _sig(z - P["delta"])) * dt
            g = P["gleak"] + hs
            f = P["gleak"] + ws
            for j in range(m):
                for i in range(m):
                    if mask[j, i]:
                        r = _sig(P["sigma"][j, i] * (v[:, j] - P["mu"][j, i]))
                        g[:, i] += P["h"][j, i] * r
                        if c.forget_gate:
                            f[:, i] += P["w"][j, i] * r
            drive = P["vleak"] * np.tanh(g)
            decay = _sig(f) if c.forget_gate else P["tau"]
            v = (v + eps * drive) / (1 + eps * decay) if c.update_rule == "hybrid" else v + eps * (drive - decay * v)
        out[:, t] = v
    return out


@pytest.mark.parametrize("fast", [True, False], ids=["kernel", "torch"])
@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: "-".join(str(x) for x in v.values()))
def test_every_variant_equals_the_numpy_reference(variant, fast):
    net = _moved(_net(variant, seed=2, fast=fast))
    u = np.random.default_rng(1).normal(0.0, 1.5, (3, 5, net.sensory))
    _, x, _ = net(torch.from_numpy(u))
    np.testing.assert_allclose(x.detach().numpy(), reference(net, u), rtol=0, atol=1e-9)


def test_a_hand_computed_step_with_one_neuron():
    """One neuron, one input, fully connected (a self-synapse), interp elastance, one unfold of dt' = 1, from
    v0 = 0: v1 = v_l tanh(g), g from r = S(sigma (0 - mu)) and s = S(sigma^s (u - mu^s)), by hand."""
    net = _net({"elastance": "interp", "forget_gate": True, "update": "explicit", "ode_unfolds": 1,
                "elapsed_time": 1.0}, wiring="fully", size=1, sensory=1)
    c = net.cell
    with torch.no_grad():
        for name, val in (("gleak", 0.5), ("vleak", 0.2), ("sigma", 4.0), ("mu", 0.5), ("h", 0.8), ("w", 0.6),
                          ("sensory_sigma", 3.0), ("sensory_mu", 0.4), ("sensory_h", -0.7), ("sensory_w", 0.9)):
            getattr(c, name).fill_(val)
    assert bool(c.mask[0, 0]) and bool(c.sensory_mask[0, 0])      # fully connected: the self-synapse is there
    u = 1.0
    s = 1 / (1 + np.exp(-3.0 * (u - 0.4)))
    r = 1 / (1 + np.exp(-4.0 * (0.0 - 0.5)))
    g = 0.5 + 0.8 * r - 0.7 * s
    f = 0.5 + 0.6 * r + 0.9 * s
    want = 0.0 + 1.0 * (0.2 * np.tanh(g) - (1 / (1 + np.exp(-f))) * 0.0)
    _, x, _ = net(torch.tensor([[[u]]], dtype=torch.float64))
    assert float(x.detach()[0, 0, 0]) == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize("variant", [VARIANTS[0], {"elastance": "symmetric", "forget_gate": True, "update": "hybrid",
                                                   "ode_unfolds": 2},
                                     {"elastance": "asymmetric", "forget_gate": False, "update": "explicit",
                                      "ode_unfolds": 1}], ids=["interp", "symmetric-hybrid", "asymmetric-tau"])
def test_gradients_are_exact(variant):
    """gradcheck of the fused kernel's analytic backward (the torch path's autograd equals it: the test above)."""
    net = _net(variant, sensory=3, seed=4)
    u = torch.randn(1, 2, 3, dtype=torch.float64, requires_grad=True)
    names = [n for n, _ in net.cell.named_parameters()]
    params = [p for _, p in net.cell.named_parameters()]

    def f(u, *ps):
        return torch.func.functional_call(net, {f"cell.{n}": p for n, p in zip(names, ps)}, (u,))[1]

    assert torch.autograd.gradcheck(f, (u, *[p.detach().clone().requires_grad_(True) for p in params]))


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: "-".join(str(x) for x in v.values()))
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["f32", "f64"])
def test_the_kernel_equals_the_torch_path_forward_and_backward(variant, dtype):
    """The fused kernel (synbench.neurons.fast_lrc) against the torch path: states and every gradient."""
    nets = [_moved(_net(variant, seed=3, fast=fast)).to(dtype) for fast in (True, False)]
    u = torch.from_numpy(np.random.default_rng(2).normal(0.0, 1.5, (4, 6, 6))).to(dtype)
    tol = dict(rtol=2e-4, atol=2e-5) if dtype == torch.float32 else dict(rtol=1e-10, atol=1e-12)
    outs = []
    for net in nets:
        uu = u.clone().requires_grad_(True)
        y, x, _ = net(uu)
        ((x * torch.linspace(-1, 1, x.shape[-1], dtype=dtype)).sum() + (y ** 2).sum()).backward()
        outs.append((x.detach(), uu.grad, {n: p.grad for n, p in net.named_parameters()}))
    (xa, ga, pa), (xb, gb, pb) = outs
    torch.testing.assert_close(xa, xb, **tol)
    torch.testing.assert_close(ga, gb, **tol)
    assert pa.keys() == pb.keys()
    for name in pa:
        torch.testing.assert_close(pa[name], pb[name], **tol, msg=name)
    with torch.no_grad():                      # the closed loop's step: no autograd, the same states
        torch.testing.assert_close(nets[0](u)[1], xb, **tol)


@pytest.mark.parametrize("fast", [True, False], ids=["kernel", "torch"])
def test_absent_synapses_get_exactly_zero_gradient(fast):
    net = _net({"elastance": "symmetric", "forget_gate": True, "update": "explicit", "ode_unfolds": 2}, sensory=8,
               fast=fast)
    c = net.cell
    y, _, _ = net(torch.randn(4, 6, 8, dtype=torch.float64))
    (y ** 2).sum().backward()
    assert (c.mask == 0).any() and (c.sensory_mask == 0).any()
    for name, mask in (("h", c.mask), ("w", c.mask), ("sigma", c.mask), ("mu", c.mask), ("sensory_h", c.sensory_mask),
                       ("sensory_w", c.sensory_mask), ("sensory_sigma", c.sensory_mask),
                       ("sensory_mu", c.sensory_mask), ("elastance_w", c.elastance_mask)):
        grad = getattr(c, name).grad
        assert torch.all(grad[mask == 0] == 0), name
        assert torch.any(grad[mask > 0] != 0), name


def test_counts_and_refusals():
    net = _net({"elastance": "symmetric", "forget_gate": True, "update": "explicit", "ode_unfolds": 1})
    k = net.counts()
    assert k["params"] == 5 * k["synapses"] + 4 * k["neurons"]     # sigma mu h w W_e; g_l v_l b_e delta
    assert _net({"elastance": "interp", "forget_gate": False, "update": "explicit", "ode_unfolds": 1}).counts()["params"] \
        == 3 * k["synapses"] + 3 * k["neurons"]                     # sigma mu h; g_l v_l tau
    with pytest.raises(UserError, match="model.update=hybrid needs model.forget_gate=true"):
        _net({"elastance": "interp", "forget_gate": False, "update": "hybrid", "ode_unfolds": 1})


@pytest.mark.parametrize("fast", [True, False], ids=["kernel", "torch"])
def test_a_frame_reaches_the_ncp_motor_within_the_frame_at_the_default_unfolds(fast):
    """Decision D39: the NCP's motor neuron is three synapses from the sensors (sensory -> inter -> command ->
    motor) and one LRC step moves a signal one synapse, so at the default 3 unfolds a frame's input moves the
    motor's state in that frame; at the authors' 1 unfold a frame a frame's input first reaches it 2 frames later."""
    default = compose(["model=lrc"]).model
    assert default.ode_unfolds == 3 and default.elapsed_time / default.ode_unfolds == 1.0
    for unfolds, first in ((3, 0), (1, 2)):
        c = compose(["model=lrc", "wiring=ncp", f"model.fast={str(fast).lower()}", f"model.ode_unfolds={unfolds}",
                     f"model.elapsed_time={unfolds}.0"])
        net = build_network(c.model, c.wiring, size=19, sensory_size=6, output_size=1, seed=0).double()
        u = torch.randn(2, 4, 6, dtype=torch.float64, requires_grad=True)
        _, x, _ = net(u)
        lag = [bool(torch.autograd.grad(x[:, t, 0].sum(), u, retain_graph=True)[0][:, 0].abs().max() > 0)
               for t in range(4)]
        assert lag.index(True) == first, (unfolds, lag)
