"""A fused kernel for the ``ltc`` cell with the ``fused`` solver: whole sequence, forward and analytic backward.

Why: an LTC step is ~10 tiny tensor ops per unfold; at 32 steps x 6 unfolds eager PyTorch spends its time
in per-op (and autograd) overhead, not arithmetic (~20x an LSTM of the same size). Here the synapses are
packed as lists (src, dst, params) over the wiring's non-zero entries only, the sensory terms are
computed once per frame, and a numba loop runs the unfolds; the backward pass re-walks the unfolds in
reverse with the exact derivative of x <- (c x + N) / (c + D + eps). Same math as
synbench.neurons.cells.LTC + solvers.fused (tests check both against ncps and gradcheck).

CPU tensors only (float32 or float64); without numba, or on another device, Network uses the torch path.
"""
from __future__ import annotations

import numpy as np
import torch

try:
    import numba
    from numba import njit
except ImportError:  # pragma: no cover - numba is the optional "fast" extra
    numba = None


def available() -> bool:
    return numba is not None


# (cell name, solver name) -> fn(cell, u (B, T, n) mapped input, x0 (B, state), dt, unfolds, eps) -> (B, T, state).
# Network._fast_sequence looks the running cell up here; modules with further kernels register into it.
KERNELS: dict = {}


