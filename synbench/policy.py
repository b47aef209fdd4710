"""A driving policy: the docs/science.md §3 conv head feeding any cell on any wiring (docs/science.md §1-2).

``build_policy(cfg, input_size)`` makes one from a composed config; ``load_policy(path)`` rebuilds a
trained one from its checkpoint. Two APIs over the same weights:

- sequence (training): ``forward_sequence(frames)`` with frames float (B, T, 3, H, W) in [0, 1]
  -> scaled prediction (B, T) (curvature x label_scale) and every neuron's state (B, T, neurons);
- stateful step (closed loop): ``reset(B)`` then ``step(frames_uint8)`` per control step
  -> curvature (B,) in 1/m (float64) and neuron states (B, neurons) (float32).

The head may run under bf16 autocast and channels_last (synbench.perception.precision); its features
are cast to float32 before the cell, so the ODE state is always integrated in fp32.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
from torch import nn

from synbench.errors import UserError
from synbench.neurons import build_network
from synbench.perception.head import ConvHead
from synbench.perception.noise import noisy_frames
from synbench.perception.precision import Perf, resolve_perf

DEFAULT_LABEL_SCALE = 1000.0


class Policy(nn.Module):
    """ConvHead -> (float32) -> cell network -> scaled curvature. See the module docstring."""

    def __init__(self, head: ConvHead, net: nn.Module, perf: Perf, label_scale: float = DEFAULT_LABEL_SCALE):
        super().__init__()
        self.head = head
        self.net = net
        self.label_scale = float(label_scale)
        # the network's output is a normalised label z; scaled label = z * label_spread + label_center
        # (set from the training labels by synbench.training.init_output_map, stored in the checkpoint)
        self.register_buffer("label_center", torch.zeros(()))
        self.register_buffer("label_spread", torch.ones(()))
        self.perf = perf
        self._state: torch.Tensor | None = None
        #: the compiled head (synbench.perception.compiled.CompiledHead) when compile_head() made one
        self.compiled = None
        #: optional per-part timer of step() and forward_sequence() (dict part -> seconds, added to: input, head,
        #: cell), None = no timing
        self.timer: dict | None = None

    # ------------------------------------------------------------------ description
    @property
    def input_size(self) -> tuple[int, int]:
        """(H, W) of the frames the head takes."""
        return self.head.input_size

    @property
    def neurons(self) -> list[tuple[str, str]]:
        """(name, layer) per neuron, name ``x_<i>`` as in steps.parquet; a neuron listed in several
        layers (fully: "all" and "motor") gets the most specific one."""
        layer_of = ["" for _ in range(int(self.net.neurons))]
        for layer, idx in sorted(self.net.layers.items(), key=lambda kv: -len(kv[1])):
            for i in idx:
                layer_of[int(i)] = str(layer)
        return [(f"x_{i}", layer_of[i]) for i in range(len(layer_of))]

    def describe(self) -> str:
        c = self.net.counts() if hasattr(self.net, "counts") else {}
        h, w = self.input_size
        head_params = sum(p.numel() for p in self.head.parameters())
        return (f"{type(self.net).__name__} with {self.net.neurons} neurons ({', '.join(f'{k} {len(v)}' for k, v in self.net.layers.items())}), "
                f"{c.get('synapses', '?')} synapses, {c.get('params', '?')} cell params; "
                f"ConvHead {h}x{w} -> {self.head.out_features} features ({head_params} params); "
                f"output = curvature x {self.label_scale:g}; head path: {self.perf.describe()}"
                + (f", compiled ({self.compiled.kind})" if self.compiled is not None and self.compiled.active else ""))

    def compile_head(self, kind: str = "inference", strict: bool = False, cfg=None):
        """Run the head through torch.compile from now on (synbench.perception.compiled.CompiledHead):
        ``inference`` freezes the current weights (call it once they are final), ``training``
        compiles forward + backward. Returns the CompiledHead."""
        from synbench.perception.compiled import CompiledHead
        self.compiled = CompiledHead(self.head, self.perf, kind, strict, cfg)
        return self.compiled

    def for_group(self, world, group: int, episodes: int) -> "Policy":
        """A view for one noise group of the closed loop: the same modules (and compiled head),
        its own recurrent state. (A shallow copy: reset() gives it its own state tensor.)"""
        import copy
        view = copy.copy(self)
        view._state = None
        return view

    # ------------------------------------------------------------------ sequence API (training)
    def features(self, frames: torch.Tensor) -> torch.Tensor:
        """frames float (N, 3, H, W) in [0, 1] -> sensory features (N, head.out_features) in the cell's dtype (fp32)."""
        frames = frames.to(next(self.head.parameters()).dtype)   # no-op for the usual fp32 head
        if self.compiled is not None:
            u = self.compiled(self.perf.prepare_input(frames))
        else:
            with self.perf.autocast():
                u = self.head(self.perf.prepare_input(frames))
        # cells integrate in their own dtype (fp32) whatever the head's autocast precision
        return u.to(next(self.net.parameters()).dtype)

    def forward_sequence(self, frames: torch.Tensor, state: torch.Tensor | None = None,
                         return_state: bool = False):
        """frames float (B, T, 3, H, W) in [0, 1] -> y (B, T) scaled curvature, xs (B, T, neurons)
        [, final state (B, state_size)]. ``state=None`` starts from zeros."""
        b, t = frames.shape[:2]
        timer = self.timer
        t0 = time.perf_counter() if timer is not None else 0.0
        u = self.features(frames.reshape(b * t, *frames.shape[2:])).reshape(b, t, -1)
        if timer is not None:
            t1 = time.perf_counter()
            timer["head"] = timer.get("head", 0.0) + (t1 - t0)
        y, xs, state = self.net(u, state)
        y = y[..., 0] * self.label_spread + self.label_center
        if timer is not None:
            timer["cell"] = timer.get("cell", 0.0) + (time.perf_counter() - t1)
        return (y, xs, state) if return_state else (y, xs)

    forward = forward_sequence

    # ------------------------------------------------------------------ step API (closed loop)
    def reset(self, batch_size: int) -> None:
        """Zero state for ``batch_size`` independent cars."""
        p = next(self.net.parameters())
        self._state = self.net.initial_state(int(batch_size), device=p.device, dtype=p.dtype)

    @torch.no_grad()
    def step(self, frames, noise_std: float = 0.0, generators: list[torch.Generator] | None = None,
             perturb=None):
        """frames uint8 (B, H, W, 3) RGB (numpy or torch) -> kappa (B,) float64 1/m, x (B, neurons) float32.

        Noise N(0, noise_std^2) is added to the [0, 1] frame before standardisation (per-row
        ``generators`` make a car's noise independent of its batch); ``perturb`` (a camera corruption of
        synbench.perception.corruptions: float (B, 3, H, W) in [0, 1] -> the same) is applied after it.
        Call ``reset(B)`` first.
        """
        if tuple(frames.shape[1:3]) != self.input_size or frames.ndim != 4 or frames.shape[-1] != 3:
            raise ValueError(f"frames of shape {tuple(frames.shape)} do not match the policy's input size "
                             f"{self.input_size} (expected uint8 (B, {self.input_size[0]}, {self.input_size[1]}, 3))")
        if self._state is None or self._state.shape[0] != frames.shape[0]:
            raise ValueError(f"call reset({frames.shape[0]}) before step() "
                             f"(state is for {None if self._state is None else self._state.shape[0]} cars)")
        return self.advance(self.inputs(frames, noise_std, generators, perturb))

    def inputs(self, frames, noise_std: float = 0.0, generators=None, perturb=None) -> torch.Tensor:
        """uint8 frames (B, H, W, 3) -> float (B, 3, H, W) in [0, 1] with the step's noise and corruption, on the
        policy's device: what :meth:`advance` takes (timed as ``input``)."""
        timer = self.timer
        t0 = time.perf_counter() if timer is not None else 0.0
        x = noisy_frames(frames, float(noise_std), generators, device=next(self.net.parameters()).device)
        if perturb is not None:
            x = perturb(x)
        if timer is not None:
            timer["input"] = timer.get("input", 0.0) + (time.perf_counter() - t0)
        return x

    @torch.no_grad()
    def advance(self, x: torch.Tensor, rows: torch.Tensor | None = None):
        """One step from frames already in [0, 1] with their noise and corruption: x float (B, 3, H, W) ->
        kappa (B,) float64 1/m, x (B, neurons) float32. ``rows`` (B,) int64: which of the cars of ``reset``
        these frames are (their states advance, the others' stay); None: all of them, in order."""
        timer = self.timer
        t0 = time.perf_counter() if timer is not None else 0.0
        u = self.features(x)
        if timer is not None:
            t1 = time.perf_counter()
            timer["head"] = timer.get("head", 0.0) + (t1 - t0)
        if rows is None:
            y, xs, self._state = self.net.step(u, self._state)
        else:
            y, xs, state = self.net.step(u, self._state[rows])
            self._state[rows] = state
        y = y[:, 0].double() * self.label_spread.double() + self.label_center.double()
        kappa = y.cpu().numpy() / self.label_scale
        xs = xs.float().cpu().numpy()
        if timer is not None:
            timer["cell"] = timer.get("cell", 0.0) + (time.perf_counter() - t1)
        return kappa, xs


