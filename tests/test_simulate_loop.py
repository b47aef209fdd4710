"""The batched closed loop and the simulate stage, driven on a fake world by a fake policy.

The fake world integrates exact circular arcs, so a constant curvature command crashes at a step
known in closed form; the fake policy reads the road curvature from its "frame" and adds the noise
of its per-episode generator, so the same noise stream across noise levels is checkable.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import torch

from synbench.config import compose
from synbench.errors import UserError
from synbench.perception.noise import StepNoise, add_noise, episode_generator
from synbench.sim.closedloop import drive, episode_rows
from synbench.sim.spec import WorldSpec
from synbench.sim.worlds import WORLDS

V, DT = 10.0, 0.1


class FakeWorld:
    """N cars on a straight road along +x; frames (N,1,1,1) float carry the road curvature profile."""

    def __init__(self, n, width=100.0):
        self.n, self.width = n, width
        self.x, self.y, self.yaw = np.zeros(n), np.zeros(n), np.zeros(n)
        self.t, self.dist = 0.0, np.zeros(n)
        self.crashed = np.zeros(n, bool)

    def road_kappa(self):
        return 0.01 * np.sin(self.x / 15.0)   # what the policy "sees" (a made-up profile)

    def observe(self):
        return self.road_kappa().reshape(-1, 1, 1, 1)

    def step(self, kappa):
        d = V * DT
        k = np.asarray(kappa, float)
        th = self.yaw + k * d
        small = np.abs(k) < 1e-12
        ks = np.where(small, 1.0, k)
        self.x = self.x + np.where(small, d * np.cos(self.yaw), (np.sin(th) - np.sin(self.yaw)) / ks)
        self.y = self.y + np.where(small, d * np.sin(self.yaw), -(np.cos(th) - np.cos(self.yaw)) / ks)
        self.yaw = th
        self.t += DT
        self.dist += d
        self.crashed |= (np.abs(self.y) > self.width / 2) | (np.abs(self.yaw) > math.pi / 10)

    def state(self):
        return {"t": np.full(self.n, self.t), "x": self.x.copy(), "y": self.y.copy(), "yaw": self.yaw.copy(),
                "lateral_offset": self.y.copy(), "heading_error": self.yaw.copy(),
                "road_curvature": self.road_kappa(), "crashed": self.crashed.copy(), "distance": self.dist.copy()}


class FakeNet:
    layers = {"inter": [0, 1], "motor": [2]}
    neurons = 3


class FakePolicy:
    """kappa = bias + (frame if follow) + noise_std * N(0,1) from the row's generator; x = [frame, 0.5, -2 frame]."""
    input_size = (1, 1)
    net = FakeNet()
    neurons = [("x_0", "inter"), ("x_1", "inter"), ("x_2", "motor")]

    def __init__(self, bias=0.0, follow=True):
        self.bias, self.follow = bias, follow

    def reset(self, b):
        self.b = b

    def step(self, frames, noise_std=0.0, generators=None):
        f = np.asarray(frames, float).reshape(-1)
        assert f.size == self.b
        if noise_std == 0:
            eps = np.zeros_like(f)
        elif isinstance(generators, StepNoise):     # drive()'s: one draw per step, shared by the noise groups
            eps = generators.draw(torch.zeros(f.size, 1)).numpy()[:, 0].astype(float)
        else:
            eps = np.array([torch.randn(1, generator=g).item() for g in generators])
        x = np.stack([f, np.full_like(f, 0.5), -2 * f], 1).astype(np.float32)
        return self.bias + self.follow * f + noise_std * eps, x


def test_constant_command_crashes_at_the_analytic_step():
    c, e = 0.02, 3
    ro = drive(FakeWorld(e), FakePolicy(bias=c, follow=False), [0.0], e, 200, DT, seed=0)
    # heading after k steps = k c V DT; the crash step is the first k with k c V DT > pi/10
    k_crash = math.floor((math.pi / 10) / (c * V * DT)) + 1
    assert (ro.crash_step == k_crash - 1).all()
    steps, eps = episode_rows(ro, "summer", [0.0], e, 0, FakeNet.layers)
    assert (eps["steps"] == k_crash).all() and eps["crashed"].all()
    assert eps["distance_m"].tolist() == pytest.approx([k_crash * V * DT] * e)
    ep0 = steps[steps["episode"] == 0]
    assert ep0["crashed"].tolist() == [False] * (k_crash - 1) + [True]
    assert ep0["t"].to_numpy() == pytest.approx(np.arange(k_crash) * DT)


