"""A trained policy as an ONNX file that runs without synbench, and such a file as a closed-loop driver again.

``export_policy(checkpoint, out)`` writes the noise-free step of ``Policy.step`` as one ONNX graph
(torch.onnx.export with the dynamo exporter; the numba kernels give way to the torch path while it traces,
synbench.neurons.network), float32 throughout::

    inputs   frame      uint8   (B, H, W, 3)  RGB at the policy's input size
             state      float32 (B, S)        zeros to start; S = neurons (2 x neurons for lstm)
    outputs  curvature  float32 (B,)          1/m (+ = left)
             new_state  float32 (B, S)        the next step's state

B is dynamic. Inside, ``frame_unit`` (float32 (B, H, W, 3), frame / 255) is the one named tensor synbench
cuts the graph at to add camera noise (below). ``metadata_props`` carry the checkpoint's world contract
(``synbench.world``, JSON: synbench.contract), the network (``synbench.network``: model, wiring, size, neurons,
state_size, layers), the input size, the label scaling (``synbench.label_scale``; ``synbench.labels``: scale, the
label normalisation and the checkpoint's output_scaling, all already applied inside the graph), the synbench version
and git revision, the checkpoint's file name, and ``synbench.format`` (:data:`FORMAT`).

``load_onnx_policy(path)`` reads such a file as data (docs/trust.md): before onnxruntime sees it, it is refused in
one line (UserError) if it is not ONNX, names other inputs or outputs or shapes, lacks the metadata, holds any
external-data reference, a local function or a node outside the default ONNX domain (no custom op runs), or fails
onnx.checker. onnxruntime then gets the very bytes that were checked, never a path. The returned
:class:`OnnxPolicy` has the ``reset(B)`` / ``step(frames, noise_std, generators)`` interface of the closed loop
(synbench.sim.closedloop.drive). Camera noise is added outside the graph, by synbench.perception.noise.noisy_frames,
the function Policy.step uses, on the same seeded streams, so a noisy step sees the very same float frame as the torch
policy's; those float frames go into a second session on the sub-graph from ``frame_unit`` on (onnx.utils.Extractor of
the same checked model). The file itself keeps the two inputs above; noise added to the uint8 frame instead would be
quantised to 1/255.
"""
from __future__ import annotations

import contextlib
import copy
import io
import json
import logging
import math
import os
import time
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from synbench.errors import UserError

FORMAT = "synbench-policy-onnx/1"
INPUTS = ("frame", "state")
OUTPUTS = ("curvature", "new_state")
FRAME_UNIT = "frame_unit"
#: the node domains a policy file may use: the default ONNX operator set (both spellings), nothing else
DOMAINS = ("", "ai.onnx")
#: larger files are refused before they are parsed (a 64-neuron policy at 78 x 200 is well under 1 MiB)
MAX_BYTES = 64 * 2 ** 20
#: the export's own check: onnxruntime vs Policy.step over a few steps, relative to the series' largest value
CHECK_RTOL = 1e-4
META_KEYS = ("synbench.format", "synbench.world", "synbench.network", "synbench.input_size",
             "synbench.label_scale", "synbench.version", "synbench.git_rev")


# ---------------------------------------------------------------------------------------------------- export
def missing_extra() -> str | None:
    """None when onnx, onnxscript (torch's exporter) and onnxruntime import, else one line saying what to install."""
    import importlib.util

    lack = [m for m in ("onnx", "onnxscript", "onnxruntime") if importlib.util.find_spec(m) is None]
    return None if not lack else f"{', '.join(lack)} not installed: pip install 'synbench[export]'"


def _step_module(policy):
    """The noise-free Policy.step as a module of (frame uint8 NHWC, state) -> (curvature 1/m, new state)."""
    import torch

    class Step(torch.nn.Module):
        def __init__(self, p):
            super().__init__()
            self.p = p

        def forward(self, frame, state):
            x = frame.to(torch.float32) / 255.0           # frame_unit: what noisy_frames hands the head
            u = self.p.head(x.permute(0, 3, 1, 2)).float()
            y, _, new_state = self.p.net.step(u, state)
            kappa = (y[:, 0] * self.p.label_spread + self.p.label_center) / self.p.label_scale
            return kappa, new_state

    return Step(policy).eval()


