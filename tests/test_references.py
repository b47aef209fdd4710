"""Reference drivers: on the networks' test roads and spawns, the noise-free expert never crashes, a zero
command does, and the report shows them as rows of Tables III and IV."""
import numpy as np
import pandas as pd

from synbench.config import compose
from synbench.roadsim import Camera, Fleet, make_roads
from synbench.sim.closedloop import drive
from synbench.sim.reference import ReferenceDriver
from synbench.stages import references


def _cfg(root, *extra):
    return compose(["experiment=smoke", f"root={root}", "simulate.episodes=6", "simulate.seconds=30",
                    "seeds=[0,1]", *extra])


def test_references_stage_calibrates_the_crash_scale(root):
    out = references.run(_cfg(root))
    got = {(r["reference"], r["seed"]): r for r in out["references"]}
    assert set(got) == {(k, s) for k in ("expert", "feedforward", "zero") for s in (0, 1)}
    crashes = {k: sum(got[(k, s)]["crashes"] for s in (0, 1)) for k in ("expert", "feedforward", "zero")}
    assert crashes["expert"] == 0                       # the expert drives every road
    assert crashes["zero"] >= 10                        # 12 episodes of 30 s on curvy roads: straight ahead leaves them
    assert crashes["expert"] <= crashes["feedforward"] <= crashes["zero"]
    eps = pd.read_parquet(root / "runs" / "references" / "expert-s1" / "simulate" / "episodes.parquet")
    assert set(eps["noise"]) == {0.0} and set(eps["season"]) == {"summer", "winter"} and len(eps) == 12


def test_reference_drives_the_same_spawns_as_a_policy(root):
    """The expert reference's first state equals the world's spawn, group by group."""
    cfg = _cfg(root)
    rc = cfg.roadsim
    cam = Camera.from_cfg(rc.camera)
    roads = make_roads(rc, "test", 3, seed=0)
    fleet = Fleet(roads * 2, cam, rc, season="summer", seed=0, episodes=np.tile(np.arange(3), 2))
    fleet.reset(lateral=np.tile([0.3, -0.2, 0.1], 2))
    ro = drive(fleet, ReferenceDriver("expert", (cam.height, cam.width)), [0.0, 0.1], 3, 20, 0.1, 0)
    np.testing.assert_array_equal(ro.kappa_pred[:, :3], ro.kappa_pred[:, 3:])   # no camera: groups identical
    assert not ro.crash_step.max() >= 0
    np.testing.assert_allclose(ro.fields["lateral_offset"][0, :3], [0.3, -0.2, 0.1], atol=1e-9)


def test_report_shows_reference_rows(root):
    from synbench.report.collect import load_references
    from synbench.report.tables import table3

    references.run(_cfg(root, "seeds=[0]", "simulate.references=[expert,zero]"))
    refs = load_references(_cfg(root, "seeds=[0]", "simulate.references=[expert,zero]"))
    assert set(refs) == {"reference-expert", "reference-zero"}
    num, disp = table3(refs, ["summer", "winter"], [0.0, 0.1])
    assert list(disp["network"]) == ["expert (reference)", "zero command (reference)"]
    assert disp.loc[0, "S 0"].startswith("0.00 (0/6)") and disp.loc[0, "S 0.1"] == "—"