def test_groups_share_spawns_and_noise_streams_and_metrics_follow():
    e, levels = 4, [0.0, 0.1, 0.2]
    ro = drive(FakeWorld(e * 3, width=1e9), FakePolicy(), [0.0, 1e-3, 2e-3], e, 30, DT, seed=7)
    # the road the clean car sees is the same at t=0 for all groups; the noise of episode j at 2e-3
    # is exactly twice its noise at 1e-3 (same per-episode stream, the level only scales it)
    n1 = ro.kappa_pred[0, e:2 * e] - ro.fields["road_curvature"][0, e:2 * e]
    n2 = ro.kappa_pred[0, 2 * e:] - ro.fields["road_curvature"][0, 2 * e:]
    np.testing.assert_allclose(n2, 2 * n1, rtol=1e-12)
    assert np.all(np.abs(n1) > 0) and len(set(np.round(n1, 12))) == e     # episodes get different streams
    steps, eps = episode_rows(ro, "winter", levels, e, 7, FakeNet.layers)
    clean = eps[eps["noise"] == 0.0]
    assert (clean["similarity"] == 1.0).all() and (clean["position_gap_m"] == 0.0).all()
    noisy = eps[eps["noise"] > 0]
    assert (noisy["similarity"] < 1.0).all() and (noisy["position_gap_m"] > 0).all()
    # neurons: x_0 = curvature seen, x_2 = -2 x_0 (|corr| 1), x_1 constant (0): mean 2/3, inter 1/2, motor 1
    assert clean["activity_corr"].tolist() == pytest.approx([2 / 3] * e, abs=1e-5)
    assert clean["activity_corr_inter"].tolist() == pytest.approx([0.5] * e, abs=1e-5)
    assert clean["activity_corr_motor"].tolist() == pytest.approx([1.0] * e, abs=1e-5)
    assert not eps["crashed"].any() and (eps["steps"] == 30).all()
    assert list(steps.columns[:12]) == ["season", "noise", "episode", "t", "x", "y", "yaw", "lateral_offset",
                                        "heading_error", "kappa_pred", "kappa_road", "crashed"]
    assert [c for c in steps.columns if c.startswith("x_")] == ["x_0", "x_1", "x_2"]
    assert len(steps) == 3 * e * 30


_RUNS: dict = {}


@WORLDS.register("fake-test")
def _fake_worlds(cfg, input_size, noise_levels):
    e = int(cfg.simulate.episodes)
    for season in cfg.simulate.seasons:
        yield WorldSpec(str(season), FakeWorld(e * len(noise_levels), width=float(_RUNS.get("width", 1e9))), e,
                        int(cfg.simulate.steps), DT)


def test_stage_writes_the_three_tables_figures_and_refuses_overwrite(root, monkeypatch):
    import synbench.policy
    from synbench.io import read_parquet
    from synbench.stages import simulate

    monkeypatch.setattr(synbench.policy, "load_policy", lambda path, device="cpu": FakePolicy(bias=0.0))
    ov = [f"root={root}", "sim.name=fake-test", "simulate.episodes=5", "simulate.steps=25", "device=cpu",
          "simulate.noise_levels=[0.0,0.001]", "simulate.figure_neuron=0"]
    summary = simulate.run(compose(ov))
    out = root / "runs" / "ltc-ncp19-s0" / "simulate"
    eps = read_parquet(out / "episodes.parquet")
    conds = read_parquet(out / "conditions.parquet")
    assert list(eps.columns) == ["season", "noise", "episode", "crashed", "steps", "time_s", "distance_m",
                                 "lipschitz", "lipschitz_warm", "offset_rms_m", "similarity", "position_gap_m", "activity_corr",
                                 "activity_corr_inter", "activity_corr_motor", "seed"]
    assert list(conds.columns) == ["season", "noise", "episodes", "crashes", "crash_rate", "wilson_lo", "wilson_hi",
                                   "lipschitz_mean", "lipschitz_std", "lipschitz_warm_mean", "lipschitz_warm_std",
                                   "offset_rms_m_mean", "offset_rms_m_std", "similarity_mean", "similarity_std",
                                   "activity_corr_mean", "activity_corr_std"]
    assert len(conds) == 4 and (conds["episodes"] == 5).all() and (conds["crashes"] == 0).all()
    assert len(read_parquet(out / "steps.parquet")) == 2 * 2 * 5 * 25
    assert (out / "crash_likelihood.png").stat().st_size > 1000 and (out / "activity.png").exists()
    assert [c["season"] for c in summary["conditions"]] == ["summer", "summer", "winter", "winter"]
    assert summary["episodes"] == 20
    with pytest.raises(UserError, match="overwrite"):
        simulate.run(compose(ov))


def test_stage_rejects_bad_noise_settings(root, monkeypatch):
    import synbench.policy
    from synbench.stages import simulate

    monkeypatch.setattr(synbench.policy, "load_policy", lambda path, device="cpu": FakePolicy())
    base = [f"root={root}", "sim.name=fake-test", "simulate.episodes=2", "simulate.steps=3", "device=cpu"]
    with pytest.raises(UserError, match="noise_parameter"):
        simulate.run(compose(base + ["simulate.noise_parameter=var"]))
    with pytest.raises(UserError, match="noise_levels"):
        simulate.run(compose(base + ["simulate.noise_levels=[0.1,0.1]"]))
    with pytest.raises(UserError, match="figure_neuron=3: the policy has neurons 0..2"):
        simulate.run(compose(base + ["simulate.figure_neuron=3"]))
    assert not (root / "runs" / "ltc-ncp19-s0" / "simulate").exists()      # refused before writing anything
    # an episode the run does not have: the figure is skipped with a warning, the tables are written
    simulate.run(compose(base + ["simulate.figure_episode=9"]))
    assert not (root / "runs" / "ltc-ncp19-s0" / "simulate" / "activity.png").exists()
    assert (root / "runs" / "ltc-ncp19-s0" / "simulate" / "episodes.parquet").exists()