def _name_frame_unit(graph) -> None:
    """Rename the output of Div(Cast(frame), 255) to FRAME_UNIT (the cut for the noisy sub-graph)."""
    casts = [n for n in graph.node if n.op_type == "Cast" and list(n.input) == ["frame"]]
    divs = [n for n in graph.node if n.op_type == "Div" and casts and n.input[0] == casts[0].output[0]]
    if len(casts) != 1 or len(divs) != 1:
        raise RuntimeError("exported graph has no single Div(Cast(frame)) to name frame_unit (exporter changed?)")
    old = divs[0].output[0]
    for n in graph.node:
        n.input[:] = [FRAME_UNIT if v == old else v for v in n.input]
        n.output[:] = [FRAME_UNIT if v == old else v for v in n.output]
    for vi in graph.value_info:
        if vi.name == old:
            vi.name = FRAME_UNIT


def network_meta(policy, cfg) -> dict:
    net = policy.net
    return {"model": str(cfg.model.name), "wiring": str(cfg.wiring.name), "size": int(cfg.size),
            "neurons": int(net.neurons), "state_size": int(net.state_size),
            "layers": {str(k): [int(i) for i in v] for k, v in net.layers.items()},
            "solver": getattr(net, "solver_name", None), "ode_unfolds": int(getattr(net, "unfolds", 0))}


def policy_to_onnx(policy, cfg, world: dict, extra_meta: dict | None = None, batch: int = 2):
    """The ModelProto of ``policy``'s noise-free fp32 step with synbench's metadata (see the module docstring)."""
    import torch

    from synbench.io import git_revision
    from synbench.version import __version__

    h, w = policy.input_size
    step = _step_module(policy)
    frame = torch.zeros(batch, h, w, 3, dtype=torch.uint8)
    state = torch.zeros(batch, int(policy.net.state_size))
    b = torch.export.Dim("batch", min=1, max=1 << 20)
    sink = io.StringIO()
    quiet = logging.getLogger("torch.onnx")
    level = quiet.level
    quiet.setLevel(logging.ERROR)         # "torchvision is not installed. Skipping ..." per missing op library
    try:
        with torch.no_grad(), warnings.catch_warnings(), contextlib.redirect_stdout(sink):
            warnings.simplefilter("ignore")
            prog = torch.onnx.export(step, (frame, state), dynamo=True, input_names=list(INPUTS),
                                     output_names=list(OUTPUTS), dynamic_shapes={"frame": {0: b}, "state": {0: b}},
                                     verbose=False, report=False, verify=False)
    finally:
        quiet.setLevel(level)
    model = prog.model_proto
    _name_frame_unit(model.graph)
    meta = {"synbench.format": FORMAT, "synbench.world": json.dumps(world, sort_keys=True),
            "synbench.network": json.dumps(network_meta(policy, cfg), sort_keys=True),
            "synbench.input_size": json.dumps([int(h), int(w)]),
            "synbench.label_scale": repr(float(policy.label_scale)),
            "synbench.version": __version__, "synbench.git_rev": git_revision() or "unknown",
            **(extra_meta or {})}
    del model.metadata_props[:]
    for k, v in meta.items():
        model.metadata_props.add(key=k, value=str(v))
    model.doc_string = ("synbench policy step: frame uint8 (B,H,W,3) RGB + state float32 (B,S) -> curvature float32 "
                        "(B,) 1/m + new_state float32 (B,S); start from zeros, feed new_state back each step")
    return model


