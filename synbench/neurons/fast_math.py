"""The numba pieces every fused cell kernel shares: whether numba is here (:func:`available`), the registry
Network looks a kernel up in (:data:`KERNELS`), and the scalar functions the kernels inline (e^-a, the
sigmoid and tanh, in float32 and float64, arithmetic only so that the batch loops around them vectorise).

The kernel modules (synbench.neurons.fast: the chemical-synapse cells; fast_dense: the electrical and dense
cells) import this one and register into KERNELS; this one imports neither, so they form no import loop.
"""
from __future__ import annotations

import numpy as np

try:
    import numba
    from llvmlite import ir
    from numba import njit, types
    from numba.extending import intrinsic, overload
except ImportError:  # pragma: no cover - numba is the optional "fast" extra
    numba = None


def available() -> bool:
    return numba is not None


# (cell name, solver name) -> fn(cell, u (B, T, n) mapped input, x0 (B, state), dt, unfolds, eps) -> (B, T, state).
# Network._fast_sequence looks the running cell up here; modules with further kernels register into it.
KERNELS: dict = {}

if numba is not None:
    _POW2 = 2.0 ** -np.arange(128.0)        # 2^-k, k = 0..127: the exponent step of _exp_neg
    _JIT = dict(cache=True, error_model="numpy", fastmath={"contract"})   # contract: a*b+c may be one FMA

    @njit(inline="always", **_JIT)
    def _exp_neg(a):
        """e^-a for a >= 0 (a > 87 is taken as 87: e^-87 ~ 1.6e-38), to ~1 ulp in float64. Arithmetic only
        (Cody-Waite reduction, degree-13 Taylor, 2^-k from a table), so the batch loops around it vectorise;
        numba's np.exp is a scalar libm call (no SVML here) and was most of the forward pass."""
        a = min(a, 87.0)
        k = np.floor(a * 1.4426950408889634 + 0.5)
        r = k * 6.93147180369123816490e-01 - a + k * 1.90821492927058770002e-10   # -(a - k ln 2), |r| <= 0.35
        p = 1.0 / 6227020800.0
        for c in (1.0 / 479001600.0, 1.0 / 39916800.0, 1.0 / 3628800.0, 1.0 / 362880.0, 1.0 / 40320.0,
                  1.0 / 5040.0, 1.0 / 720.0, 1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0):
            p = p * r + c
        return p * _POW2[np.int64(k) & 127]      # & 127: a NaN input stays NaN, never reads past the table

    @intrinsic
    def _f32_from_bits(typingctx, bits):
        """The float32 whose IEEE bits are the int32 ``bits`` (an LLVM bitcast: vectorises, unlike a table)."""
        return types.float32(types.int32), lambda context, builder, sig, args: builder.bitcast(args[0], ir.FloatType())

    @njit(inline="always", **_JIT)
    def _exp_neg32(a):
        """e^-a in float32 for a >= 0 (a > 87 taken as 87), to ~2 ulp: float32 arithmetic throughout, so the batch
        loops run 8 lanes wide (twice _exp_neg's 4) on a degree-7 Taylor polynomial (r^8/8! < 6e-9 for
        |r| <= 0.35), with Cephes' two-part ln 2 and 2^-k built from its bits."""
        f = np.float32
        a = min(a, f(87.0))
        k = np.floor(a * f(1.44269504) + f(0.5))
        r = k * f(0.693359375) - a + k * f(-2.12194440e-4)
        p = ((((((f(1.0 / 5040.0) * r + f(1.0 / 720.0)) * r + f(1.0 / 120.0)) * r + f(1.0 / 24.0)) * r + f(1.0 / 6.0))
              * r + f(0.5)) * r + f(1.0)) * r + f(1.0)     # written out: a loop here trips numba's inliner
        return p * _f32_from_bits((np.int32(127) - (np.int32(k) & np.int32(127))) << np.int32(23))

    def _is32(t) -> bool:
        return isinstance(t, types.Float) and t.bitwidth == 32

    def _exp_neg_any(a):   # pragma: no cover - names for numba's overloads below; never called from Python
        raise NotImplementedError

    def _as(z, v):         # pragma: no cover
        raise NotImplementedError

    @overload(_exp_neg_any, inline="always", jit_options=dict(error_model="numpy", fastmath={"contract"}))
    def _exp_neg_any_impl(a):
        """float32 argument -> _exp_neg32, anything else -> _exp_neg (float64)."""
        return (_exp_neg32 if _is32(a) else _exp_neg).py_func

    @overload(_as, inline="always")
    def _as_impl(z, v):
        """The constant v in z's type: a bare 1.0 would turn a float32 expression into float64."""
        return (lambda z, v: np.float32(v)) if _is32(z) else (lambda z, v: np.float64(v))

    @njit(inline="always", **_JIT)
    def _sigmoid(z):
        """S(z) in z's precision (float32: _exp_neg32). No cancellation: 1 / (1 + e) and e / (1 + e), e <= 1."""
        e = _exp_neg_any(abs(z))
        one = _as(z, 1.0)
        s = one / (one + e)
        return s if z >= _as(z, 0.0) else e * s

    @njit(inline="always", **_JIT)
    def _tanh(z):
        """tanh z in float64 whatever z's type: 1 - e loses bits near z = 0, which float32 cannot spare."""
        e = _exp_neg(2.0 * abs(z))
        t = (1.0 - e) / (1.0 + e)
        return t if z >= 0 else -t