def test_cli_without_a_checkpoint_is_one_line_exit_2(cli, root):
    r = cli("simulate", "experiment=smoke", f"root={root}")
    assert r.returncode == 2
    assert r.stderr.strip().startswith("error: ") and "checkpoint" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (root / "runs" / "ltc-ncp19-s0" / "simulate").exists()


def test_lipschitz_warmup_drops_the_first_steps():
    class Kick(FakePolicy):
        """kappa jumps by 0.05 at the first step only, then ramps by 1e-4 per step."""
        def reset(self, b):
            super().reset(b)
            self.k = 0

        def step(self, frames, noise_std=0.0, generators=None):
            kap, x = super().step(frames)
            self.k += 1
            return np.full(self.b, 0.05 * (self.k > 1) + 1e-4 * self.k), x

    ro = drive(FakeWorld(2), Kick(follow=False), [0.0], 2, 10, DT, seed=0)
    _, e = episode_rows(ro, "summer", [0.0], 2, 0, lipschitz_warmup=1)
    assert e["lipschitz"].tolist() == pytest.approx([(0.05 + 1e-4) / DT] * 2)     # whole episode
    assert e["lipschitz_warm"].tolist() == pytest.approx([1e-4 / DT] * 2)         # after the first step
    _, none = episode_rows(ro, "summer", [0.0], 2, 0)
    assert none["lipschitz_warm"].tolist() == none["lipschitz"].tolist()


def test_offset_rms_is_the_lane_offset_of_a_constant_arc():
    """A constant command k from the lane centre of a straight road: y(t) = (1 - cos(k V t)) / k at the
    start of each step, so the episode's RMS is known in closed form."""
    k = 0.002
    ro = drive(FakeWorld(2), FakePolicy(bias=k, follow=False), [0.0], 2, 30, DT, seed=0)
    _, e = episode_rows(ro, "summer", [0.0], 2, 0)
    y = (1 - np.cos(k * V * DT * np.arange(30))) / k
    assert e["offset_rms_m"].tolist() == pytest.approx([np.sqrt(np.mean(y ** 2))] * 2, rel=1e-9)


def test_shared_step_noise_equals_one_generator_per_group_and_episode():
    """drive() draws each step's noise once for all groups: the numbers one stream per (group, episode),
    seeded by (seed, episode), gives every group; each group scales it by its own std."""
    x = torch.rand(3, 3, 4, 5)
    shared = StepNoise(7, 3)
    own = {std: [episode_generator(7, e) for e in range(3)] for std in (0.1, 0.2)}
    for _ in range(3):
        shared.next_step()
        for std, gens in own.items():
            assert torch.equal(add_noise(x.clone(), std, shared), add_noise(x.clone(), std, gens))
    with pytest.raises(ValueError, match="same step"):
        shared.draw(torch.zeros(2, 3, 4, 5))


@pytest.mark.parametrize("std", [0.0, 0.05, 0.3])
def test_fused_noisy_frames_equal_the_torch_path_bit_for_bit(std):
    """Policy.step's one-pass uint8 -> noisy float frames equals frames_to_tensor + add_noise exactly,
    for shared step noise and per-row streams, at clipping levels too, and keeps the channels-last layout."""
    from synbench.perception.head import frames_to_tensor
    from synbench.perception.noise import noisy_frames

    frames = np.random.default_rng(3).integers(0, 256, (5, 7, 9, 3), dtype=np.uint8)
    frames[0] = 0
    frames[1] = 255                                  # noise pushes these past both clip bounds
    shared, ref_shared = StepNoise(2, 5), StepNoise(2, 5)
    for gens, ref_gens in ((shared, ref_shared),
                           ([episode_generator(4, e) for e in range(5)], [episode_generator(4, e) for e in range(5)])):
        got = noisy_frames(frames, std, gens)
        ref = add_noise(frames_to_tensor(frames), std, ref_gens)
        assert torch.equal(got, ref) and got.dtype == torch.float32
        assert got.stride() == ref.stride() == (7 * 9 * 3, 1, 9 * 3, 3)
        if std == 0.3:
            assert (got == 0).any() and (got == 1).any() and ((got > 0) & (got < 1)).any()


def test_a_policy_that_commands_nan_is_named_with_the_step_and_noise():
    """A NaN born in the loop (broken weights) stops at the policy's command, naming where, not in the world."""
    with pytest.raises(UserError, match=r"the policy commanded a NaN or inf curvature at step 0 \(0 s\) for 2 of 2 "
                                        r"cars at camera noise std 0"):
        drive(FakeWorld(2), FakePolicy(bias=float("nan"), follow=False), [0.0], 2, 10, DT, seed=0)
