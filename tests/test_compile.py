"""The compiled head (synbench.perception.compiled) agrees with the eager one: outputs, gradients and a
short training run; perf.compile's rule; a compile failure falls back (auto) or stops (true).

Tolerances are rounding-error bounds, not measured gaps. Both paths evaluate the same function in
the same precision (fp32 forced, or fp64, so no CPU's bf16 path enters), in possibly different
orders (fused, frozen, re-laid-out), so each lies within the first-order forward-error bound of a
ReLU network of the exact value: |y - y*| <= gamma_N * M, gamma_N = N u / (1 - N u), N the summed
reduction lengths of every layer (a dot product of length n errs by gamma_n * sum |a_i b_i|, and
an error propagates through later layers by at most their |W|), M the *envelope*, the running bound
of :func:`_running_bound` (the rounding of each layer, |W| |a| + |b| times gamma of its length,
carried through the later layers' |W|). Two such values differ by at most twice that. Gradients
(fp64): gamma_N with N grown by the backward's reductions, times the gradient of the *envelope*
(the network with |W|, |b| on |standardised input| + |mean| / std, every ReLU passing), an upper
bound of every sum |delta| |a| the backward forms; loose, but in fp64 still 1e-6 of the gradients. The heads are tiny (24 x 32 frames) so the
compiles stay cheap.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from synbench.config import compose
from synbench.errors import UserError
from synbench.perception import compiled as comp
from synbench.perception.head import ConvHead
from synbench.perception.precision import resolve_perf
from synbench.policy import build_policy
from tests.test_train_support import tiny_overrides

SIZE = (24, 32)
LAYERS = ((8, 5, 2), (8, 3, 2), (8, 3, 1))


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "inductor"))


def _head(dtype=torch.float32, seed=0) -> ConvHead:
    torch.manual_seed(seed)
    h = ConvHead(SIZE, layers=LAYERS, k=4).to(dtype)
    with torch.no_grad():   # non-zero biases, so they enter the bound as they would after training
        for m in h.convs:
            if isinstance(m, nn.Conv2d):
                m.bias.uniform_(-0.1, 0.1)
        h.dense.bias.uniform_(-0.1, 0.1)
    return h


def _frames(b, dtype=torch.float32, seed=0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, 3, *SIZE, generator=g, dtype=torch.float64).to(dtype)


def _lengths(head: ConvHead, batch: int) -> tuple[int, int]:
    """(N forward, N forward + backward): summed reduction lengths, see the module docstring."""
    n_std = 3 * SIZE[0] * SIZE[1]                     # the moments' sums
    fwd, bwd, c = 2 * n_std, 0, 3
    for filters, kernel, _ in head.layers:
        fwd += c * kernel * kernel                   # one output: C_in k k products
        bwd += filters * kernel * kernel             # one input gradient: C_out k k products
        c = filters
    h, w = head.map_shape[1:]
    fwd += h * w                                     # per-filter dense
    bwd += head.k + batch * SIZE[0] * SIZE[1]        # dense input grad; a weight grad sums over B x positions
    return fwd, fwd + bwd


def _gamma(n: int, u: float) -> float:
    return n * u / (1 - n * u)


def _envelope(head: ConvHead, x: torch.Tensor, r: torch.Tensor | None = None):
    """The |W| network's output (B, F k) on x (fp64) and, with upstream ``r``, its weight gradients."""
    x = x.double()
    var, mean = torch.var_mean(x, dim=(1, 2, 3), correction=0, keepdim=True)
    std = var.sqrt().clamp_min(1.0 / x[0].numel() ** 0.5)
    a = ((x - mean) / std).abs() + mean.abs() / std
    weights = []
    for m in head.convs:
        if isinstance(m, nn.Conv2d):
            wt = m.weight.detach().double().abs().requires_grad_(r is not None)
            bt = m.bias.detach().double().abs().requires_grad_(r is not None)
            weights += [wt, bt]
            a = F.conv2d(a, wt, bt, m.stride, m.padding)
    dw = head.dense.weight.detach().double().abs().requires_grad_(r is not None)
    db = head.dense.bias.detach().double().abs().requires_grad_(r is not None)
    weights += [dw, db]
    b, f = a.shape[:2]
    y = torch.baddbmm(db.unsqueeze(1), a.reshape(b, f, -1).transpose(0, 1), dw).transpose(0, 1).reshape(b, -1)
    if r is None:
        return y.detach(), None
    (y * r.abs()).sum().backward()
    return y.detach(), [w.grad for w in weights]


def _gamma_prob(n: int, u: float, lam: float = 6.0) -> float:
    """Higham & Mary's probabilistic bound (SIAM J. Sci. Comput. 2019): with independent rounding
    errors a length-n dot product errs by at most lam sqrt(n) u sum |a_i b_i| with probability
    >= 1 - 2 n exp(-lam^2 / 2 ...) (lam = 6: failure below 1e-7 per sum)."""
    return lam * n ** 0.5 * u