if numba is not None:
    # Layout: the batch is the innermost (contiguous) axis of every array, so each synapse's work is one
    # stride-1 loop over the batch instead of a scattered scalar update per (sample, synapse); the
    # per-sample loop overhead and the scattered reads were most of the time with (B, T, ...) layouts.
    @njit(cache=True, error_model="numpy")
    def _sensory_z(u, ss, ssig, smu):
        """Sigmoid arguments sigma (u_j - mu) of the sensory synapses, (T, Ks, B), from u (T, n, B). The
        sigmoid itself is left to torch: its vectorised exp beats numba's scalar libm call several times."""
        T, n, B = u.shape
        KS = ss.shape[0]
        Z = np.empty((T, KS, B), dtype=u.dtype)
        for t in range(T):
            for k in range(KS):
                s, sg, mu = ss[k], ssig[k], smu[k]
                for b in range(B):
                    Z[t, k, b] = sg * (u[t, s, b] - mu)
        return Z

    @njit(cache=True, error_model="numpy")
    def _forward(AS, x0, sd, swe, sw, rs, rd, rwe, rw, rsig, rmu, cm, gl, vl, dt, unfolds, eps):
        """AS (T, Ks, B) sensory synapse activations S(sigma (u_j - mu)), x0 (m, B); swe = sw * se, rwe = rw * re.
        Returns X (T, m, B) after each frame and, for the backward pass, XU (T, unfolds, m, B): the state
        before each unfold, A (T, unfolds, K, B): recurrent activations, DEN (T, unfolds, m, B): denominators."""
        T, KS, B = AS.shape
        m = x0.shape[0]
        K = rs.shape[0]
        X = np.empty((T, m, B), dtype=AS.dtype)
        XU = np.empty((T, unfolds, m, B), dtype=AS.dtype)
        A = np.empty((T, unfolds, K, B), dtype=AS.dtype)
        DEN = np.empty((T, unfolds, m, B), dtype=AS.dtype)
        x = x0.copy()
        nr = np.empty((m, B), dtype=AS.dtype)
        dr = np.empty((m, B), dtype=AS.dtype)
        ns = np.empty((m, B), dtype=AS.dtype)
        ds = np.empty((m, B), dtype=AS.dtype)
        z = np.empty(B, dtype=AS.dtype)  # the input's precision: float32 runs expf, like torch in float32
        c = cm / dt                       # loop invariant
        for t in range(T):
            for i in range(m):            # sensory terms and the leak are constant over the unfolds
                ns[i, :] = gl[i] * vl[i]
                ds[i, :] = c[i] + gl[i] + eps
            for k in range(KS):
                d = sd[k]
                for b in range(B):
                    a = AS[t, k, b]
                    ns[d, b] += swe[k] * a
                    ds[d, b] += sw[k] * a
            for q in range(unfolds):
                XU[t, q] = x
                nr[:] = ns
                dr[:] = ds
                for k in range(K):
                    s, d = rs[k], rd[k]
                    sg, mu = rsig[k], rmu[k]
                    for b in range(B):
                        z[b] = sg * (x[s, b] - mu)
                    for b in range(B):    # the libm exp call is scalar; the loops around it vectorise
                        z[b] = 1.0 / (1.0 + np.exp(-z[b]))
                    for b in range(B):
                        A[t, q, k, b] = z[b]
                        nr[d, b] += rwe[k] * z[b]
                        dr[d, b] += rw[k] * z[b]
                for i in range(m):
                    for b in range(B):
                        DEN[t, q, i, b] = dr[i, b]
                        # x[i] feeds nr/dr only through the sums above, already taken: in place is safe
                        x[i, b] = (c[i] * x[i, b] + nr[i, b]) / dr[i, b]
            X[t] = x
        return X, XU, A, DEN

    @njit(cache=True, error_model="numpy")
    def _backward(gX, u, X, XU, A, AS, DEN, ss, sd, sw, ssig, smu, se, rs, rd, rw, rsig, rmu, re, cm, gl, vl, dt):
        """Reverse mode through x' = (c x + g_l v_l + N_r + N_s) / D, D = c + g_l + D_r + D_s + eps, per unfold.
        gX, X (T, m, B); u (T, n, B); other arrays as returned by _forward. Returns gu (T, n, B), gx0 (m, B)
        and the parameter gradients (per synapse / per neuron)."""
        T, unfolds, m, B = XU.shape
        K, KS = rs.shape[0], ss.shape[0]
        dt_ = X.dtype
        gu = np.zeros_like(u)
        # per-(synapse, sample) accumulators, summed over the batch once at the end: a scalar running sum in
        # the batch loop would be a strict-order reduction, which LLVM may not vectorise without fastmath
        s_sw = np.zeros((KS, B), dt_); s_ssig = np.zeros((KS, B), dt_); s_smu = np.zeros((KS, B), dt_)
        s_se = np.zeros((KS, B), dt_)
        s_rw = np.zeros((K, B), dt_); s_rsig = np.zeros((K, B), dt_); s_rmu = np.zeros((K, B), dt_)
        s_re = np.zeros((K, B), dt_)
        s_cm = np.zeros((m, B), dt_); s_gl = np.zeros((m, B), dt_); s_vl = np.zeros((m, B), dt_)
        gx = np.zeros((m, B), dtype=dt_)
        gnew = np.empty((m, B), dtype=dt_)
        gN = np.empty((m, B), dtype=dt_)
        gD = np.empty((m, B), dtype=dt_)
        gns = np.empty((m, B), dtype=dt_)
        gds = np.empty((m, B), dtype=dt_)
        c = cm / dt
        for t in range(T - 1, -1, -1):
            gx += gX[t]
            gns[:] = 0.0
            gds[:] = 0.0
            for q in range(unfolds - 1, -1, -1):
                x = XU[t, q]
                xn = XU[t, q + 1] if q + 1 < unfolds else X[t]
                for i in range(m):
                    ci = c[i]
                    for b in range(B):
                        n_ = gx[i, b] / DEN[t, q, i, b]      # dx'/dnum = 1/D
                        d_ = -n_ * xn[i, b]                  # dx'/dD = -x'/D
                        gN[i, b] = n_
                        gD[i, b] = d_
                        gnew[i, b] = ci * n_
                        s_cm[i, b] += x[i, b] * n_ + d_
                        gns[i, b] += n_
                        gds[i, b] += d_
                for k in range(K):
                    s, d = rs[k], rd[k]
                    w, e, sg, mu = rw[k], re[k], rsig[k], rmu[k]
                    for b in range(B):
                        a = A[t, q, k, b]
                        gws = gN[d, b] * e + gD[d, b]
                        s_re[k, b] += gN[d, b] * a
                        s_rw[k, b] += gws * a
                        gz = gws * w * a * (1.0 - a)
                        s_rsig[k, b] += gz * (x[s, b] - mu)
                        s_rmu[k, b] += gz
                        gnew[s, b] += gz * sg
                gx[:] = gnew
            for i in range(m):            # leak terms, summed over the unfolds
                for b in range(B):
                    s_gl[i, b] += vl[i] * gns[i, b] + gds[i, b]
                    s_vl[i, b] += gl[i] * gns[i, b]
            for k in range(KS):
                s, d = ss[k], sd[k]
                w, e, sg, mu = sw[k], se[k], ssig[k], smu[k]
                for b in range(B):
                    a = AS[t, k, b]
                    gws = gns[d, b] * e + gds[d, b]
                    s_se[k, b] += gns[d, b] * a
                    s_sw[k, b] += gws * a
                    gz = gws * w * a * (1.0 - a)
                    s_ssig[k, b] += gz * (u[t, s, b] - mu)
                    s_smu[k, b] += gz
                    gu[t, s, b] += gz * sg
        g_sw = s_sw.sum(axis=1); g_ssig = s_ssig.sum(axis=1); g_smu = -ssig * s_smu.sum(axis=1)
        g_se = sw * s_se.sum(axis=1)
        g_rw = s_rw.sum(axis=1); g_rsig = s_rsig.sum(axis=1); g_rmu = -rsig * s_rmu.sum(axis=1)
        g_re = rw * s_re.sum(axis=1)
        g_cm = s_cm.sum(axis=1) / dt; g_gl = s_gl.sum(axis=1); g_vl = s_vl.sum(axis=1)
        return gu, gx, g_sw, g_ssig, g_smu, g_se, g_rw, g_rsig, g_rmu, g_re, g_cm, g_gl, g_vl


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().contiguous().numpy()


