"""synbench export: a policy as ONNX (synbench.export) equals Policy.step, drives the closed loop as the torch
policy does, and a crafted .onnx file is refused before onnxruntime sees it (docs/onnx.md, docs/trust.md).

Policies are untrained (build_policy) on the smoke camera (32 x 80): equality does not need training. Every cell on
ncp 19 and every wiring on ltc (one export each, ~3-10 s CPU; SYNBENCH_ONNX_ALL=1 for every cell on every wiring);
the closed loop on the study's five networks."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")
pytest.importorskip("onnxscript")

from omegaconf import OmegaConf  # noqa: E402

from synbench.config import compose  # noqa: E402
from synbench.contract import contract_of_roadsim  # noqa: E402
from synbench.errors import UserError  # noqa: E402
from synbench.export import FRAME_UNIT, compare_steps, export_policy, load_onnx_policy  # noqa: E402
from synbench.policy import build_policy, load_policy, wiring_lists  # noqa: E402
from tests.conftest import last_json, run_cli  # noqa: E402

SIZE = (32, 80)
CELLS = ("ltc", "ctrnn", "sltc", "sctrnn", "eec", "mixed", "cfc", "lstm")
WIRINGS = ("ncp", "fully", "random")
#: every cell on ncp, every wiring on ltc (~2 min); SYNBENCH_ONNX_ALL=1: every cell on every wiring (~5 min)
EQUALITY = ([(m, w, 19) for m in CELLS for w in WIRINGS] if os.environ.get("SYNBENCH_ONNX_ALL") == "1" else
            [(m, "ncp", 19) for m in CELLS] + [("ltc", "fully", 19), ("ltc", "random", 19)])
STUDY = [("ltc", "ncp", 19), ("ltc", "fully", 19), ("ctrnn", "ncp", 19), ("ctrnn", "ncp", 64), ("ctrnn", "fully", 64)]
STEPS = 300
RTOL = 1e-5
#: label spread of the policies: untrained outputs of ~0.5 become commands of ~0.005 1/m, so in closed loop each
#: network steers (and crashes) by what it sees, and a small difference between runtimes could show
SPREAD = 10.0


def _overrides(model, wiring, size, seed=1):
    return ["experiment=smoke", f"model={model}", f"wiring={wiring}", f"size={size}", f"seed={seed}",
            "precision=fp32", "device=cpu"]


def make_checkpoint(folder: Path, model: str, wiring: str, size: int, spread: float = SPREAD) -> Path:
    """A checkpoint of an untrained policy on the smoke roadsim camera, as train writes one (weights, config,
    input size, wiring, world contract)."""
    cfg = compose(_overrides(model, wiring, size))
    policy = build_policy(cfg, SIZE)
    policy.label_spread.fill_(spread)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "checkpoint.pt"
    torch.save({"model": policy.state_dict(), "config": OmegaConf.to_container(cfg, resolve=True),
                "input_size": list(SIZE), "wiring": wiring_lists(policy.net), "world": contract_of_roadsim(cfg)}, path)
    return path


_EXPORTS: dict = {}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """(model, wiring, size[, spread]) -> (checkpoint, policy.onnx, export summary), each exported once."""
    base = tmp_path_factory.mktemp("onnx")

    def get(model, wiring, size, spread=SPREAD):
        key = (model, wiring, size, spread)
        if key not in _EXPORTS:
            folder = base / f"{model}-{wiring}{size}-{spread:g}"
            ckpt = make_checkpoint(folder, model, wiring, size, spread)
            t0 = time.process_time()
            summary = export_policy(ckpt, folder / "policy.onnx")
            summary["cpu_s"] = time.process_time() - t0
            _EXPORTS[key] = (ckpt, folder / "policy.onnx", summary)
        return _EXPORTS[key]
    return get


def _frames(steps, batch, seed=0):
    """Road-like frames: a smooth random image per car, drifting and flickering from step to step."""
    rng = np.random.default_rng(seed)
    base = rng.uniform(40, 215, (batch, SIZE[0], SIZE[1], 3))
    out = np.empty((steps, batch, *SIZE, 3), np.uint8)
    for t in range(steps):
        out[t] = np.clip(np.roll(base, t, axis=2) + rng.normal(0, 20, base.shape), 0, 255).astype(np.uint8)
    return out


# ---------------------------------------------------------------------------------------------------- equality
@pytest.mark.parametrize("model, wiring, size", EQUALITY, ids=[f"{m}-{w}{s}" for m, w, s in EQUALITY])
def test_onnxruntime_equals_policy_step_over_300_fed_back_steps(exported, model, wiring, size):
    ckpt, path, summary = exported(model, wiring, size)
    onnx.checker.check_model(onnx.load(str(path)), full_check=True)
    torch_policy = load_policy(ckpt, precision="fp32")
    onnx_policy = load_onnx_policy(path, threads=1)
    err = compare_steps(torch_policy, onnx_policy, STEPS, batch=3, frames=_frames(STEPS, 3))
    print(f"{model}-{wiring}{size}: max rel err over {STEPS} steps: curvature {err['curvature']:.2e}, "
          f"state {err['state']:.2e}; export {summary['cpu_s']:.1f} s CPU")
    assert err["curvature"] <= RTOL and err["state"] <= RTOL, err
    assert summary["check_rel_err_curvature"] <= RTOL and summary["state_size"] == onnx_policy.net.state_size


def test_the_batch_is_dynamic_and_rows_are_independent(exported):
    _, path, _ = exported("ltc", "ncp", 19)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    f = _frames(1, 5)[0]
    k5, s5 = sess.run(None, {"frame": f, "state": np.zeros((5, 19), np.float32)})
    k1, s1 = sess.run(None, {"frame": f[2:3], "state": np.zeros((1, 19), np.float32)})
    assert k5.shape == (5,) and s5.shape == (5, 19) and k5.dtype == np.float32
    np.testing.assert_allclose(k1, k5[2:3], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(s1, s5[2:3], rtol=1e-6, atol=1e-7)


def test_the_file_names_its_io_and_carries_contract_network_and_provenance(exported):
    ckpt, path, _ = exported("lstm", "ncp", 19)
    model = onnx.load(str(path))
    shapes = {v.name: [d.dim_param or d.dim_value for d in v.type.tensor_type.shape.dim]
              for v in [*model.graph.input, *model.graph.output]}
    assert [v.name for v in model.graph.input] == ["frame", "state"]
    assert [v.name for v in model.graph.output] == ["curvature", "new_state"]
    assert shapes == {"frame": ["batch", 32, 80, 3], "state": ["batch", 38], "curvature": ["batch"],
                      "new_state": ["batch", 38]}                              # lstm: (h, c) state, 2 x 19
    assert model.graph.input[0].type.tensor_type.elem_type == onnx.TensorProto.UINT8
    assert {n.domain for n in model.graph.node} <= {""}
    meta = {p.key: p.value for p in model.metadata_props}
    assert json.loads(meta["synbench.world"]) == torch.load(ckpt, weights_only=True)["world"]
    net = json.loads(meta["synbench.network"])
    assert (net["model"], net["wiring"], net["size"], net["neurons"], net["state_size"]) == ("lstm", "ncp", 19, 19, 38)
    assert json.loads(meta["synbench.input_size"]) == [32, 80] and meta["synbench.version"]
    assert "synbench.git_rev" in meta and FRAME_UNIT in {v for n in model.graph.node for v in n.output}
    labels = json.loads(meta["synbench.labels"])
    assert labels["label_scale"] == 1000.0 and labels["label_spread"] == SPREAD and labels["label_center"] == 0.0


def test_the_noisy_step_adds_policy_steps_noise_outside_the_graph(exported):
    """Noise goes onto frame / 255 as in Policy.step (noisy_frames, the same seeded streams): same outputs."""
    from synbench.perception.noise import StepNoise

    ckpt, path, _ = exported("ltc", "ncp", 19)
    tp, op = load_policy(ckpt, precision="fp32"), load_onnx_policy(path, threads=1)
    frames = _frames(20, 3)
    tp.reset(3)
    op.reset(3)
    n_t, n_o = StepNoise(7, 3), StepNoise(7, 3)
    for f in frames:
        n_t.next_step()
        n_o.next_step()
        k_t, x_t = tp.step(f, noise_std=0.2, generators=n_t)
        k_o, x_o = op.step(f, noise_std=0.2, generators=n_o)
        assert np.max(np.abs(k_o - k_t)) <= RTOL * np.max(np.abs(k_t))
        assert np.max(np.abs(x_o - x_t)) <= RTOL * np.max(np.abs(x_t))
    clean = load_onnx_policy(path, threads=1)
    clean.reset(3)
    assert not np.allclose(clean.step(frames[0])[0], op.step(frames[0], 0.2, StepNoise(8, 3))[0])


# ---------------------------------------------------------------------------------------------------- closed loop
def _drive(cfg, policy):
    from synbench.sim.closedloop import simulate_policy
    return simulate_policy(cfg, policy, "cpu")[1].sort_values(["season", "noise", "episode"]).reset_index(drop=True)


@pytest.mark.slow
@pytest.mark.parametrize("model, wiring, size", STUDY, ids=[f"{m}-{w}{s}" for m, w, s in STUDY])
def test_the_closed_loop_crashes_alike_on_the_smoke_roads(exported, model, wiring, size):
    ckpt, path, _ = exported(model, wiring, size)
    cfg = compose(_overrides(model, wiring, size) + ["simulate.noise_levels=[0.0,0.1]", "perf.compile=false"])
    a = _drive(cfg, load_policy(ckpt, precision="fp32"))
    b = _drive(cfg, load_onnx_policy(path, threads=1))
    print(f"{model}-{wiring}{size}: crashes torch {int(a['crashed'].sum())} onnx {int(b['crashed'].sum())} "
          f"of {len(a)}; "
          f"lipschitz max rel diff {np.nanmax(np.abs(b['lipschitz'] - a['lipschitz']) / a['lipschitz']):.1e}; "
          f"similarity max abs diff {np.nanmax(np.abs(b['similarity'] - a['similarity'])):.1e}")
    assert a["steps"].nunique() > 1 and a["crashed"].any()     # the networks steer: episodes end at different steps
    assert a["crashed"].tolist() == b["crashed"].tolist() and a["steps"].tolist() == b["steps"].tolist()
    np.testing.assert_allclose(b["lipschitz"], a["lipschitz"], rtol=1e-3)
    np.testing.assert_allclose(b["similarity"], a["similarity"], atol=1e-3)
    np.testing.assert_allclose(b["distance_m"], a["distance_m"], rtol=1e-4)


@pytest.mark.slow
def test_simulate_drives_policy_onnx_into_simulate_onnx(exported, root):
    ckpt, path, _ = exported("ctrnn", "ncp", 19)
    args = ("experiment=smoke", f"root={root}", "device=cpu", "threads=1", "simulate.episodes=2", "simulate.steps=20",
            "simulate.seasons=[summer]", "simulate.noise_levels=[0.0,0.1]", "simulate.figures=false", "--json")
    r = run_cli("simulate", f"checkpoint={path}", *args)
    assert r.returncode == 0, r.stderr
    out = last_json(r.stdout)
    assert out["out"].endswith("simulate-onnx") and (Path(out["out"]) / "episodes.parquet").is_file()
    assert not (Path(out["out"]).parent / "conditions.json").exists()      # DVC's files are the checkpoint's own
    t = run_cli("simulate", f"checkpoint={ckpt}", *args)
    assert t.returncode == 0, t.stderr
    for a, b in zip(last_json(t.stdout)["conditions"], out["conditions"]):
        assert a["crashes"] == b["crashes"] and a["lipschitz_mean"] == pytest.approx(b["lipschitz_mean"], rel=1e-3)
    r = run_cli("simulate", f"checkpoint={path}", *args[:-1], "roadsim.camera.hfov_deg=70", "overwrite=true")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and str(path) in lines[0] and "camera.fx" in lines[0], r.stderr


@pytest.mark.slow
def test_export_stage_writes_policy_onnx_of_the_run_and_refuses_overwrite(root):
    ckpt = make_checkpoint(root / "runs" / "ctrnn-ncp19-s1", "ctrnn", "ncp", 19)
    r = run_cli("export", f"root={root}", "model=ctrnn", "seed=1", "threads=1", "--json")
    assert r.returncode == 0, r.stderr
    out = last_json(r.stdout)
    assert out["out"] == str(ckpt.parent / "policy.onnx") and out["check_rel_err_curvature"] <= RTOL
    r = run_cli("export", f"root={root}", "model=ctrnn", "seed=1")
    assert r.returncode == 2 and "exists" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run_cli("export", f"root={root}", "model=ltc")
    assert r.returncode == 2 and "no such checkpoint" in r.stderr


# ---------------------------------------------------------------------------------------------------- files are data
def _crafted(exported, tmp_path, edit) -> Path:
    _, path, _ = exported("ltc", "ncp", 19)
    model = onnx.load(str(path))
    edit(model)
    out = tmp_path / "crafted.onnx"
    out.write_bytes(model.SerializeToString())
    return out


def _meta_without(key):
    def edit(m):
        keep = [(p.key, p.value) for p in m.metadata_props if p.key != key]
        del m.metadata_props[:]
        for k, v in keep:
            m.metadata_props.add(key=k, value=v)
    return edit


def _rename_input(m):
    m.graph.input[0].name = "image"
    for n in m.graph.node:
        n.input[:] = ["image" if v == "frame" else v for v in n.input]


def _state_width(m):
    m.graph.input[1].type.tensor_type.shape.dim[1].dim_value = 20


def _fixed_batch(m):
    d = m.graph.input[0].type.tensor_type.shape.dim[0]
    d.dim_value = 4


def _external(location):
    def edit(m):
        from onnx.external_data_helper import set_external_data
        t = max(m.graph.initializer, key=lambda t: len(t.raw_data))
        set_external_data(t, location=location)
        t.data_location = onnx.TensorProto.EXTERNAL
        t.ClearField("raw_data")
    return edit


def _custom_op(m):
    m.opset_import.add(domain="com.example.evil", version=1)
    m.graph.node.append(onnx.helper.make_node("Run", ["state"], ["pwned"], domain="com.example.evil"))


def _contrib_op(m):
    m.opset_import.add(domain="com.microsoft", version=1)
    node = m.graph.node[-1]
    node.domain = "com.microsoft"


def _function(m):
    f = m.functions.add()
    f.name, f.domain = "f", ""


CRAFTED = {
    "not onnx": (lambda m: None, "not an ONNX model"),
    "input name": (_rename_input, "graph inputs ['image', 'state']"),
    "state width": (_state_width, "input 'state'"),
    "fixed batch": (_fixed_batch, "dynamic B"),
    "no contract": (_meta_without("synbench.world"), "synbench.world"),
    "no network": (_meta_without("synbench.network"), "synbench.network"),
    "external outside": (_external("../../outside.bin"), "external data ('../../outside.bin')"),
    "external inside": (_external("weights.bin"), "external data ('weights.bin')"),
    "custom op": (_custom_op, "domain 'com.example.evil'"),
    "contrib op": (_contrib_op, "domain 'com.microsoft'"),
    "function": (_function, "model-local functions"),
}


@pytest.mark.parametrize("case", list(CRAFTED))
def test_a_crafted_file_is_refused_in_one_line_before_onnxruntime_loads_it(exported, tmp_path, monkeypatch, case):
    edit, needle = CRAFTED[case]
    path = _crafted(exported, tmp_path, edit)
    if case == "not onnx":
        path.write_bytes(b"\x08\x07" + bytes(range(256)) * 4)
    (tmp_path / "weights.bin").write_bytes(b"\0" * 4096)

    def no_session(*a, **k):
        raise AssertionError("onnxruntime was handed a file that should have been refused")
    monkeypatch.setattr(ort, "InferenceSession", no_session)
    with pytest.raises(UserError) as e:
        load_onnx_policy(path)
    msg = str(e.value)
    assert needle in msg and str(path) in msg and "\n" not in msg, msg


def test_refused_by_the_cli_with_exit_2_and_nothing_written(exported, tmp_path):
    path = _crafted(exported, tmp_path, _external("../../etc/passwd"))
    root = tmp_path / "root"
    r = run_cli("simulate", "experiment=smoke", f"root={root}", f"checkpoint={path}", "device=cpu",
                "simulate.episodes=1", "simulate.steps=2", "simulate.figures=false")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: ") and "external data" in lines[0]
    assert not root.exists()


def test_a_file_without_frame_unit_drives_clean_and_refuses_noise(exported, tmp_path):
    def edit(m):
        for n in m.graph.node:
            n.input[:] = ["u" if v == FRAME_UNIT else v for v in n.input]
            n.output[:] = ["u" if v == FRAME_UNIT else v for v in n.output]
    p = load_onnx_policy(_crafted(exported, tmp_path, edit))
    p.reset(1)
    p.step(_frames(1, 1)[0])
    with pytest.raises(UserError, match="frame_unit"):
        p.step(_frames(1, 1)[0], noise_std=0.1)
    with pytest.raises(ValueError, match="input size"):
        p.step(np.zeros((1, 16, 80, 3), np.uint8))


# ---------------------------------------------------------------------------------------------------- docs
def test_the_docs_example_steps_policy_onnx_without_synbench(exported, tmp_path):
    _, path, _ = exported("ltc", "ncp", 19)
    text = (Path(__file__).resolve().parents[1] / "docs" / "onnx.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    assert len(code.strip().splitlines()) <= 15 and "import synbench" not in code and "from synbench" not in code
    code = code.replace("runs/ltc-ncp19-s0/policy.onnx", str(path))
    check = code + "\nimport sys\nassert not [m for m in sys.modules if m.startswith('synbench')]\nprint('ok')\n"
    r = subprocess.run([sys.executable, "-I", "-c", check], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr


@pytest.mark.slow
def test_bench_export_reports_eager_and_onnxruntime_step_medians():
    r = run_cli("bench", "export", "experiment=smoke", "model=ctrnn", "bench.repeats=2", "bench.head_policy_batch=4",
                "threads=1", "--json")
    assert r.returncode == 0, r.stderr
    out = last_json(r.stdout)
    for b in (1, 4):
        assert out[f"eager_ms_b{b}"] > 0 and out[f"onnxruntime_ms_b{b}"] > 0 and out[f"eager_over_onnxruntime_b{b}"] > 0
    assert out["network"] == "ctrnn-ncp19" and out["input_size"] == [32, 80]


def test_the_numba_kernels_give_way_while_torch_export_traces(monkeypatch):
    from synbench.neurons import fast
    net = build_policy(compose(_overrides("ltc", "ncp", 19)), SIZE).net
    u, x0 = torch.randn(2, 3, net.sensory), torch.zeros(2, net.state_size)
    assert fast.available() and net._fast_sequence(u, x0) is not None          # the fused kernel applies here
    monkeypatch.setattr(torch.compiler, "is_exporting", lambda: True)
    assert net._fast_sequence(u, x0) is None                                   # the torch path is what is exported
