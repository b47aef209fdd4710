"""The closed loop on the real roadsim Fleet with a real (untrained) policy: spawns, batching, determinism."""
from __future__ import annotations

import numpy as np
import pandas as pd
import torch

from synbench.config import compose

BASE = ["experiment=smoke", "device=cpu", "simulate.episodes=2", "simulate.steps=6", "simulate.seasons=[winter]"]


def _run(extra):
    from synbench.policy import build_policy
    from synbench.sim.closedloop import simulate_policy

    torch.set_num_threads(1)
    cfg = compose(BASE + extra)
    policy = build_policy(cfg, (int(cfg.roadsim.camera.height), int(cfg.roadsim.camera.width))).eval()
    return simulate_policy(cfg, policy, "cpu")


def test_noise_groups_share_spawns_and_the_clean_run_does_not_depend_on_them():
    steps, eps, conds, timing = _run(["simulate.noise_levels=[0.0,0.2]"])
    first = steps[steps["t"] == 0.0].set_index(["noise", "episode"])
    for col in ("x", "y", "yaw", "lateral_offset", "kappa_road"):
        np.testing.assert_array_equal(first.loc[0.0][col].to_numpy(), first.loc[0.2][col].to_numpy())
    assert first.loc[0.0]["lateral_offset"].nunique() == 2            # episodes spawn differently
    clean = eps[eps["noise"] == 0.0]
    assert (clean["similarity"] == 1.0).all() and (clean["position_gap_m"] == 0.0).all()
    # the noisy group saw different pixels, so its network state differs from the first step on
    s0 = steps[(steps["t"] == 0.0)].sort_values(["noise", "episode"])
    assert not np.allclose(s0[s0["noise"] == 0.0]["x_0"].to_numpy(), s0[s0["noise"] == 0.2]["x_0"].to_numpy())
    # the clean episodes alone, without a noisy group in the batch, drive the same (batch independence)
    alone_steps, alone, _, _ = _run(["simulate.noise_levels=[0.0]"])
    a = steps[steps["noise"] == 0.0].reset_index(drop=True)
    b = alone_steps.reset_index(drop=True)
    assert len(a) == len(b)
    np.testing.assert_allclose(a[["x", "y", "yaw", "kappa_pred"]].to_numpy(), b[["x", "y", "yaw", "kappa_pred"]].to_numpy(),
                               rtol=1e-5, atol=1e-7)
    assert timing["episodes"] == 4 and list(conds["noise"]) == [0.0, 0.2]


def test_same_config_same_numbers():
    _, e1, _, _ = _run(["simulate.noise_levels=[0.0,0.1]"])
    _, e2, _, _ = _run(["simulate.noise_levels=[0.0,0.1]"])
    pd.testing.assert_frame_equal(e1, e2)
    assert set(e1.columns) >= {"activity_corr_inter", "activity_corr_command", "activity_corr_motor"}