def _moments_error(x: torch.Tensor) -> float:
    """Relative error of the standardisation, whose moments are float32 in every precision
    (synbench.perception.head.standardize): the probabilistic bound of its 2n-term sums."""
    return _gamma_prob(2 * x[0].numel(), 2.0 ** -24)


def _running_bound(head: ConvHead, x: torch.Tensor, u: float, gamma=None) -> torch.Tensor:
    """Running forward-error bound (B, F k) of one evaluation of ``head`` on x in unit roundoff u:
    E_0 = gamma_2n (|z| + |mean| / std) for the standardisation (n = C H W values per moment),
    then per layer E <- |W| * E + gamma_n (|W| * |a| + |b|) with a the exact (fp64) input of the
    layer and n its dot-product length; a ReLU is 1-Lipschitz, so E passes it unchanged."""
    _gamma = gamma or globals()["_gamma"]
    x = x.double()
    var, mean = torch.var_mean(x, dim=(1, 2, 3), correction=0, keepdim=True)
    std = var.sqrt().clamp_min(1.0 / x[0].numel() ** 0.5)
    a = (x - mean) / std
    e = _moments_error(x) * (a.abs() + mean.abs() / std)
    for m in head.convs:
        if isinstance(m, nn.Conv2d):
            w, b = m.weight.detach().double(), m.bias.detach().double()
            n = w[0].numel()
            e = F.conv2d(e, w.abs(), None, m.stride, m.padding) + _gamma(n, u) * (
                F.conv2d(a.abs(), w.abs(), None, m.stride, m.padding) + b.abs()[:, None, None])
            a = F.conv2d(a, w, b, m.stride, m.padding)
        else:
            a = torch.relu(a)
    w, b = head.dense.weight.detach().double(), head.dense.bias.detach().double()
    bsz, f = a.shape[:2]

    def dense(v, wt, bias):
        return torch.baddbmm(bias.unsqueeze(1), v.reshape(bsz, f, -1).transpose(0, 1), wt).transpose(0, 1).reshape(bsz, -1)
    layers = dense(e, w.abs(), torch.zeros_like(b)) + _gamma(w.shape[1], u) * dense(a.abs(), w.abs(), b.abs())
    return layers


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_frozen_channels_last_forward_agrees_with_eager(dtype):
    """fp32 (what a CPU without native bf16 runs) and fp64 weights: both under the float32
    analysis with Higham & Mary's probabilistic bound (the worst case is vacuous through four
    layers; an fp64 head is at least as exact, its moments being float32 too)."""
    perf = resolve_perf("fp32", "channels_last", "cpu")
    head = perf.prepare(_head(dtype)).eval()
    x = perf.prepare_input(_frames(5, dtype))
    c = comp.CompiledHead(head, perf, "inference", strict=True)
    with torch.no_grad():
        y_c = c(x)
        y_e = head(x)
    assert c.active and c.compile_s is not None
    tol = 2 * _running_bound(head, x, 2.0 ** -24, _gamma_prob)
    assert torch.all((y_c.double() - y_e.double()).abs() <= tol), float(((y_c - y_e).abs() / tol).max())

    assert float((y_e.double().abs()).max()) > 3 * float(tol.max())   # the bound is below a third of the outputs


def test_two_heads_of_one_shape_each_get_their_own_frozen_graph():
    """bench simulate builds five policies with heads of one shape in one process: each compiled
    head must run its own weights, not the first one's frozen into a shared graph."""
    perf = resolve_perf("fp32", "contiguous", "cpu")
    x = _frames(2)
    for seed in (0, 1):
        head = _head(seed=seed).eval()
        c = comp.CompiledHead(head, perf, "inference", strict=True)
        with torch.no_grad():
            y_c, y_e = c(x), head(x)
        tol = 2 * _running_bound(head, x, 2.0 ** -24, _gamma_prob)
        assert torch.all((y_c.double() - y_e.double()).abs() <= tol)


