"""The policy's output reaches the labels' tails from the first step, for every cell and any curvature range.

Before this, the output map started at w = std, b = mean of the labels while the motor neuron's state
is bounded (LTC: the hull of its reversal potentials; CT-RNN: +-tau), so no network could command the
sharp curves of the test roads. Here: the state bounds of synbench.neurons.bounds are real invariants
(states driven hard stay inside them), and after init_output_map the bound maps onto an output range
that contains the [0.5 %, 99.5 %] label quantiles of roadsim and of a recording with 10x the range.
"""
import numpy as np
import pytest
import torch

from synbench.config import compose
from synbench.neurons.bounds import state_bound
from synbench.policy import build_policy
from synbench.roadsim import make_roads
from synbench.training import init_output_map

CELLS = ["ltc", "ctrnn", "sltc", "sctrnn", "eec", "mixed", "cfc", "lstm", "lrc"]
SIZE = (48, 128)


def roadsim_labels() -> np.ndarray:
    """Curvature x 1000 (1/km) along 20 default roadsim training roads, every 0.5 m."""
    rc = compose([]).roadsim
    ks = [r.curvature(np.arange(0.0, r.length, 0.5)) for r in make_roads(rc, "train", 20, seed=0)]
    return 1000.0 * np.concatenate(ks)


def reachable(policy) -> tuple[float, float]:
    """The output range (scaled labels) that the motor state's bound maps to."""
    lo, hi = state_bound(policy.net)
    w, b = float(policy.net.output_w.detach()[0]), float(policy.net.output_b.detach()[0])
    ends = sorted([w * lo[0] + b, w * hi[0] + b])
    s, c = float(policy.label_spread), float(policy.label_center)
    return ends[0] * s + c, ends[1] * s + c


@pytest.mark.parametrize("model", CELLS)
@pytest.mark.parametrize("scale", [1.0, 10.0])
def test_label_tails_are_reachable_at_init(model, scale):
    labels = scale * roadsim_labels()
    assert np.abs(labels).max() >= scale * 16.0            # the sharp curves are in the labels
    policy = build_policy(compose([f"model={model}", "seed=3"]), SIZE)
    init_output_map(policy, labels, "range", fill=0.5)
    q_lo, q_hi = np.quantile(labels, [0.005, 0.995])
    r_lo, r_hi = reachable(policy)
    assert r_lo <= q_lo and q_hi <= r_hi, f"{model}: reachable [{r_lo:.2f}, {r_hi:.2f}] misses [{q_lo:.2f}, {q_hi:.2f}]"
    # fill = 0.5: the quantile range is half of the reachable one, centred on it
    assert (r_hi - r_lo) == pytest.approx(2 * (q_hi - q_lo), rel=1e-5)


@pytest.mark.parametrize("model", ["ltc", "ctrnn", "sltc", "sctrnn", "cfc", "lstm", "lrc",
                                   "lrc model.elastance=symmetric model.update=hybrid model.elastance=asymmetric",
                                   "lrc model.forget_gate=false model.elastance=asymmetric model.elapsed_time=1.6"])
def test_state_bounds_are_invariants(model):
    """Drive the network with large random inputs: every state stays inside its bound."""
    torch.manual_seed(0)
    name, *extra = model.split()
    policy = build_policy(compose([f"model={name}", "seed=1", *extra]), SIZE)
    net = policy.net
    lo, hi = state_bound(net)
    with torch.no_grad():
        u = 5.0 * torch.randn(16, 60, net.sensory)
        _, x, _ = net(u)
    x = x.double().numpy()
    assert np.all(x >= lo - 1e-6) and np.all(x <= hi + 1e-6), f"{model}: states leave their bound"


@pytest.mark.parametrize("start", [0.25, 0.5, -0.9])
def test_an_off_centre_start_state_predicts_the_centre_and_still_reaches_the_tails(start):
    """A motor state pinned off-centre at init (fully-connected LTC: +0.25..+0.5) maps to the labels'
    centre, and both quantile tails stay reachable (margin 1 / fill on the nearer side)."""
    labels = roadsim_labels()
    policy = build_policy(compose(["model=ltc", "wiring=fully", "seed=3"]), SIZE)
    init_output_map(policy, labels, "range", fill=0.5, motor_start=start)
    w, b = float(policy.net.output_w.detach()[0]), float(policy.net.output_b.detach()[0])
    assert w * start + b == pytest.approx(0.0, abs=1e-6)                  # first output: the centre c
    q_lo, q_hi = np.quantile(labels, [0.005, 0.995])
    r_lo, r_hi = reachable(policy)
    assert r_lo <= q_lo and q_hi <= r_hi


def test_the_old_std_init_cannot_reach_the_tails():
    """The defect this fixes: w = std, b = mean leaves the roadsim curvature tails out of reach for LTC NCP-19."""
    labels = roadsim_labels()
    policy = build_policy(compose(["model=ltc", "seed=0"]), SIZE)
    init_output_map(policy, labels, "std")
    r_lo, r_hi = reachable(policy)
    q_lo, q_hi = np.quantile(labels, [0.005, 0.995])
    assert r_lo > q_lo or r_hi < q_hi


def test_step_returns_curvature_in_1_per_m():
    policy = build_policy(compose(["model=ctrnn", "seed=0"]), SIZE).eval()
    init_output_map(policy, roadsim_labels(), "range")
    frames = np.random.default_rng(0).integers(0, 255, (2, *SIZE, 3), dtype=np.uint8)
    policy.reset(2)
    kappa, _ = policy.step(frames)
    with torch.no_grad():
        y, _ = policy.forward_sequence(torch.from_numpy(frames).permute(0, 3, 1, 2)[:, None].float() / 255.0)
    np.testing.assert_allclose(kappa, y[:, 0].double().numpy() / 1000.0, rtol=1e-5)

