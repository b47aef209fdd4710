"""The compiled perception path (cfg.perf, docs/decisions.md D30): torch.compile of the conv head.

``perf.compile``: ``false`` eager always; ``true`` compile, and a compile failure is a UserError;
``auto`` compile where the stage's head sees at least ``perf.auto_min_frames`` frames (the
break-even of a warm-cache compile against what it saves, see conf/perf/default.yaml), and fall
back to eager with one warning line where compiling fails. The smoke preset sets ``false``.

Two kinds of graph, both of the same function (autocast where the Perf has bf16, head, float32):

- ``inference``: inductor ``freezing`` (weights folded in as constants, conv weights pre-packed for
  oneDNN): for closed loop, evaluate and saliency, under no_grad/inference_mode. A frozen graph
  does not see later weight updates, so it is only made for a policy whose weights are final.
- ``training``: forward + backward compiled by AOTAutograd, no freezing (the weights change every
  step). Only the head is compiled; the cell (its own fused kernel / custom autograd Function)
  stays eager.

Compiled artifacts go to inductor's on-disk caches (FX graph cache, AOTAutograd cache) under
:func:`cache_dir`, so the next process compiling the same head shape loads them (measured on the
2-core bf16 CPU, 78x200 batch 125 frozen: 21.7 s cold, 2.5 s from the cache, also for other weights).
"""
from __future__ import annotations

import os
import time
import types
from pathlib import Path
from typing import Callable

import torch
from torch import nn

from synbench import console
from synbench.errors import UserError
from synbench.perception.precision import Perf

MODES = ("auto", "true", "false")
KINDS = ("inference", "training")
DEFAULT_MIN_FRAMES = 20000


def perf_cfg(cfg) -> dict:
    """cfg.perf as a plain dict ({} when the group is absent, e.g. an old checkpoint's config)."""
    p = cfg.get("perf") if cfg is not None else None
    return dict(p) if p else {}


def compile_mode(cfg) -> str:
    """cfg.perf.compile normalised to auto | true | false (YAML may give a bool)."""
    v = perf_cfg(cfg).get("compile", "auto")
    v = {True: "true", False: "false"}.get(v, v) if isinstance(v, bool) else str(v).lower()
    if v not in MODES:
        raise UserError(f"config key perf.compile={v!r} is not valid; valid: {', '.join(MODES)}")
    return v


def decide(cfg, frames: int) -> tuple[bool, str]:
    """(compile?, why) for a stage whose head will see ``frames`` frames."""
    mode = compile_mode(cfg)
    if mode != "auto":
        return mode == "true", f"perf.compile={mode}"
    n = int(perf_cfg(cfg).get("auto_min_frames", DEFAULT_MIN_FRAMES))
    big = int(frames) >= n
    return big, f"perf.compile=auto: {int(frames)} frames {'>=' if big else '<'} perf.auto_min_frames={n}"


def cache_dir(cfg=None) -> Path:
    """Inductor's cache folder: cfg.perf.cache_dir, else $TORCHINDUCTOR_CACHE_DIR, else
    $XDG_CACHE_HOME/synbench/inductor (~/.cache/synbench/inductor)."""
    d = perf_cfg(cfg).get("cache_dir")
    if d:
        return Path(str(d)).expanduser()
    if os.environ.get("TORCHINDUCTOR_CACHE_DIR"):
        return Path(os.environ["TORCHINDUCTOR_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "synbench" / "inductor"


def setup_cache(cfg=None) -> Path:
    """Point inductor at :func:`cache_dir` (before the first compile) with its on-disk caches on."""
    d = cache_dir(cfg)
    d.mkdir(parents=True, exist_ok=True)
    os.environ["TORCHINDUCTOR_CACHE_DIR"] = str(d)
    import torch._inductor.config as ic
    import torch._functorch.config as fc
    import torch._dynamo.config as dc
    ic.fx_graph_cache = True
    fc.enable_autograd_cache = True
    # every CompiledHead is a new function object over the same code: each compiles (from the cache)
    # once; the default limit (8) would send the 9th head of a process (e.g. bench simulate's five
    # networks, twice each with a dynamic batch) back to eager without telling
    for name in ("recompile_limit", "cache_size_limit"):
        if hasattr(dc, name):
            setattr(dc, name, max(int(getattr(dc, name)), 256))
    return d


class CompiledHead:
    """Callable x (B, 3, H, W) prepared by ``perf.prepare_input`` -> features (B, F) float32.

    Compiles on the first call (``compile_s`` records how long that call took: trace + compile, or
    the cache load). A failure while compiling or running the compiled graph falls back to eager
    with one warning line (``strict=False``) or raises UserError (``strict=True``, perf.compile=true).
    Frames whose size does not match the head go to the eager head, which names both sizes.
    """

    def __init__(self, head: nn.Module, perf: Perf, kind: str = "inference", strict: bool = False, cfg=None):
        if kind not in KINDS:
            raise ValueError(f"kind {kind!r}; valid: {', '.join(KINDS)}")
        self.head, self.perf, self.kind, self.strict = head, perf, kind, bool(strict)
        self.compile_s: float | None = None
        self.failed: str | None = None
        setup_cache(cfg)
        self._fn: Callable | None = torch.compile(self._own_code(), dynamic=None,
                                                  options={"freezing": kind == "inference"})

    def _own_code(self) -> Callable:
        """``self._eager`` over a code object of its own: dynamo keeps compiled graphs, guards and
        the recompile count per code object, so each CompiledHead's frozen graph is its own (its
        compile loads from the on-disk cache after the first) and never counts against another's."""
        f = type(self)._eager
        code = f.__code__.replace(co_name=f"_eager_{id(self):x}")
        return types.MethodType(types.FunctionType(code, f.__globals__, code.co_name, f.__defaults__,
                                                   f.__closure__), self)

    def _eager(self, x: torch.Tensor) -> torch.Tensor:
        with self.perf.autocast():
            y = self.head(x)
        return y.float()

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        if self._fn is None or tuple(x.shape[-2:]) != tuple(self.head.input_size):
            return self._eager(x)
        t0 = time.perf_counter() if self.compile_s is None else 0.0
        try:
            y = self._fn(x)
        except Exception as e:   # noqa: BLE001 - any compiler error: eager, or a clear stop when asked
            why = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
            if self.strict:
                raise UserError(f"perf.compile=true: compiling the conv head ({self.kind}) failed ({why}); "
                                "set perf.compile=false to run eager") from None
            self._fn, self.failed = None, why
            console.err.print(f"[yellow]warning[/] compiling the conv head ({self.kind}) failed ({why}); "
                              "running it eager", soft_wrap=True)
            return self._eager(x)
        if self.compile_s is None:
            self.compile_s = time.perf_counter() - t0
        return y

    @property
    def active(self) -> bool:
        """True while the compiled graph is in use (False after a fallback)."""
        return self._fn is not None
