"""`synbench bench sim --json` reports its figures (no timed assertions: speed is for the bench itself)."""
from tests.conftest import last_json, run_cli


def test_bench_sim_reports_render_and_closed_loop_figures(root):
    r = run_cli("bench", "sim", f"root={root}", "experiment=smoke", "bench.repeats=2",
                "roadsim.bench.batch=3", "roadsim.bench.steps=2", "roadsim.bench.resolutions=[[16,40],[78,200]]", "--json")
    assert r.returncode == 0, r.stderr
    out = last_json(r.stdout)
    assert [(row["height"], row["width"]) for row in out["render"]] == [(16, 40), (78, 200)]
    modes = ["numpy"] + (["numba_v1", "numba_serial", "numba_parallel"] if "numba" in out["backends"] else [])
    for row in out["render"]:
        assert all(row[f"{m}_frames_per_s"] > 0 for m in modes)
        if "numba" in out["backends"]:
            assert row["parallel_over_v1"] > 0 and row["parallel_over_serial"] > 0
    small, paper = out["render"]
    assert "meets_target" not in small                   # the 10 000 frames/s target is set at 78x200 only
    best = max(paper[f"{m}_frames_per_s"] for m in modes)
    assert paper["target_frames_per_s"] == 10000 and paper["meets_target"] is (best >= 10000)
    cl = out["closed_loop"]
    assert (cl["height"], cl["width"], cl["cars"]) == (78, 200, 3)
    assert cl["car_steps_per_s"] > 0 and cl["car_steps_per_cpu_s"] > 0 and cl["crashed"] == 0
