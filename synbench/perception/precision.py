"""Precision and memory-format choice for the conv head (cfg.precision, cfg.memory_format).

``resolve_perf(cfg.precision, cfg.memory_format, device)`` returns a :class:`Perf` that the train,
simulate and saliency stages use the same way::

    perf = resolve_perf(cfg.precision, cfg.memory_format, device)
    head = perf.prepare(head)                      # conv weights in the chosen layout
    with perf.autocast():
        feats = head(perf.prepare_input(frames))   # (B, 3, H, W) float in [0, 1]
    feats = perf.features(feats)                   # always float32 before the cell

Only the head runs under autocast. The cells (ODE solvers, LSTM) keep float32 state and run
outside the autocast region: bf16 has an 8-bit mantissa, and an unfolded ODE accumulates its
state over many small steps, which bf16 rounding would bias. ``perf.features`` casts the head's
output to float32 (under CPU autocast the per-filter dense's matmul returns bfloat16).

``auto``: bf16 autocast on CUDA GPUs that support bf16 and on CPUs with native bf16 arithmetic
(``avx512_bf16`` or ``amx_bf16`` in /proc/cpuinfo, or oneDNN reporting bf16 support); float32
otherwise, because on CPUs without those instructions oneDNN emulates bf16 and is several times
*slower* than float32 (measured on this AVX2-only EPYC, batch 64 at 78x200: 5.6x slower
forward, 6.2x slower forward+backward than fp32 channels_last). channels_last is used
for ``auto`` on CPU and CUDA: oneDNN and cuDNN run NHWC convolutions without reorders, and frames
decoded from uint8 (B, H, W, 3) are already NHWC in memory, so the first conv needs no transpose.
"""
from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from synbench.errors import UserError

PRECISIONS = ("auto", "fp32", "bf16")
MEMORY_FORMATS = ("auto", "channels_last", "contiguous")
#: CPU flags (Linux /proc/cpuinfo names) that mean native bf16 dot products
BF16_CPU_FLAGS = ("avx512_bf16", "amx_bf16")


def cpu_flags(cpuinfo: str | Path = "/proc/cpuinfo") -> set[str]:
    """The feature flags of the first CPU listed in ``cpuinfo`` (empty set where unreadable)."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith("flags") and ":" in line:
            return set(line.split(":", 1)[1].split())
    return set()


def _onednn_bf16() -> bool:
    """oneDNN's own check (private but present since torch 1.13): True only with a native bf16 path."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def cpu_bf16(cpuinfo: str | Path = "/proc/cpuinfo") -> tuple[bool, str]:
    """(native bf16 on this CPU?, why) from the CPU flags, falling back to oneDNN's own check."""
    found = sorted(f for f in BF16_CPU_FLAGS if f in cpu_flags(cpuinfo))
    if found:
        return True, f"CPU has {'+'.join(found)}"
    if _onednn_bf16():
        return True, "oneDNN reports native bf16"
    return False, f"CPU lacks {' and '.join(BF16_CPU_FLAGS)}: bf16 would be emulated, slower than fp32"


@dataclass(frozen=True)
class Perf:
    """A resolved precision / layout choice for one device.

    dtype: torch.bfloat16 for bf16 autocast, None for plain float32.
    channels_last: conv weights and 4-D inputs in NHWC memory layout (values unchanged).
    """

    device: torch.device
    dtype: torch.dtype | None
    channels_last: bool
    reason: str = ""

    @property
    def memory_format(self) -> torch.memory_format:
        return torch.channels_last if self.channels_last else torch.contiguous_format

    def prepare(self, module: nn.Module) -> nn.Module:
        """``module`` on the device with its 4-D (conv) weights in the chosen layout; returns it.

        Parameters stay float32 (autocast casts per op), so optimiser state and checkpoints are
        the same whichever precision trained them.
        """
        module = module.to(self.device)
        return module.to(memory_format=self.memory_format) if self.channels_last else module

    def prepare_input(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) float frames -> same values on the device in the head's layout (no copy
        where it already is, e.g. frames permuted from uint8 (B, H, W, 3))."""
        x = x.to(self.device, non_blocking=True)
        if x.dim() == 4:
            return x.contiguous(memory_format=self.memory_format)
        return x

    def autocast(self) -> contextlib.AbstractContextManager:
        """torch.autocast(device type, bf16) when bf16 is on, a nullcontext otherwise. Wrap the
        head only, never the cell."""
        if self.dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=self.dtype)

    @staticmethod
    def features(y: torch.Tensor) -> torch.Tensor:
        """The head's output (B, F) as float32, what every cell takes."""
        return y.float()

    def describe(self) -> str:
        """One line, e.g. "bf16 autocast + channels_last (CPU has avx512_bf16)"."""
        p = "bf16 autocast" if self.dtype is not None else "fp32"
        m = "channels_last" if self.channels_last else "contiguous"
        return f"{p} + {m} on {self.device.type}" + (f" ({self.reason})" if self.reason else "")


def resolve_perf(precision: str, memory_format: str, device: torch.device | str = "cpu",
                 cpuinfo: str | Path = "/proc/cpuinfo") -> Perf:
    """Resolve cfg.precision (auto|fp32|bf16) and cfg.memory_format (auto|channels_last|contiguous)
    for ``device``; unknown values raise UserError naming the key."""
    precision, memory_format = str(precision), str(memory_format)
    if precision not in PRECISIONS:
        raise UserError(f"config key precision={precision!r} is not valid; valid: {', '.join(PRECISIONS)}")
    if memory_format not in MEMORY_FORMATS:
        raise UserError(f"config key memory_format={memory_format!r} is not valid; valid: {', '.join(MEMORY_FORMATS)}")
    device = torch.device(device)
    if device.type == "cuda":
        native = torch.cuda.is_available() and torch.cuda.is_bf16_supported()
        why = "GPU supports bf16" if native else "GPU lacks bf16"
    elif device.type == "cpu":
        native, why = cpu_bf16(cpuinfo)
    else:
        native, why = False, f"no bf16 policy for device type {device.type}"
    if precision == "auto":
        dtype = torch.bfloat16 if native else None
    elif precision == "bf16":
        dtype = torch.bfloat16
        if not native:
            why = f"bf16 requested; {why}"
    else:
        dtype, why = None, "fp32 requested"
    channels_last = memory_format == "channels_last" or (memory_format == "auto" and device.type in ("cpu", "cuda"))
    return Perf(device=device, dtype=dtype, channels_last=channels_last, reason=why)


def perf_from_cfg(cfg, device: torch.device | str = "cpu") -> Perf:
    """``resolve_perf(cfg.precision, cfg.memory_format, device)`` for a composed config."""
    return resolve_perf(cfg.get("precision", "auto"), cfg.get("memory_format", "auto"), device)