def test_training_graph_forward_and_gradients_agree_with_eager_fp64():
    perf = resolve_perf("fp32", "channels_last", "cpu")       # fp32 = no autocast; the weights are fp64
    h_e = perf.prepare(_head(torch.float64))
    h_c = perf.prepare(_head(torch.float64))
    x = perf.prepare_input(_frames(3, torch.float64))
    r = torch.randn(3, h_e.out_features, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    c = comp.CompiledHead(h_c, perf, "training", strict=True)
    y_c = c(x)
    (y_c * r).sum().backward()
    y_e = h_e(x)
    (y_e * r).sum().backward()
    n_f, n_b = _lengths(h_e, 3)
    m, grads_env = _envelope(h_e, x, r)
    u = 2.0 ** -53
    assert c.active
    eps_m = _moments_error(x)   # the float32 moments perturb every activation by this, relative
    assert torch.all((y_c - y_e).abs() <= 2 * _running_bound(h_e, x, 2.0 ** -24, _gamma_prob))
    params_e = [p for mod in h_e.convs if isinstance(mod, nn.Conv2d) for p in (mod.weight, mod.bias)]
    params_e += [h_e.dense.weight, h_e.dense.bias]
    params_c = [p for mod in h_c.convs if isinstance(mod, nn.Conv2d) for p in (mod.weight, mod.bias)]
    params_c += [h_c.dense.weight, h_c.dense.bias]
    for pe, pc, env in zip(params_e, params_c, grads_env):
        assert pc.grad is not None and pe.grad.abs().max() > 0
        # a weight gradient is bilinear in activations and deltas: a relative input error eps_m
        # moves it by <= 2 eps_m of the envelope (first order), on top of its own rounding
        tol = 2 * (_gamma(n_b, u) + 2 * eps_m) * env
        assert torch.all((pc.grad - pe.grad).abs() <= tol), float(((pc.grad - pe.grad).abs() / tol).max())



def test_short_training_run_gives_the_same_losses_compiled_and_eager(monkeypatch):
    """Four optimiser steps of synbench.training._train_step in fp64, compiled and eager. fp64 rounding
    alone (~1e-16 relative in the head) would keep the losses within 1e-8 relative: AdamW's step is
    bounded by lr per coordinate and moves by at most lr * |dg| / eps (eps 1e-8) for a gradient change
    dg. But the standardisation's moments are float32 in every precision, and inductor reduces them in
    its own order (Welford in float32; eager ATen accumulates in float64): they may differ by up to
    _moments_error(x) relative (this file's bound), ~1e-8 relative in pred, and the loss, taken on
    pred.float(), turns that into float32 rounding flips. So the tolerance adds the loss's measured
    response to that much: the eager run again with the moments scaled by (1 +- eps_m) (first order;
    seen: 4e-8 relative under ATEN_CPU_CAPABILITY=default, inductor's scalar code, against 1e-8).
    The losses themselves change by > 1e-3."""
    from synbench.perception import head as head_mod
    from synbench.training import _train_step

    cfg = compose(tiny_overrides("/nonexistent"))
    standardize = head_mod.standardize

    def run(name, eps_m=0.0):
        def moved(x):   # (x - mean (1 + e)) / (std (1 + e)), from the real standardisation
            var, mean = torch.var_mean(x.double(), dim=tuple(range(1, x.dim())), correction=0, keepdim=True)
            std = var.sqrt().clamp_min(1.0 / x[0].numel() ** 0.5)
            return (standardize(x) - (eps_m * mean / std).to(x.dtype)) / (1 + eps_m)
        monkeypatch.setattr(head_mod, "standardize", moved if eps_m else standardize)
        pol = build_policy(cfg, SIZE).double()
        if name == "compiled":
            pol.compile_head("training", strict=True)
        params = [p for p in pol.parameters() if p.requires_grad]
        opt = torch.optim.AdamW(params, lr=1e-3, weight_decay=1e-6)
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 1.0)
        rng = np.random.default_rng(0)
        out = []
        for b in range(4):
            x = torch.from_numpy(rng.random((2, 4, 3, *SIZE)))
            y = torch.from_numpy(rng.normal(0, 1, (2, 4)))
            out.append(_train_step(pol, opt, sched, params, x, y, 1.0, 10.0, 0, b, None))
        if name == "compiled":
            assert pol.compiled.active
        monkeypatch.setattr(head_mod, "standardize", standardize)
        return np.array(out)

    eager, compiled = run("eager"), run("compiled")
    eps_m = _moments_error(torch.empty(1, 3, *SIZE))
    moved = [run("eager", e) for e in (eps_m, -eps_m)]
    tol = 1e-8 * np.abs(eager) + np.max([np.abs(m - eager) for m in moved], axis=0)
    assert np.all(np.abs(compiled - eager) <= tol), (compiled - eager, tol)
    assert np.all(tol < 1e-4 * np.abs(eager))       # a bound, not a blank cheque: far below a real change
    assert np.abs(np.diff(eager)).max() > 1e-3 * np.abs(eager).max()


def test_auto_rule_and_mode_parsing():
    cfg = compose(["perf.compile=auto", "perf.auto_min_frames=1000"])
    assert comp.decide(cfg, 999)[0] is False and comp.decide(cfg, 1000)[0] is True
    assert "perf.auto_min_frames=1000" in comp.decide(cfg, 5)[1]
    assert comp.decide(compose(["perf.compile=false"]), 10 ** 9)[0] is False
    assert comp.decide(compose(["perf.compile=true"]), 0)[0] is True
    assert comp.compile_mode({"perf": {"compile": True}}) == "true"
    with pytest.raises(UserError, match="perf.compile"):
        comp.compile_mode({"perf": {"compile": "sometimes"}})