class _LTCSequence(torch.autograd.Function):
    """(u, x0, sensory and recurrent synapse params, cm, gl, vl) -> X (B, T, m); analytic backward."""

    @staticmethod
    def forward(ctx, u, x0, sw, ssig, smu, se, rw, rsig, rmu, re, cm, gl, vl, idx, dt, unfolds, eps):
        ss, sd, rs, rd = idx
        p = [_np(t) for t in (sw, ssig, smu, se, rw, rsig, rmu, re, cm, gl, vl)]
        un = u.detach().permute(1, 2, 0).numpy().copy()            # (T, n, B), batch innermost; saved, so a copy
        AS = torch.sigmoid_(torch.from_numpy(_sensory_z(un, ss, p[1], p[2]))).numpy()
        X, XU, A, DEN = _forward(AS, _np(x0.T), sd, p[0] * p[3], p[0], rs, rd, p[4] * p[7], p[4], p[5], p[6],
                                 *p[8:], dt, unfolds, eps)
        ctx.saved = (un, X, XU, A, AS, DEN, idx, p, dt)
        return torch.from_numpy(X).permute(2, 0, 1).contiguous()   # (B, T, m), a copy: X stays private

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gX):
        un, X, XU, A, AS, DEN, (ss, sd, rs, rd), p, dt = ctx.saved
        gXT = _np(gX.permute(1, 2, 0)).astype(X.dtype, copy=False)
        gu, gx0, *g = _backward(gXT, un, X, XU, A, AS, DEN, ss, sd, *p[:4], rs, rd, *p[4:], dt)
        gu = torch.from_numpy(gu).permute(2, 0, 1)
        return (gu, torch.from_numpy(gx0).T, *(torch.from_numpy(a) for a in g), None, None, None, None)


def _synapses(cell) -> tuple:
    """Synapse lists (rs, rd, ss, sd) of the (fixed) wiring masks, as numpy and torch indices, cached on the cell."""
    cache = getattr(cell, "_fast_cache", None)
    if cache is None:
        rs, rd = torch.nonzero(cell.mask.cpu(), as_tuple=True)
        ss, sd = torch.nonzero(cell.sensory_mask.cpu(), as_tuple=True)
        cache = cell._fast_cache = (tuple(i.numpy().astype(np.int64) for i in (ss, sd, rs, rd)), (rs, rd), (ss, sd))
    return cache


def ltc_sequence(cell, u: torch.Tensor, x0: torch.Tensor, dt: float, unfolds: int, eps: float) -> torch.Tensor:
    """States after each frame (B, T, m) of the fused-solver LTC ``cell`` on mapped input u (B, T, n)."""
    dtype = u.dtype
    if dtype not in (torch.float32, torch.float64):
        u = u.float()
    idx, R, S = _synapses(cell)
    take = lambda p, ij: p[ij].to(u.dtype)   # noqa: E731 - parameter values at the synapses
    out = _LTCSequence.apply(
        u.contiguous(), x0.to(u.dtype).contiguous(),
        take(cell.pos(cell.sensory_w), S), take(cell.sensory_sigma, S), take(cell.sensory_mu, S),
        take(cell.sensory_erev, S),
        take(cell.pos(cell.w), R), take(cell.sigma, R), take(cell.mu, R), take(cell.erev, R),
        cell.pos(cell.cm).to(u.dtype), cell.pos(cell.gleak).to(u.dtype), cell.vleak.to(u.dtype),
        idx, float(dt), int(unfolds), float(eps))
    return out.to(dtype)


KERNELS[("ltc", "fused")] = ltc_sequence

from synbench.neurons import fast_dense  # noqa: E402,F401 - registers the electrical/dense cells' kernels
