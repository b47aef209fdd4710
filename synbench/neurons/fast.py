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
    def _forward(NS, DS, x0, rs, rd, rw, rsig, rmu, re, cm, gl, vl, dt, unfolds, eps):
        """Recurrent unfolds. NS, DS (B, T, m): sensory sums; returns X (B, T, m) after each frame and,
        for the backward pass, XU (state before each unfold), A (synapse activations), DEN (denominators)."""
        B, T, m = NS.shape
        K = rs.shape[0]
        X = np.empty((B, T, m), dtype=NS.dtype)
        XU = np.empty((B, T, unfolds, m), dtype=NS.dtype)
        A = np.empty((B, T, unfolds, K), dtype=NS.dtype)
        DEN = np.empty((B, T, unfolds, m), dtype=NS.dtype)
        x = np.empty(m, dtype=NS.dtype)
        nr = np.empty(m, dtype=NS.dtype)
        dr = np.empty(m, dtype=NS.dtype)
        c = cm / dt                       # loop invariant
        leak = gl * vl
        for b in range(B):
            x[:] = x0[b]
            for t in range(T):
                for q in range(unfolds):
                    XU[b, t, q] = x
                    nr[:] = 0.0
                    dr[:] = 0.0
                    for k in range(K):
                        a = 1.0 / (1.0 + np.exp(-rsig[k] * (x[rs[k]] - rmu[k])))
                        A[b, t, q, k] = a
                        ws = rw[k] * a
                        nr[rd[k]] += ws * re[k]
                        dr[rd[k]] += ws
                    for i in range(m):
                        den = c[i] + gl[i] + dr[i] + DS[b, t, i] + eps
                        DEN[b, t, q, i] = den
                        # x[i] feeds nr/dr only through the sums above, already taken: in place is safe
                        x[i] = (c[i] * x[i] + leak[i] + nr[i] + NS[b, t, i]) / den
                X[b, t] = x
        return X, XU, A, DEN

    @njit(cache=True)
    def _backward(gX, X, XU, A, DEN, rs, rd, rw, rsig, rmu, re, cm, gl, vl, dt):
        """Reverse-mode through the unfolds of x' = (c x + g_l v_l + N_r + N_s) / D, D = c + g_l + D_r + D_s + eps."""
        B, T, unfolds, m = XU.shape
        K = rs.shape[0]
        gNS = np.zeros((B, T, m), dtype=X.dtype)
        gDS = np.zeros((B, T, m), dtype=X.dtype)
        gx0 = np.zeros((B, m), dtype=X.dtype)
        g_rw = np.zeros_like(rw); g_rsig = np.zeros_like(rw); g_rmu = np.zeros_like(rw); g_re = np.zeros_like(rw)
        g_cm = np.zeros_like(cm); g_gl = np.zeros_like(cm); g_vl = np.zeros_like(cm)
        gx = np.empty(m, dtype=X.dtype)
        gnew = np.empty(m, dtype=X.dtype)
        gN = np.empty(m, dtype=X.dtype)
        gD = np.empty(m, dtype=X.dtype)
        c = cm / dt
        for b in range(B):
            gx[:] = 0.0
            for t in range(T - 1, -1, -1):
                gx += gX[b, t]
                for q in range(unfolds - 1, -1, -1):
                    x = XU[b, t, q]
                    xn = XU[b, t, q + 1] if q + 1 < unfolds else X[b, t]
                    for i in range(m):
                        gN[i] = gx[i] / DEN[b, t, q, i]             # dx'/dnum = 1/D
                        gD[i] = -gx[i] * xn[i] / DEN[b, t, q, i]    # dx'/dD = -x'/D
                        gnew[i] = c[i] * gN[i]
                        g_cm[i] += (x[i] * gN[i] + gD[i]) / dt
                        g_gl[i] += vl[i] * gN[i] + gD[i]
                        g_vl[i] += gl[i] * gN[i]
                        gNS[b, t, i] += gN[i]
                        gDS[b, t, i] += gD[i]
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
            gx0[b] = gx
        return gNS, gDS, gx0, g_rw, g_rsig, g_rmu, g_re, g_cm, g_gl, g_vl


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().contiguous().numpy()


class _LTCSequence(torch.autograd.Function):
    """(NS, DS, x0, recurrent synapse params, cm, gl, vl) -> X (B, T, m); analytic backward."""

    @staticmethod
    def forward(ctx, NS, DS, x0, rw, rsig, rmu, re, cm, gl, vl, idx, dt, unfolds, eps):
        rs, rd = idx
        p = [_np(t) for t in (rw, rsig, rmu, re, cm, gl, vl)]
        X, XU, A, DEN = _forward(_np(NS), _np(DS), _np(x0), rs, rd, *p, dt, unfolds, eps)
        ctx.saved = (X, XU, A, DEN, idx, p, dt)
        return torch.from_numpy(X)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gX):
        X, XU, A, DEN, (rs, rd), p, dt = ctx.saved
        g = _backward(_np(gX).astype(X.dtype, copy=False), X, XU, A, DEN, rs, rd, *p, dt)
        return (*(torch.from_numpy(a) for a in g), None, None, None, None)


def _synapses(cell) -> tuple:
    """(rs, rd, ss, sd, scatter) cached on the cell: synapse lists of the (fixed) wiring masks."""
    cache = getattr(cell, "_fast_cache", None)
    if cache is None:
        rs, rd = (i.numpy().astype(np.int64) for i in torch.nonzero(cell.mask.cpu(), as_tuple=True))
        ss, sd = torch.nonzero(cell.sensory_mask.cpu(), as_tuple=True)
        onehot = torch.zeros(len(ss), cell.neurons, dtype=torch.float64)
        onehot[torch.arange(len(ss)), sd] = 1.0       # (Ks, m): synapse k -> its target neuron
        cache = cell._fast_cache = (rs, rd, ss, sd, onehot)
    return cache


def ltc_sequence(cell, u: torch.Tensor, x0: torch.Tensor, dt: float, unfolds: int, eps: float) -> torch.Tensor:
    """States after each frame (B, T, m) of the fused-solver LTC ``cell`` on mapped input u (B, T, n)."""
    dtype = u.dtype
    if dtype not in (torch.float32, torch.float64):
        u = u.float()
    rs, rd, ss, sd, onehot = _synapses(cell)
    # sensory synapses in torch: vectorised over (B, T) and independent of the state
    sw = cell.pos(cell.sensory_w)[ss, sd].to(u.dtype)
    a = torch.sigmoid(cell.sensory_sigma[ss, sd].to(u.dtype) * (u[..., ss] - cell.sensory_mu[ss, sd].to(u.dtype)))
    oh = onehot.to(u.dtype)
    scat = torch.cat([oh * (sw * cell.sensory_erev[ss, sd].to(u.dtype)).unsqueeze(1), oh * sw.unsqueeze(1)], 1)
    NS, DS = (a @ scat).split(cell.neurons, dim=-1)            # (B, T, m) each
    take = lambda p: p[torch.as_tensor(rs), torch.as_tensor(rd)].to(u.dtype)   # noqa: E731
    out = _LTCSequence.apply(
        NS.contiguous(), DS.contiguous(), x0.to(u.dtype).contiguous(),
        take(cell.pos(cell.w)), take(cell.sigma), take(cell.mu), take(cell.erev),
        cell.pos(cell.cm).to(u.dtype), cell.pos(cell.gleak).to(u.dtype), cell.vleak.to(u.dtype),
        (rs, rd), float(dt), int(unfolds), float(eps))
    return out.to(dtype)
