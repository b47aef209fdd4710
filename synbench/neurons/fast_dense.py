"""Fused sequence kernels for the electrical and dense cells: ``ctrnn``, ``sctrnn``, ``eec``, ``cfc``, ``lstm``.

Same idea as the LTC kernel (synbench.neurons.fast): the whole recurrent unfold of a sequence runs in one
numba loop with the batch as the innermost (contiguous) axis, and the backward pass re-walks it in reverse
with the exact derivative. Only the recurrent part is in the kernel: the state-independent input terms
(``cell.pre(u)``, one big matmul) and the state-independent parameter products stay in torch, whose
autograd takes their gradient, so masking (W * mask), softplus/clamp and the solver's constants need no
code here. The recurrent weight gradient sum_t x_t (x) gz_t is one BLAS matmul after the kernel.

Two kernel families:

- ``_Affine``: per unfold x <- clip(alpha * x + c * f(W^T x + p_t)), f = tanh or identity. This is
  ctrnn/euler (alpha = 1 - dt/tau, c = dt), sctrnn/euler (alpha = 1 - dt S(f), c = dt e_l),
  sctrnn/saturated_euler (alpha = 1 - S(dt f), c = e_l, W and p scaled by dt) and eec/fused
  (q = 1 / (1/dt + D + eps): alpha = q / dt, c = q, f = identity).
- ``_Gated``: one discrete update per frame from z = W^T x + p_t (4m rows): lstm (state [h, c]) and cfc.

Recurrent weights are dense (m, m) / (m, 4m) rows = source; the per-step products W^T x and W g are numba
loops over the batch that skip zero weights (the NCP's masked synapses). Not BLAS: np.dot is ~3x faster
per call at m = 64, but past its threading threshold (B = 125 cars, 4m = 256 rows) OpenBLAS wakes threads
that keep spinning and starve torch's (a closed-loop lstm step took 7.7 ms instead of 0.5, measured).
CPU, float32 or float64.
"""
from __future__ import annotations

import numpy as np
import torch

from synbench.neurons.fast_math import KERNELS, available