def export_policy(ckpt_path, out_path, check_steps: int = 8) -> dict:
    """Write the checkpoint's policy as ONNX at ``out_path`` (atomically) -> a summary dict.

    The file is written only after onnx.checker, this module's own reader (:func:`read_onnx`) and onnxruntime
    agree with Policy.step (fp32) over ``check_steps`` steps of random frames at B = 2 to CHECK_RTOL; a
    checkpoint without a world contract is refused (the file would carry nothing to check a world against)."""
    import torch
    from omegaconf import OmegaConf

    from synbench.io import atomic_path, load_checkpoint

    why = missing_extra()
    if why:
        raise UserError(f"export: {why}")
    import onnx
    from synbench.policy import load_policy

    t0 = time.perf_counter()
    ckpt_path, out_path = Path(ckpt_path), Path(out_path)
    ckpt = load_checkpoint(ckpt_path)
    if not isinstance(ckpt.get("world"), dict):
        raise UserError(f"{ckpt_path}: has no world contract (trained before checkpoints carried one); "
                        "retrain it to export it")
    policy = load_policy(ckpt_path, device="cpu", precision="fp32", memory_format="contiguous")
    cfg = OmegaConf.create(ckpt["config"])
    labels = {"label_scale": float(policy.label_scale), "label_center": float(policy.label_center),
              "label_spread": float(policy.label_spread), "output_scaling": ckpt.get("output_scaling")}
    model = policy_to_onnx(policy, cfg, ckpt["world"], {"synbench.checkpoint": ckpt_path.name,
                                                        "synbench.labels": json.dumps(labels, sort_keys=True)})
    onnx.checker.check_model(model, full_check=True)
    data = model.SerializeToString()
    t_export = time.perf_counter() - t0
    onnx_policy = OnnxPolicy(data, *read_onnx(data, str(out_path)), str(out_path), threads=torch.get_num_threads())
    err = compare_steps(policy, onnx_policy, check_steps, batch=2, seed=0)
    if not err["curvature"] <= CHECK_RTOL or not err["state"] <= CHECK_RTOL:
        raise RuntimeError(f"exported {ckpt_path} differs from Policy.step: {err} (max {CHECK_RTOL})")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out_path) as tmp:
        tmp.write_bytes(data)
    net = network_meta(policy, cfg)
    return {"out": str(out_path), "checkpoint": str(ckpt_path), "bytes": len(data), "export_s": t_export,
            "opset": int(next(o.version for o in model.opset_import if o.domain in DOMAINS)),
            "nodes": len(model.graph.node), "input_size": list(policy.input_size),
            "model": net["model"], "wiring": net["wiring"], "size": net["size"], "neurons": net["neurons"],
            "state_size": net["state_size"], "check_steps": int(check_steps),
            "check_rel_err_curvature": err["curvature"], "check_rel_err_state": err["state"]}


def compare_steps(policy, onnx_policy, steps: int, batch: int = 2, seed: int = 0, frames=None) -> dict:
    """Max |onnx - torch| / max |torch| of curvature and state over ``steps`` fed-back steps (random frames unless
    ``frames`` (T, B, H, W, 3) uint8 are given), both policies noise-free from a zero state."""
    rng = np.random.default_rng(seed)
    h, w = policy.input_size
    policy.reset(batch)
    onnx_policy.reset(batch)
    dk = dx = sk = sx = 0.0
    for t in range(int(steps)):
        f = frames[t] if frames is not None else rng.integers(0, 256, (batch, h, w, 3), dtype=np.uint8)
        k_t, _ = policy.step(f)
        k_o, _ = onnx_policy.step(f)
        s_t = policy._state.detach().cpu().numpy()
        s_o = onnx_policy.state
        dk, sk = max(dk, float(np.max(np.abs(k_o - k_t)))), max(sk, float(np.max(np.abs(k_t))))
        dx, sx = max(dx, float(np.max(np.abs(s_o - s_t)))), max(sx, float(np.max(np.abs(s_t))))
    return {"curvature": dk / sk if sk > 0 else dk, "state": dx / sx if sx > 0 else dx}


# ---------------------------------------------------------------------------------------------------- reading
def _subgraphs(graph):
    yield graph
    for n in graph.node:
        for a in n.attribute:
            if a.HasField("g"):
                yield from _subgraphs(a.g)
            for g in a.graphs:
                yield from _subgraphs(g)


def _tensors(graph):
    """Every TensorProto of a graph and its sub-graphs: initializers, sparse ones, node attributes."""
    for g in _subgraphs(graph):
        yield from g.initializer
        for s in g.sparse_initializer:
            yield s.values
            yield s.indices
        for n in g.node:
            for a in n.attribute:
                if a.HasField("t"):
                    yield a.t
                yield from a.tensors
                if a.HasField("sparse_tensor"):
                    yield a.sparse_tensor.values
                    yield a.sparse_tensor.indices
                for s in a.sparse_tensors:
                    yield s.values
                    yield s.indices


def _dims(vi) -> tuple[int, list]:
    t = vi.type.tensor_type
    return t.elem_type, [d.dim_value if d.HasField("dim_value") else (d.dim_param or None) for d in t.shape.dim]


