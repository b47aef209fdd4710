"""The stress stage's closed loop (stages/stress.py) with a real (untrained) policy on roadsim: its conditions are
paired with the simulate stage's episodes, a corruption reaches the policy, and bad ladders are refused up front."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from synbench.stages import stress
from synbench.config import compose
from synbench.errors import UserError

BASE = ["experiment=smoke", "device=cpu", "stress.batched=false", "stress.episodes=3", "stress.seconds=0.6", "simulate.seconds=0.6",
        "simulate.steps=null", "stress.seasons=[winter]", "simulate.seasons=[winter]", "stress.looks=[]"]
KEYS = ["episode", "crashed", "steps", "time_s", "distance_m", "lipschitz", "similarity", "offset_rms_m"]


def _policy(cfg):
    from synbench.policy import build_policy
    torch.set_num_threads(1)
    return build_policy(cfg, (int(cfg.roadsim.camera.height), int(cfg.roadsim.camera.width))).eval()


def _stress(extra, conds=None):
    cfg = compose(BASE + extra)
    return stress.drive_conditions(cfg, _policy(cfg), "cpu", "winter", conds or stress.conditions(cfg))


def test_the_clean_and_noisy_rows_are_the_simulate_stages_episodes():
    """Episode e of the stress loop is episode e of simulate: the same road, spawn and noise draw, so its clean
    and camera-noise rows equal simulate's (the ladder's other groups in the batch change nothing)."""
    from synbench.sim.closedloop import simulate_policy
    eps = _stress(["stress.families=[noise,contrast]", "stress.noise_ladder=[0.2]"])
    cfg = compose(BASE + ["simulate.episodes=3", "simulate.noise_levels=[0.0,0.2]"])
    _, sim, _, _ = simulate_policy(cfg, _policy(cfg), "cpu")
    for fam, level in (("clean", 0.0), ("noise", 0.2)):
        a = eps[(eps.family == fam) & (eps.level == level)][KEYS].reset_index(drop=True)
        b = sim[sim.noise == level][KEYS].reset_index(drop=True)
        pd.testing.assert_frame_equal(a, b)
    assert set(eps["family"]) == {"clean", "noise", "contrast"} and np.allclose(eps["horizon_s"], 0.6)


def test_one_batched_call_per_step_drives_as_one_call_per_group():
    """stress.batched=true runs the head and cell once per step for every group: the same episodes, up to the
    head's batch-size-dependent rounding (float32; over these short episodes well inside 1e-4)."""
    extra = ["stress.families=[noise,contrast,dirt]", "stress.noise_ladder=[0.2,0.6]"]
    one = _stress(extra)
    many = _stress(extra + ["stress.batched=true"])
    pd.testing.assert_frame_equal(one[KEYS[:4]], many[KEYS[:4]])            # crashed, steps, time: identical
    np.testing.assert_allclose(many[["distance_m", "lipschitz", "offset_rms_m"]].to_numpy(),
                               one[["distance_m", "lipschitz", "offset_rms_m"]].to_numpy(), rtol=1e-4, atol=1e-6)


def test_a_corruption_reaches_the_policy_and_the_clean_group_does_not_depend_on_it():
    full = _stress([], [("clean", 0.0), ("contrast", 1.0), ("dirt", 0.7)])
    alone = _stress([], [("clean", 0.0)])
    pd.testing.assert_frame_equal(full[full.family == "clean"][KEYS].reset_index(drop=True), alone[KEYS])
    c = full[full.family == "contrast"]
    clean = full[full.family == "clean"]
    # a flat frame is not the clean frame: the commands (and so the Lipschitz constants) differ
    assert not np.allclose(c["lipschitz"].to_numpy(), clean["lipschitz"].to_numpy())


class _Swerve:
    """A driver that steers straight, except in the group given a perturbation, which turns hard (and so
    leaves the road within a few steps); it counts the steps each group was driven."""
    needs_frames = True

    def __init__(self, calls=None):
        self.calls = {} if calls is None else calls

    def for_group(self, world, group, episodes):
        return _Swerve(self.calls)

    def reset(self, n):
        self.n = n

    def step(self, frames, noise_std=0.0, generators=None, perturb=None):
        key = "swerve" if perturb is not None else "straight"
        self.calls[key] = self.calls.get(key, 0) + 1
        return np.full(self.n, 0.3 if perturb is not None else 0.0), np.zeros((self.n, 2), np.float32)