if available():
    from numba import njit

    from synbench.neurons.fast_math import _sigmoid as _sig, _tanh

    @njit(cache=True, error_model="numpy")
    def _wtx(W, x, z):
        """z (k, B) += W^T x for W (m, k), x (m, B); zero weights (masked synapses) skipped."""
        m, k = W.shape
        for i in range(m):
            for j in range(k):
                w = W[i, j]
                if w != 0.0:
                    for b in range(x.shape[1]):
                        z[j, b] += w * x[i, b]

    @njit(cache=True, error_model="numpy")
    def _wg(W, g, out):
        """out (m, B) += W g for W (m, k), g (k, B); zero weights skipped."""
        m, k = W.shape
        for i in range(m):
            for j in range(k):
                w = W[i, j]
                if w != 0.0:
                    for b in range(g.shape[1]):
                        out[i, b] += w * g[j, b]

    @njit(cache=True, error_model="numpy")
    def _affine_forward(P, x0, W, alpha, c, clip, act, unfolds):
        """P (T, m, B), x0 (m, B), W (m, m) -> X (T, m, B) after each frame, XU (T, U, m, B) the state before each
        unfold and A (T, U, m, B) f(z), for the backward pass. act: 1 = tanh, 0 = identity; clip 0 = off."""
        T, m, B = P.shape
        X = np.empty((T, m, B), dtype=P.dtype)
        XU = np.empty((T, unfolds, m, B), dtype=P.dtype)
        A = np.empty((T, unfolds, m, B), dtype=P.dtype)
        x = x0.copy()
        z = np.empty((m, B), dtype=P.dtype)
        for t in range(T):
            for q in range(unfolds):
                XU[t, q] = x
                z[:] = P[t]
                _wtx(W, x, z)
                for i in range(m):
                    for b in range(B):
                        a = _tanh(z[i, b]) if act == 1 else z[i, b]
                        A[t, q, i, b] = a
                        v = alpha[i] * x[i, b] + c[i] * a     # x feeds z only, already taken: in place is safe
                        if clip > 0.0:
                            v = min(max(v, -clip), clip)
                        x[i, b] = v
            X[t] = x
        return X, XU, A

    @njit(cache=True, error_model="numpy")
    def _affine_backward(gX, XU, A, W, alpha, c, clip, act):
        """Reverse mode of _affine_forward. Returns gx0 (m, B), GZ (T, U, m, B) = dL/dz per unfold,
        g_alpha (m,), g_c (m,). dL/dW = sum XU (x) GZ and dL/dP_t = sum_q GZ[t, q] are taken by the caller."""
        T, U, m, B = XU.shape
        gx = np.zeros((m, B), dtype=XU.dtype)
        gnew = np.empty((m, B), dtype=XU.dtype)
        GZ = np.empty((T, U, m, B), dtype=XU.dtype)
        s_a = np.zeros((m, B), dtype=XU.dtype)
        s_c = np.zeros((m, B), dtype=XU.dtype)
        for t in range(T - 1, -1, -1):
            gx += gX[t]
            for q in range(U - 1, -1, -1):
                for i in range(m):
                    al, ci = alpha[i], c[i]
                    for b in range(B):
                        x, a, g = XU[t, q, i, b], A[t, q, i, b], gx[i, b]
                        if clip > 0.0:        # the forward's arithmetic again, so the clip decision is the same
                            v = al * x + ci * a
                            if v < -clip or v > clip:
                                g = 0.0
                        s_a[i, b] += g * x
                        s_c[i, b] += g * a
                        GZ[t, q, i, b] = g * ci * (1.0 - a * a) if act == 1 else g * ci
                        gnew[i, b] = g * al
                _wg(W, GZ[t, q], gnew)
                gx[:] = gnew
        return gx, GZ, s_a.sum(axis=1), s_c.sum(axis=1)

    @njit(cache=True, error_model="numpy")
    def _gated_forward(P, x0, W, kind, elapsed):
        """P (T, 4m, B), x0 (s, B), W (m, 4m) -> S (T, s, B) states after each frame and G (T, 4m, B) the activations.
        kind 0 = lstm (s = 2m, state [h, c]; G = S(i), S(f), T(g), S(o)); kind 1 = cfc (s = m;
        G = T(z1), T(z2), gate S(z_a elapsed + z_b), unused)."""
        T, k, B = P.shape
        m = k // 4
        S = np.empty((T, x0.shape[0], B), dtype=P.dtype)
        G = np.empty((T, k, B), dtype=P.dtype)
        x = x0.copy()
        z = np.empty((k, B), dtype=P.dtype)
        for t in range(T):
            z[:] = P[t]
            _wtx(W, x[:m], z)
            for i in range(m):
                for b in range(B):
                    if kind == 0:
                        gi, gf = _sig(z[i, b]), _sig(z[m + i, b])
                        gg, go = _tanh(z[2 * m + i, b]), _sig(z[3 * m + i, b])
                        cc = gf * x[m + i, b] + gi * gg
                        x[m + i, b] = cc
                        x[i, b] = go * _tanh(cc)
                        G[t, i, b], G[t, m + i, b], G[t, 2 * m + i, b], G[t, 3 * m + i, b] = gi, gf, gg, go
                    else:
                        t1, t2 = _tanh(z[i, b]), _tanh(z[m + i, b])
                        gate = _sig(z[2 * m + i, b] * elapsed + z[3 * m + i, b])
                        x[i, b] = t1 * (1.0 - gate) + gate * t2
                        G[t, i, b], G[t, m + i, b], G[t, 2 * m + i, b] = t1, t2, gate
            S[t] = x
        return S, G

    @njit(cache=True, error_model="numpy")
    def _gated_backward(gS, S, G, x0, W, kind, elapsed):
        """Reverse mode of _gated_forward. Returns gx0 (s, B) and GZ (T, 4m, B) = dL/dz per frame."""
        T, k, B = G.shape
        m = k // 4
        gx = np.zeros(x0.shape, dtype=S.dtype)
        GZ = np.empty((T, k, B), dtype=S.dtype)
        for t in range(T - 1, -1, -1):
            gx += gS[t]
            prev = S[t - 1] if t > 0 else x0
            for i in range(m):
                for b in range(B):
                    gh = gx[i, b]
                    if kind == 0:
                        gi, gf, gg, go = G[t, i, b], G[t, m + i, b], G[t, 2 * m + i, b], G[t, 3 * m + i, b]
                        tc = _tanh(S[t, m + i, b])
                        gc = gx[m + i, b] + gh * go * (1.0 - tc * tc)
                        GZ[t, i, b] = gc * gg * gi * (1.0 - gi)
                        GZ[t, m + i, b] = gc * prev[m + i, b] * gf * (1.0 - gf)
                        GZ[t, 2 * m + i, b] = gc * gi * (1.0 - gg * gg)
                        GZ[t, 3 * m + i, b] = gh * tc * go * (1.0 - go)
                        gx[m + i, b] = gc * gf
                    else:
                        t1, t2, gate = G[t, i, b], G[t, m + i, b], G[t, 2 * m + i, b]
                        gp = gh * (t2 - t1) * gate * (1.0 - gate)
                        GZ[t, i, b] = gh * (1.0 - gate) * (1.0 - t1 * t1)
                        GZ[t, m + i, b] = gh * gate * (1.0 - t2 * t2)
                        GZ[t, 2 * m + i, b] = gp * elapsed
                        GZ[t, 3 * m + i, b] = gp
            gx[:m] = 0.0
            _wg(W, GZ[t], gx[:m])
        return gx, GZ