def test_smoke_preset_never_compiles_unless_asked():
    assert comp.compile_mode(compose(["experiment=smoke"])) == "false"
    assert comp.compile_mode(compose(["experiment=smoke", "perf.compile=true"])) == "true"


def test_closed_loop_frames_and_default_preset_compiles(monkeypatch):
    from synbench.sim.closedloop import closed_loop_frames
    monkeypatch.delenv("SYNBENCH_COMPILE", raising=False)
    cfg = compose(["experiment=default"])
    assert closed_loop_frames(cfg) == 2 * 3 * 20 * 200     # seasons x noise levels x episodes x (20 s / 0.1 s)
    assert comp.compile_mode(cfg) == "auto" and comp.decide(cfg, closed_loop_frames(cfg))[0]


def _broken_compile(monkeypatch):
    def fake(fn, **kw):
        def run(*a, **k):
            raise RuntimeError("inductor exploded\nsecond line")
        return run
    monkeypatch.setattr(torch, "compile", fake)


def test_compile_failure_falls_back_to_eager_with_one_warning(monkeypatch, capsys):
    _broken_compile(monkeypatch)
    perf = resolve_perf("fp32", "contiguous", "cpu")
    head = _head().eval()
    c = comp.CompiledHead(head, perf, "inference", strict=False)
    x = _frames(2)
    with torch.no_grad():
        y1, y2 = c(x), c(x)
        ref = head(x)
    assert torch.equal(y1, ref) and torch.equal(y2, ref) and not c.active
    err = capsys.readouterr().err
    assert err.count("warning") == 1 and "inductor exploded" in err and "second line" not in err


def test_compile_failure_with_compile_true_is_a_user_error(monkeypatch):
    _broken_compile(monkeypatch)
    c = comp.CompiledHead(_head(), resolve_perf("fp32", "contiguous", "cpu"), "inference", strict=True)
    with pytest.raises(UserError, match="perf.compile=true.*inductor exploded"):
        with torch.no_grad():
            c(_frames(2))


def test_wrong_frame_size_still_names_both_sizes():
    c = comp.CompiledHead(_head(), resolve_perf("fp32", "contiguous", "cpu"), "inference", strict=True)
    with pytest.raises(ValueError, match=r"\(20, 32\).*\(24, 32\)"):
        with torch.no_grad():
            c(torch.rand(1, 3, 20, 32))


def test_cache_dir_precedence(monkeypatch, tmp_path):
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", str(tmp_path / "env"))
    assert comp.cache_dir({"perf": {"cache_dir": str(tmp_path / "cfg")}}) == tmp_path / "cfg"
    assert comp.cache_dir({"perf": {}}) == tmp_path / "env"
    monkeypatch.delenv("TORCHINDUCTOR_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert comp.cache_dir(None) == tmp_path / "xdg" / "synbench" / "inductor"


def test_drive_parts_add_up_and_group_views_share_the_compiled_head():
    from synbench.policy import Policy
    from synbench.sim.closedloop import PARTS, drive

    class World:   # a straight road that never ends: observe / step / state
        def __init__(self, n):
            self.n, self.t = n, 0

        def observe(self):
            return np.full((self.n, *SIZE, 3), 128, np.uint8)

        def step(self, kappa):
            self.t += 1

        def state(self):
            z = np.zeros(self.n)
            return {"t": z + self.t, "x": z, "y": z, "yaw": z, "lateral_offset": z, "heading_error": z,
                    "road_curvature": z, "crashed": np.zeros(self.n, bool), "distance": z}

    pol = build_policy(compose(tiny_overrides("/nonexistent")), SIZE).eval()
    view = pol.for_group(None, 0, 2)
    assert isinstance(view, Policy) and view.head is pol.head and view.compiled is pol.compiled
    parts = {}
    ro = drive(World(4), pol, [0.0, 0.1], 2, 5, 0.1, 0, "cpu", parts)
    assert ro.kappa_pred.shape == (5, 4) and parts["steps"] == 5
    for k in ("render", "input", "head", "cell", "vehicle"):
        assert parts[k] > 0
    assert abs(sum(parts.get(k, 0.0) for k in PARTS) - parts["loop"]) < 1e-9 and parts["protocol"] >= 0
    assert pol.timer is None
    ro2 = drive(World(4), pol, [0.0, 0.1], 2, 5, 0.1, 0, "cpu")   # timing off: the same numbers
    np.testing.assert_array_equal(ro.kappa_pred, ro2.kappa_pred)