# ---------------------------------------------------------------------- construction
def head_from_cfg(cfg, input_size) -> ConvHead:
    """ConvHead with cfg.train.head's layers and k (docs/science.md §3 defaults when the keys are absent)."""
    hc = cfg.get("train", {}).get("head", {}) or {}
    kwargs: dict[str, Any] = {}
    if hc.get("layers") is not None:
        kwargs["layers"] = [tuple(int(v) for v in l) for l in hc["layers"]]
    if hc.get("k") is not None:
        kwargs["k"] = int(hc["k"])
    return ConvHead(input_size=input_size, **kwargs)


def build_policy(cfg, input_size, device: torch.device | str = "cpu") -> Policy:
    """Head + build_network(cfg.model, cfg.wiring, cfg.size, seed=cfg.seed) on ``device``.

    Seeds torch from cfg.seed first, so the same config gives the same initial weights.
    """
    torch.manual_seed(int(cfg.seed))
    device = torch.device(device)
    head = head_from_cfg(cfg, input_size)
    net = build_network(cfg.model, cfg.wiring, int(cfg.size), sensory_size=head.out_features, output_size=1,
                        seed=int(cfg.seed))
    label_scale = float(cfg.get("train", {}).get("label_scale", DEFAULT_LABEL_SCALE))
    perf = resolve_perf(cfg.get("precision", "fp32"), cfg.get("memory_format", "contiguous"), device)
    policy = Policy(head, net, perf, label_scale).to(device)
    policy.head = perf.prepare(policy.head)
    return policy