def _tmb(t: torch.Tensor) -> np.ndarray:
    """(B, T, k) tensor -> (T, k, B) contiguous numpy copy (batch innermost)."""
    return t.detach().permute(1, 2, 0).contiguous().numpy()


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().contiguous().numpy()


def _outer(XU: np.ndarray, GZ: np.ndarray) -> torch.Tensor:
    """sum over (T, U, B) of XU (.., m, B) (x) GZ (.., k, B) -> (m, k): the recurrent weight gradient, one matmul."""
    x, g = torch.from_numpy(XU), torch.from_numpy(GZ)
    m, k = x.shape[-2], g.shape[-2]
    return x.movedim(-2, 0).reshape(m, -1) @ g.movedim(-2, 0).reshape(k, -1).T


class _Affine(torch.autograd.Function):
    """(P (B, T, m), x0 (B, m), W (m, m), alpha (m,), c (m,)) -> X (B, T, m); see the module docstring."""

    @staticmethod
    def forward(ctx, P, x0, W, alpha, c, clip, act, unfolds):
        Wn, an, cn = _np(W), _np(alpha), _np(c)
        X, XU, A = _affine_forward(_tmb(P), _np(x0.T), Wn, an, cn, clip, act, unfolds)
        ctx.saved = (XU, A, Wn, an, cn, clip, act)
        return torch.from_numpy(X).permute(2, 0, 1)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gX):
        XU, A, Wn, an, cn, clip, act = ctx.saved
        gx0, GZ, ga, gc = _affine_backward(_tmb(gX.to(torch.from_numpy(XU).dtype)), XU, A, Wn, an, cn, clip, act)
        gP = torch.from_numpy(GZ).sum(1).permute(2, 0, 1)
        return (gP, torch.from_numpy(gx0).T, _outer(XU, GZ), torch.from_numpy(ga), torch.from_numpy(gc),
                None, None, None)


class _Gated(torch.autograd.Function):
    """(P (B, T, 4m), x0 (B, s), W (m, 4m)) -> states (B, T, s); kind 0 = lstm, 1 = cfc."""

    @staticmethod
    def forward(ctx, P, x0, W, kind, elapsed):
        Wn, x0n = _np(W), _np(x0.T)
        S, G = _gated_forward(_tmb(P), x0n, Wn, kind, elapsed)
        ctx.saved = (S, G, x0n, Wn, kind, elapsed)
        return torch.from_numpy(S).permute(2, 0, 1)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gS):
        S, G, x0n, Wn, kind, elapsed = ctx.saved
        gx0, GZ = _gated_backward(_tmb(gS.to(torch.from_numpy(S).dtype)), S, G, x0n, Wn, kind, elapsed)
        m = Wn.shape[0]
        prev = np.concatenate([x0n[None, :m], S[:-1, :m]], axis=0)        # h before each frame (T, m, B)
        return (torch.from_numpy(GZ).permute(2, 0, 1), torch.from_numpy(gx0).T, _outer(prev, GZ), None, None)