def read_onnx(data: bytes, name: str) -> tuple:
    """Check the bytes of a policy file as data -> (ModelProto, metadata dict); UserError naming ``name`` otherwise."""
    try:
        import onnx
    except ImportError:
        raise UserError(f"{name}: reading an ONNX policy needs the export extra "
                        "(pip install 'synbench[export]')") from None
    from onnx import TensorProto

    if len(data) > MAX_BYTES:
        raise UserError(f"{name}: {len(data)} bytes, more than a policy file holds ({MAX_BYTES}); refused")
    try:
        model = onnx.ModelProto()
        model.ParseFromString(data)
    except Exception:  # noqa: BLE001 - any parse failure means: not ONNX
        raise UserError(f"{name}: not an ONNX model") from None
    if not model.HasField("graph"):
        raise UserError(f"{name}: not an ONNX model (no graph)")
    for t in _tensors(model.graph):
        if t.data_location == TensorProto.EXTERNAL or len(t.external_data):
            where = next((e.value for e in t.external_data if e.key == "location"), "?")
            raise UserError(f"{name}: tensor {t.name!r} refers to external data ({where!r}); a policy file must "
                            "hold all its weights itself")
    if len(model.functions) or len(model.training_info):
        raise UserError(f"{name}: holds model-local functions or training graphs; a policy file is one plain graph")
    for o in model.opset_import:
        if o.domain not in DOMAINS:
            raise UserError(f"{name}: imports operator domain {o.domain!r}; only the default ONNX domain is allowed")
    for g in _subgraphs(model.graph):
        for n in g.node:
            if n.domain not in DOMAINS:
                raise UserError(f"{name}: node {n.name or n.op_type!r} is of domain {n.domain!r} "
                                "(custom op); only the default ONNX domain is allowed")
    try:
        onnx.checker.check_model(model)
    except Exception as e:  # noqa: BLE001 - ValidationError and friends
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise UserError(f"{name}: fails onnx.checker: {first}") from None
    meta = {p.key: p.value for p in model.metadata_props}
    missing = [k for k in META_KEYS if k not in meta]
    if missing:
        raise UserError(f"{name}: not a synbench policy file (metadata lacks {', '.join(missing)}); "
                        "export one with `synbench export`")
    if meta["synbench.format"] != FORMAT:
        raise UserError(f"{name}: synbench.format {meta['synbench.format']!r}, this synbench reads {FORMAT!r}")
    try:
        world, net = json.loads(meta["synbench.world"]), json.loads(meta["synbench.network"])
        size, scale = json.loads(meta["synbench.input_size"]), float(meta["synbench.label_scale"])
        h, w = (int(v) for v in size)
        s, n = int(net["state_size"]), int(net["neurons"])
        layers = {str(k): [int(i) for i in v] for k, v in dict(net["layers"]).items()}
    except Exception:  # noqa: BLE001
        raise UserError(f"{name}: unreadable synbench metadata (world, network, input size, label scale)") from None
    if not isinstance(world, dict):
        raise UserError(f"{name}: synbench.world is not a world contract (a JSON object)")
    if not (h > 0 and w > 0 and 0 < n <= s and math.isfinite(scale) and scale > 0):
        raise UserError(f"{name}: implausible metadata (input size {h}x{w}, neurons {n}, state size {s})")
    want_in = {"frame": (TensorProto.UINT8, [h, w, 3]), "state": (TensorProto.FLOAT, [s])}
    want_out = {"curvature": (TensorProto.FLOAT, []), "new_state": (TensorProto.FLOAT, [s])}
    for kind, got, want in (("inputs", model.graph.input, want_in), ("outputs", model.graph.output, want_out)):
        if [v.name for v in got] != list(want):
            raise UserError(f"{name}: graph {kind} {[v.name for v in got]}, a policy file has {list(want)}")
        for v in got:
            elem, dims = _dims(v)
            if elem != want[v.name][0] or len(dims) != 1 + len(want[v.name][1]) or dims[1:] != want[v.name][1] \
                    or isinstance(dims[0], int):
                shape = "(B, " + ", ".join(map(str, want[v.name][1])) + ")" if want[v.name][1] else "(B,)"
                raise UserError(f"{name}: {kind[:-1]} {v.name!r} is {TensorProto.DataType.Name(elem)} {dims}, "
                                f"expected {TensorProto.DataType.Name(want[v.name][0])} {shape} with a dynamic B")
    info = {"world": world, "network": {**net, "layers": layers}, "input_size": (h, w), "label_scale": scale,
            "version": meta["synbench.version"], "git_rev": meta["synbench.git_rev"], "meta": meta}
    return model, info