def wiring_lists(net) -> list | None:
    """The network's adjacency as nested lists (for the checkpoint), None if it has no wiring."""
    w = getattr(net, "wiring", None)
    adj = getattr(w, "adjacency", None)
    return None if adj is None else np.asarray(adj).astype(int).tolist()


def load_policy(path: str | Path, device: torch.device | str = "cpu", precision: str | None = None,
                memory_format: str | None = None) -> Policy:
    """Rebuild the policy stored in a train checkpoint (checkpoint.pt or last.pt) on ``device``.

    The head path (precision, memory_format) is the checkpoint's unless given. Raises UserError if the
    file is missing or not a synbench checkpoint, or if the rebuilt wiring differs from the stored one.
    """
    from omegaconf import OmegaConf

    from synbench.io import load_checkpoint

    path = Path(path)
    ckpt = load_checkpoint(path)
    missing = [k for k in ("model", "config", "input_size") if k not in ckpt]
    if missing:
        raise UserError(f"{path}: not a synbench checkpoint (lacks {', '.join(missing)})")
    cfg = OmegaConf.create(ckpt["config"])
    if precision is not None:
        cfg.precision = precision
    if memory_format is not None:
        cfg.memory_format = memory_format
    policy = build_policy(cfg, tuple(ckpt["input_size"]), device=device)
    stored = ckpt.get("wiring")
    if stored is not None and wiring_lists(policy.net) != stored:
        raise UserError(f"{path}: the stored wiring differs from the one rebuilt from its config "
                        "(was the checkpoint made by another synbench version?)")
    state = dict(ckpt["model"])
    for k in ("label_center", "label_spread"):   # checkpoints from before label normalisation: identity
        state.setdefault(k, getattr(policy, k).detach().cpu())
    policy.load_state_dict(_to_device(state, device))
    policy.world = ckpt.get("world")   # the world contract (synbench.contract); None in older checkpoints
    return policy.eval()


def _to_device(state: Mapping[str, torch.Tensor], device) -> dict:
    return {k: v.to(device) for k, v in state.items()}