def _run(fn, cell, u, x0, *args):
    """Cast to a kernel dtype (float32/float64), apply, cast back to u's dtype."""
    dtype = u.dtype
    if dtype not in (torch.float32, torch.float64):
        u = u.float()
    return fn(cell, u, x0.to(u.dtype), *args).to(dtype)


def _affine(P, x0, W, alpha, c, clip, act, unfolds):
    dt_ = P.dtype
    return _Affine.apply(P.contiguous(), x0.contiguous(), W.to(dt_), alpha.to(dt_).expand(P.shape[-1]),
                         c.to(dt_).expand(P.shape[-1]), float(clip), int(act), int(unfolds))


def _ctrnn_euler(cell, u, x0, dt, unfolds, eps, clip):
    (p,) = cell.pre(u)
    e = cell._eff
    return _affine(p, x0, e["W"], 1.0 - dt * e["rate"], p.new_tensor(dt), clip, 1, unfolds)


def _sctrnn(saturated):
    def run(cell, u, x0, dt, unfolds, eps, clip):
        p, f = cell.pre(u)
        f = f[0, 0] if f.shape[0] * f.shape[1] else f.new_zeros(cell.neurons)   # the (m,) constant behind the expand
        h = cell._eff["h"]
        if saturated:      # x <- (1 - S(f dt)) x + T(g dt) e_l
            return _affine(p * dt, x0, h * dt, 1.0 - torch.sigmoid(f * dt), cell.vleak, clip, 1, unfolds)
        return _affine(p, x0, h, 1.0 - dt * torch.sigmoid(f), dt * cell.vleak, clip, 1, unfolds)
    return run


def _eec_fused(cell, u, x0, dt, unfolds, eps, clip):
    p, d = cell.pre(u)
    d = d[0, 0] if d.shape[0] * d.shape[1] else d.new_zeros(cell.neurons)
    q = 1.0 / (1.0 / dt + d + eps)                       # (c x + N) / (c + D + eps), c = 1 / dt
    return _affine(p, x0, cell._eff["g"], q / dt, q, clip, 0, unfolds)


def _cfc(cell, u, x0, dt, unfolds, eps, clip):
    (p,) = cell.pre(u)
    W = (cell.W * cell.mask.repeat(1, 4)).to(p.dtype)
    return _Gated.apply(p.contiguous(), x0.contiguous(), W, 1, float(cell.elapsed))


def _lstm(cell, u, x0, dt, unfolds, eps, clip):
    (p,) = cell.pre(u)   # the discrete cells ignore the state clip, as the torch path does
    return _Gated.apply(p.contiguous(), x0.contiguous(), cell.W.to(p.dtype), 0, 1.0)


def _kernel(fn):
    def kernel(cell, u, x0, dt, unfolds, eps, clip: float = 0.0):
        """States after each frame (B, T, state) of ``cell`` on mapped input u (B, T, n) from x0 (B, state)."""
        return _run(fn, cell, u, x0, float(dt), int(unfolds), float(eps), float(clip))
    kernel.clips = True        # takes model.state_clip (keyword ``clip``), so clipped cells run fused too
    return kernel


KERNELS.update({
    ("ctrnn", "euler"): _kernel(_ctrnn_euler),
    ("sctrnn", "euler"): _kernel(_sctrnn(False)),
    ("sctrnn", "saturated_euler"): _kernel(_sctrnn(True)),
    ("eec", "fused"): _kernel(_eec_fused),
    ("cfc", None): _kernel(_cfc),
    ("lstm", None): _kernel(_lstm),
})