def test_a_group_that_has_crashed_is_not_driven_and_changes_nothing():
    """Groups whose cars are all off the road are skipped; the other groups' rows equal a run without them."""
    from synbench.sim.closedloop import drive
    from synbench.sim.worlds import WORLDS
    cfg = compose(BASE)
    wc = stress._world_cfg(cfg, "winter")

    def run(groups):
        spec = next(WORLDS.get("roadsim")(wc, (int(cfg.roadsim.camera.height), int(cfg.roadsim.camera.width)),
                                          list(range(len(groups)))))
        d = _Swerve()
        ro = drive(spec.world, d, [0.0] * len(groups), spec.episodes, 30, spec.dt, 0, "cpu", None, groups)
        return ro, d.calls
    ro, calls = run([None, lambda x: x])
    assert (ro.crash_step[3:] >= 0).all()                         # every swerving car left the road ...
    assert calls["swerve"] == ro.crash_step[3:].max() + 1 < calls["straight"]   # ... and was driven until then only
    alone, _ = run([None])
    np.testing.assert_array_equal(ro.fields["x"][:, :3], alone.fields["x"])
    np.testing.assert_array_equal(ro.crash_step[:3], alone.crash_step)


@pytest.mark.parametrize("over, match", [
    (["stress.families=[noise,smog]"], "stress.families"),
    (["stress.ladders={dirt:[0.2]}", "stress.families=[noise]"], "stress.ladders"),
    (["stress.ladders={contrast:[0.3,0.2]}"], "stress.ladders.contrast"),
    (["stress.noise_ladder=[0.3,0.2]"], "stress.noise_ladder"),
    (["stress.looks=[spring]"], "stress.looks"),
])
def test_bad_ladders_are_refused_with_the_key(over, match):
    from synbench.config import validate
    with pytest.raises(UserError, match=match):
        cfg = compose(BASE + over)
        validate(cfg)
        stress.conditions(cfg)


def test_ladders_default_to_the_families_own():
    from synbench.perception.corruptions import FAMILIES
    cfg = compose(["experiment=default"])
    lad = stress.ladders(cfg)
    assert list(lad) == list(cfg.stress.families)
    for f, v in lad.items():
        want = ([float(x) for x in cfg.stress.noise_ladder] if f == "noise" else
                sorted(1000 / float(x) for x in cfg.stress.fog_visibility_m) if f == "fog" else list(FAMILIES[f].ladder))
        assert v == want
    conds = stress.conditions(cfg)
    assert conds[0] == ("clean", 0.0) and len(conds) == 1 + sum(len(v) for f, v in lad.items() if f != "fog")
    fog = stress.fog_drives(cfg)                     # one drive per visibility, densest last
    assert [name for name, _ in fog] == [f"fog-{v:g}m" for v in sorted(cfg.stress.fog_visibility_m, reverse=True)]


def test_a_fog_ladder_thickens_the_haze_of_summers_scene():
    """fog-<v>m is summer's fog look with haze_dist = v / 3.912 m; denser fog lowers the frame's contrast."""
    from synbench.roadsim import Camera, Fleet, make_roads
    from synbench.roadsim.looks import SEASONS, look_params
    assert look_params("fog-47m")["haze_dist"] == pytest.approx(47 / 3.912)
    assert look_params("fog-47m")["haze"] == SEASONS["fog"]["haze"]
    with pytest.raises(UserError, match="fog-<visibility>m"):
        look_params("fog-thick")
    cfg = compose(BASE)
    cam = Camera.from_cfg(cfg.roadsim.camera)
    roads = list(make_roads(cfg.roadsim, split="test", n=2, seed=0))
    std = []
    for v in (500, 80, 30):
        fleet = Fleet(roads, cam, cfg.roadsim, season=f"fog-{v}m", seed=0)
        fleet.reset()
        std.append(float(fleet.observe().astype(float).std()))
    assert std[0] > std[1] > std[2]
    cfg = compose(BASE + ["stress.families=[noise,fog]"])
    eps = stress.drive_conditions(cfg, _policy(cfg), "cpu", "fog-80m", [("fog", 1000 / 80)])
    assert set(eps["family"]) == {"fog"} and len(eps) == 3 and set(eps["season"]) == {"fog-80m"}
