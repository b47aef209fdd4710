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


if numba is not None:
    # exp without SVML is a scalar libm call, which keeps LLVM from vectorising the synapse loops. This is
    # exp(y) = 2^k exp(r), k = round(y / ln 2), |r| <= ln2 / 2 (Cody-Waite split of ln 2, exact k ln2_hi),
    # exp(r) by its Taylor series to r^13 (truncation < 1e-17 relative), 2^k written into the exponent bits:
    # float64 accurate to a few ulp, in plain IEEE arithmetic (no fastmath), and vectorisable.
    _LOG2E = 1.4426950408889634
    _LN2_HI = 6.93147180369123816490e-01    # fdlibm's split: k * _LN2_HI is exact for |k| < 2^20
    _LN2_LO = 1.90821492927058770002e-10
    _SHIFT = 6755399441055744.0             # 1.5 * 2^52: adding it rounds to an integer held in the low bits
    _YMAX = 708.0                           # |y| <= 708 keeps 2^k a normal number; beyond, sigmoid is 0 or 1

    @njit(cache=True, inline="always")
    def _sigmoid_lanes(z, out, tbuf, tint, sint, sflt):
        """out[b] = 1 / (1 + exp(-z[b])) for 1-D float64 work arrays; tint, sflt are int64/float64 views of
        tbuf and sint (scratch). Inputs beyond +-708 are clamped (sigmoid there is within 1e-307 of 0 or 1)."""
        n = z.shape[0]
        for b in range(n):
            y = -z[b]
            y = _YMAX if y > _YMAX else (-_YMAX if y < -_YMAX else y)
            t = y * _LOG2E + _SHIFT
            tbuf[b] = t
            kf = t - _SHIFT
            r = (y - kf * _LN2_HI) - kf * _LN2_LO
            p = 1.0 / 6227020800.0
            p = p * r + 1.0 / 479001600.0
            p = p * r + 1.0 / 39916800.0
            p = p * r + 1.0 / 3628800.0
            p = p * r + 1.0 / 362880.0
            p = p * r + 1.0 / 40320.0
            p = p * r + 1.0 / 5040.0
            p = p * r + 1.0 / 720.0
            p = p * r + 1.0 / 120.0
            p = p * r + 1.0 / 24.0
            p = p * r + 1.0 / 6.0
            p = p * r + 0.5
            p = p * r + 1.0
            p = p * r + 1.0
            out[b] = p
        for b in range(n):
            # low mantissa bits of t hold 2^51 + k; shifted by 52 (mod 2^64) that is (k + 1023) << 52 = 2^k
            sint[b] = (tint[b] + 1023) << 52
        for b in range(n):
            out[b] = 1.0 / (1.0 + out[b] * sflt[b])

    # Layout: the batch is the innermost (contiguous) axis of every array, so each synapse's work is one
    # stride-1 loop over the batch instead of a scattered scalar update per (sample, synapse); the
    # per-sample loop overhead and the scattered reads were most of the time with (B, T, ...) layouts.
    @njit(cache=True)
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
        z = np.empty(B); av = np.empty(B); tbuf = np.empty(B); sint = np.empty(B, np.int64)
        tint = tbuf.view(np.int64); sflt = sint.view(np.float64)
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
                    _sigmoid_lanes(z, av, tbuf, tint, sint, sflt)
                    for b in range(B):
                        A[t, q, k, b] = av[b]
                        nr[d, b] += rwe[k] * av[b]
                        dr[d, b] += rw[k] * av[b]
                for i in range(m):
                    for b in range(B):
                        DEN[t, q, i, b] = dr[i, b]
                        # x[i] feeds nr/dr only through the sums above, already taken: in place is safe
                        x[i, b] = (c[i] * x[i, b] + nr[i, b]) / dr[i, b]
            X[t] = x
        return X, XU, A, DEN

    @njit(cache=True)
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
        with torch.no_grad():
            uT = u.detach().permute(1, 2, 0).contiguous()          # (T, n, B): batch innermost
            # the sensory sigmoids do not depend on the state: one vectorised torch call for all (T, B) is
            # far cheaper than scalar exps in the loop
            AS = torch.sigmoid(ssig.detach()[:, None] * (uT[:, torch.from_numpy(ss)] - smu.detach()[:, None])).numpy()
        X, XU, A, DEN = _forward(AS, _np(x0.T), sd, p[0] * p[3], p[0], rs, rd, p[4] * p[7], p[4], p[5], p[6],
                                 *p[8:], dt, unfolds, eps)
        ctx.saved = (uT.numpy(), X, XU, A, AS, DEN, idx, p, dt)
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