class OnnxPolicy:
    """A policy file driven by onnxruntime, with the closed loop's interface (reset / step / for_group).

    ``step(frames uint8 (B, H, W, 3), noise_std, generators)`` -> (kappa (B,) float64 1/m, x (B, neurons) float32),
    as Policy.step; the noise is noisy_frames' (see the module docstring)."""

    def __init__(self, data: bytes, model, info: dict, name: str, threads: int = 0):
        """``model``, ``info``: what :func:`read_onnx` returned for ``data`` (the bytes onnxruntime gets)."""
        try:
            import onnxruntime as ort
        except ImportError:
            raise UserError(f"{name}: driving an ONNX policy needs the export extra "
                            "(pip install 'synbench[export]')") from None
        self._model, self._info, self.name = model, info, name
        self.world = info["world"]
        self.input_size = tuple(info["input_size"])
        net = info["network"]
        self.net = SimpleNamespace(layers=net["layers"], neurons=int(net["neurons"]), state_size=int(net["state_size"]))
        self.network = net
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads) if threads else 0
        opts.inter_op_num_threads = 1
        opts.log_severity_level = 3
        # no busy-waiting worker threads: they would take the cores torch, numba and the renderer share with them
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self._opts = opts
        self._session = ort.InferenceSession(data, opts, providers=["CPUExecutionProvider"])
        self._float_session = None
        self.state: np.ndarray | None = None

    @property
    def neurons(self) -> list[tuple[str, str]]:
        """(name, layer) per neuron, as Policy.neurons."""
        layer_of = ["" for _ in range(self.net.neurons)]
        for layer, idx in sorted(self.net.layers.items(), key=lambda kv: -len(kv[1])):
            for i in idx:
                layer_of[int(i)] = str(layer)
        return [(f"x_{i}", layer_of[i]) for i in range(len(layer_of))]

    def describe(self) -> str:
        n = self.network
        return (f"ONNX policy {self.name} ({n['model']} {n['wiring']}{n['size']}, {n['neurons']} neurons) on "
                f"onnxruntime CPU, fp32")

    def for_group(self, world, group: int, episodes: int) -> "OnnxPolicy":
        """A view for one noise group: the same sessions, its own state."""
        view = copy.copy(self)
        view.state = None
        return view

    def reset(self, batch_size: int) -> None:
        self.state = np.zeros((int(batch_size), self.net.state_size), np.float32)

    def _noisy_session(self):
        if self._float_session is None:
            import onnx.utils
            import onnxruntime as ort

            names = {v for n in self._model.graph.node for v in n.output}
            if FRAME_UNIT not in names:
                raise UserError(f"{self.name}: has no {FRAME_UNIT!r} tensor to add camera noise at; export it again "
                                "with `synbench export` (clean driving, noise 0, works as it is)")
            sub = onnx.utils.Extractor(self._model).extract_model([FRAME_UNIT, "state"], list(OUTPUTS))
            self._float_session = ort.InferenceSession(sub.SerializeToString(), self._opts,
                                                       providers=["CPUExecutionProvider"])
        return self._float_session

    def step(self, frames, noise_std: float = 0.0, generators=None):
        frames = np.asarray(frames)
        if frames.ndim != 4 or tuple(frames.shape[1:3]) != self.input_size or frames.shape[-1] != 3:
            raise ValueError(f"frames of shape {tuple(frames.shape)} do not match the policy's input size "
                             f"{self.input_size} (expected uint8 (B, {self.input_size[0]}, {self.input_size[1]}, 3))")
        if self.state is None or self.state.shape[0] != frames.shape[0]:
            raise ValueError(f"call reset({frames.shape[0]}) before step() "
                             f"(state is for {None if self.state is None else self.state.shape[0]} cars)")
        if float(noise_std) == 0.0:
            kappa, self.state = self._session.run(
                None, {"frame": np.ascontiguousarray(frames, dtype=np.uint8), "state": self.state})
        else:
            from synbench.perception.noise import noisy_frames
            x = noisy_frames(np.ascontiguousarray(frames, dtype=np.uint8), float(noise_std), generators, device="cpu")
            unit = np.ascontiguousarray(x.permute(0, 2, 3, 1).numpy(), dtype=np.float32)
            kappa, self.state = self._noisy_session().run(None, {FRAME_UNIT: unit, "state": self.state})
        return kappa.astype(np.float64), self.state[:, : self.net.neurons].astype(np.float32, copy=True)


def load_onnx_policy(path: str | os.PathLike, threads: int = 0) -> OnnxPolicy:
    """Read and check a policy file (:func:`read_onnx`), then open it in onnxruntime from the checked bytes."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such ONNX policy (run `synbench export` first)")
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise UserError(f"{path}: {size} bytes, more than a policy file holds ({MAX_BYTES}); refused")
    data = path.read_bytes()
    return OnnxPolicy(data, *read_onnx(data, str(path)), str(path), threads=threads)
