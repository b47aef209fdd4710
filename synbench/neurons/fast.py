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
    @njit(cache=True)
    def _forward(AS, x0, sd, sw, se, rs, rd, rw, rsig, rmu, re, cm, gl, vl, dt, unfolds, eps):
        """AS (B, T, Ks) sensory synapse activations S(sigma (u_j - mu)), x0 (B, m). Returns X (B, T, m) after
        each frame and, for the backward pass, XU (state before each unfold), A (recurrent activations), DEN."""
        B, T, KS = AS.shape
        m = x0.shape[1]
        K = rs.shape[0]
        X = np.empty((B, T, m), dtype=AS.dtype)
        XU = np.empty((B, T, unfolds, m), dtype=AS.dtype)
        A = np.empty((B, T, unfolds, K), dtype=AS.dtype)
        DEN = np.empty((B, T, unfolds, m), dtype=AS.dtype)
        x = np.empty(m, dtype=AS.dtype)
        nr = np.empty(m, dtype=AS.dtype)
        dr = np.empty(m, dtype=AS.dtype)
        ns = np.empty(m, dtype=AS.dtype)
        ds = np.empty(m, dtype=AS.dtype)
        c = cm / dt                       # loop invariant
        leak = gl * vl
        for b in range(B):
            x[:] = x0[b]
            for t in range(T):
                ns[:] = leak                  # sensory terms and the leak are constant over the unfolds
                ds[:] = c + gl + eps
                for k in range(KS):
                    a = AS[b, t, k]
                    ns[sd[k]] += sw[k] * a * se[k]
                    ds[sd[k]] += sw[k] * a
                for q in range(unfolds):
                    XU[b, t, q] = x
                    nr[:] = ns
                    dr[:] = ds
                    for k in range(K):
                        a = 1.0 / (1.0 + np.exp(-rsig[k] * (x[rs[k]] - rmu[k])))
                        A[b, t, q, k] = a
                        nr[rd[k]] += rw[k] * a * re[k]
                        dr[rd[k]] += rw[k] * a
                    for i in range(m):
                        DEN[b, t, q, i] = dr[i]
                        # x[i] feeds nr/dr only through the sums above, already taken: in place is safe
                        x[i] = (c[i] * x[i] + nr[i]) / dr[i]
                X[b, t] = x
        return X, XU, A, DEN

    @njit(cache=True)
    def _backward(gX, u, X, XU, A, AS, DEN, ss, sd, sw, ssig, smu, se, rs, rd, rw, rsig, rmu, re, cm, gl, vl, dt):
        """Reverse mode through x' = (c x + g_l v_l + N_r + N_s) / D, D = c + g_l + D_r + D_s + eps, per unfold."""
        B, T, unfolds, m = XU.shape
        K, KS = rs.shape[0], ss.shape[0]
        gu = np.zeros_like(u)
        gx0 = np.zeros((B, m), dtype=X.dtype)
        g_sw = np.zeros_like(sw); g_ssig = np.zeros_like(sw); g_smu = np.zeros_like(sw); g_se = np.zeros_like(sw)
        g_rw = np.zeros_like(rw); g_rsig = np.zeros_like(rw); g_rmu = np.zeros_like(rw); g_re = np.zeros_like(rw)
        g_cm = np.zeros_like(cm); g_gl = np.zeros_like(cm); g_vl = np.zeros_like(cm)
        gx = np.empty(m, dtype=X.dtype)
        gnew = np.empty(m, dtype=X.dtype)
        gN = np.empty(m, dtype=X.dtype)
        gD = np.empty(m, dtype=X.dtype)
        gns = np.empty(m, dtype=X.dtype)
        gds = np.empty(m, dtype=X.dtype)
        c = cm / dt
        for b in range(B):
            gx[:] = 0.0
            for t in range(T - 1, -1, -1):
                gx += gX[b, t]
                gns[:] = 0.0
                gds[:] = 0.0
                for q in range(unfolds - 1, -1, -1):
                    x = XU[b, t, q]
                    xn = XU[b, t, q + 1] if q + 1 < unfolds else X[b, t]
                    for i in range(m):
                        gN[i] = gx[i] / DEN[b, t, q, i]             # dx'/dnum = 1/D
                        gD[i] = -gx[i] * xn[i] / DEN[b, t, q, i]    # dx'/dD = -x'/D
                        gnew[i] = c[i] * gN[i]
                        g_cm[i] += (x[i] * gN[i] + gD[i]) / dt
                        gns[i] += gN[i]
                        gds[i] += gD[i]
                    for k in range(K):
                        s, d = rs[k], rd[k]
                        a = A[b, t, q, k]
                        gws = gN[d] * re[k] + gD[d]
                        g_re[k] += gN[d] * rw[k] * a
                        g_rw[k] += gws * a
                        gz = gws * rw[k] * a * (1.0 - a)
                        g_rsig[k] += gz * (x[s] - rmu[k])
                        g_rmu[k] -= gz * rsig[k]
                        gnew[s] += gz * rsig[k]
                    gx[:] = gnew
                for i in range(m):            # leak terms, summed over the unfolds
                    g_gl[i] += vl[i] * gns[i] + gds[i]
                    g_vl[i] += gl[i] * gns[i]
                for k in range(KS):
                    s, d = ss[k], sd[k]
                    a = AS[b, t, k]
                    gws = gns[d] * se[k] + gds[d]
                    g_se[k] += gns[d] * sw[k] * a
                    g_sw[k] += gws * a
                    gz = gws * sw[k] * a * (1.0 - a)
                    g_ssig[k] += gz * (u[b, t, s] - smu[k])
                    g_smu[k] -= gz * ssig[k]
                    gu[b, t, s] += gz * ssig[k]
            gx0[b] = gx
        return gu, gx0, g_sw, g_ssig, g_smu, g_se, g_rw, g_rsig, g_rmu, g_re, g_cm, g_gl, g_vl


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().contiguous().numpy()


class _LTCSequence(torch.autograd.Function):
    """(u, x0, sensory and recurrent synapse params, cm, gl, vl) -> X (B, T, m); analytic backward."""

    @staticmethod
    def forward(ctx, u, x0, sw, ssig, smu, se, rw, rsig, rmu, re, cm, gl, vl, idx, dt, unfolds, eps):
        ss, sd, rs, rd = idx
        p = [_np(t) for t in (sw, ssig, smu, se, rw, rsig, rmu, re, cm, gl, vl)]
        un = _np(u)
        # the sensory sigmoids do not depend on the state: one vectorised torch call for all (B, T) is far
        # cheaper than scalar exps in the loop
        with torch.no_grad():
            AS = _np(torch.sigmoid(ssig * (u[..., torch.from_numpy(ss)] - smu)))
        X, XU, A, DEN = _forward(AS, _np(x0), sd, p[0], p[3], rs, rd, *p[4:], dt, unfolds, eps)
        ctx.saved = (un, X, XU, A, AS, DEN, idx, p, dt)
        return torch.from_numpy(X.copy())   # the saved X must not alias a tensor the caller may modify

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gX):
        un, X, XU, A, AS, DEN, (ss, sd, rs, rd), p, dt = ctx.saved
        g = _backward(_np(gX).astype(X.dtype, copy=False), un, X, XU, A, AS, DEN, ss, sd, *p[:4], rs, rd, *p[4:], dt)
        return (*(torch.from_numpy(a) for a in g), None, None, None, None)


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
