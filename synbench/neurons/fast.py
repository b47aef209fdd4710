"""Fused kernels for the chemical-synapse cells (``ltc``, ``mixed`` with the ``fused`` solver; ``sltc`` with
``euler`` or ``saturated_euler``): whole sequence, forward and analytic backward.

Why: an LTC step is ~10 tiny tensor ops per unfold; at 32 steps x 6 unfolds eager PyTorch spends its time
in per-op (and autograd) overhead, not arithmetic (~20x an LSTM of the same size). Here the synapses are
packed as lists (src, dst, params) over the wiring's non-zero entries only, the sensory terms are
computed once per frame, and a numba loop runs the unfolds; the backward pass re-walks the unfolds in
reverse with the exact derivative of each update.

One kernel serves the three cells. Each synapse k (j -> i) with activation a_k = S(sigma_k (y_j - mu_k))
adds alpha_k a_k (+ gamma_k x_j, gap junctions) to a numerator N_i and beta_k a_k to a denominator D_i,
which start from per-neuron n0_i, d0_i (plus, per frame, an input term NX); the update is then

- mode 0, fused (ltc: alpha = w E, beta = w, n0 = g_l v_l, d0 = g_l; mixed adds gamma = g and the
  sensory gap sum u @ g in NX): x <- (c x + N) / (c + D + eps), c = p / dt, p = C;
- modes 1, 2, saturated (sltc: alpha = h, beta = w, n0 = d0 = g_l, p = e_l): x <- x + a (T(b N) p - S(b D) x),
  (a, b) = (dt, 1) explicit Euler, (1, dt) saturated_euler.

Same math as synbench.neurons.cells + solvers (tests check them against the torch path, ncps and gradcheck).
CPU tensors only (float32 or float64); without numba, or on another device, Network uses the torch path.
"""
from __future__ import annotations

import numpy as np
import torch

from synbench.neurons.fast_math import KERNELS, available, numba  # noqa: F401 - available: fast.available() for callers

FUSED, EULER, SATURATED_EULER = 0, 1, 2    # kernel update modes (module docstring)

if numba is not None:
    from numba import njit

    from synbench.neurons.fast_math import _JIT, _sigmoid, _tanh

    # Layout: the batch is the innermost (contiguous) axis of every array, so each synapse's work is one
    # stride-1 loop over the batch instead of a scattered scalar update per (sample, synapse); the
    # per-sample loop overhead and the scattered reads were most of the time with (B, T, ...) layouts.
    @njit(**_JIT)
    def _sensory(u, ss, ssig, smu):
        """Activations S(sigma (u_j - mu)) of the sensory synapses, (T, Ks, B), from u (T, n, B)."""
        T, n, B = u.shape
        KS = ss.shape[0]
        AS = np.empty((T, KS, B), dtype=u.dtype)
        for t in range(T):
            for k in range(KS):
                s, sg, mu = ss[k], ssig[k], smu[k]
                for b in range(B):
                    AS[t, k, b] = _sigmoid(sg * (u[t, s, b] - mu))
        return AS

    @njit(**_JIT)
    def _forward(AS, NX, x0, sd, sa, sb, rs, rd, ra, rb, rsig, rmu, rg, n0, d0, p, dt, unfolds, eps, mode):
        """AS (T, Ks, B) sensory activations S(sigma (u_j - mu)), NX (T, m, B) or empty, x0 (m, B); synapse
        lists (src, dst, alpha, beta[, sigma, mu, gamma]); rg empty = no gap junctions.
        Returns X (T, m, B) after each frame and, for the backward pass, XU (T, unfolds, m, B): the state
        before each unfold, A (T, unfolds, K, B): recurrent activations, and per unfold P1, P2 (T, unfolds, m, B):
        the denominator c + D + eps (fused; P2 unused) or S(b D), T(b N) (saturated)."""
        T, KS, B = AS.shape
        m = x0.shape[0]
        K = rs.shape[0]
        gap, nx = rg.shape[0] > 0, NX.shape[0] > 0
        X = np.empty((T, m, B), dtype=AS.dtype)
        XU = np.empty((T, unfolds, m, B), dtype=AS.dtype)
        A = np.empty((T, unfolds, K, B), dtype=AS.dtype)
        P1 = np.empty((T, unfolds, m, B), dtype=AS.dtype)
        P2 = np.empty((T, unfolds, m, B) if mode != FUSED else (0, 0, 0, 0), dtype=AS.dtype)
        x = x0.copy()
        nr = np.empty((m, B), dtype=AS.dtype)
        dr = np.empty((m, B), dtype=AS.dtype)
        ns = np.empty((m, B), dtype=AS.dtype)
        ds = np.empty((m, B), dtype=AS.dtype)
        z = np.empty(B, dtype=AS.dtype)
        f = AS.dtype.type                 # constants in the data's type: float32 stays 8 lanes wide
        c = (p / dt).astype(AS.dtype) if mode == FUSED else np.zeros_like(p)
        fa, fb = (f(dt), f(1.0)) if mode == EULER else (f(1.0), f(dt))
        for t in range(T):
            for i in range(m):            # sensory terms and the leak are constant over the unfolds
                ns[i, :] = n0[i]
                ds[i, :] = c[i] + d0[i] + (f(eps) if mode == FUSED else f(0.0))
                if nx:
                    ns[i, :] += NX[t, i]
            for k in range(KS):
                d = sd[k]
                for b in range(B):
                    a = AS[t, k, b]
                    ns[d, b] += sa[k] * a
                    ds[d, b] += sb[k] * a
            for q in range(unfolds):
                XU[t, q] = x
                nr[:] = ns
                dr[:] = ds
                for k in range(K):
                    s, d = rs[k], rd[k]
                    sg, mu, al, be = rsig[k], rmu[k], ra[k], rb[k]
                    for b in range(B):    # two loops: fewer arrays per loop, fewer alias checks, so both vectorise
                        z[b] = _sigmoid(sg * (x[s, b] - mu))
                    for b in range(B):
                        a = z[b]
                        A[t, q, k, b] = a
                        nr[d, b] += al * a
                        dr[d, b] += be * a
                    if gap:
                        g = rg[k]
                        for b in range(B):
                            nr[d, b] += g * x[s, b]
                # x[i] feeds nr/dr only through the sums above, already taken: in place is safe
                if mode == FUSED:
                    for i in range(m):
                        for b in range(B):
                            P1[t, q, i, b] = dr[i, b]
                            x[i, b] = (c[i] * x[i, b] + nr[i, b]) / dr[i, b]
                else:
                    for i in range(m):
                        for b in range(B):
                            sf, tg = _sigmoid(fb * dr[i, b]), _tanh(fb * nr[i, b])
                            P1[t, q, i, b] = sf
                            P2[t, q, i, b] = tg
                            x[i, b] += fa * (tg * p[i] - sf * x[i, b])
            X[t] = x
        return X, XU, A, P1, P2

    @njit(**_JIT)
    def _backward(gX, u, X, XU, A, AS, P1, P2, ss, sd, sa, sb, ssig, smu, rs, rd, ra, rb, rsig, rmu, rg, p, dt,
                  mode, want_nx):
        """Reverse mode through _forward's unfolds. gX, X (T, m, B); u (T, n, B); other arrays as _forward's.
        Returns gu (T, n, B), gx0 (m, B), the per-synapse gradients (sensory alpha, beta, sigma, mu; recurrent
        alpha, beta, sigma, mu, gamma), per-neuron n0, d0, p, and gNX (T, m, B) (empty unless want_nx)."""
        T, unfolds, m, B = XU.shape
        K, KS = rs.shape[0], ss.shape[0]
        gap = rg.shape[0] > 0
        dt_ = X.dtype
        gu = np.zeros_like(u)
        gNX = np.empty((T, m, B) if want_nx else (0, 0, 0), dt_)
        # per-(synapse, sample) accumulators, summed over the batch once at the end: a scalar running sum in
        # the batch loop would be a strict-order reduction, which LLVM may not vectorise without fastmath
        s_sa = np.zeros((KS, B), dt_); s_sb = np.zeros((KS, B), dt_)
        s_ssig = np.zeros((KS, B), dt_); s_smu = np.zeros((KS, B), dt_)
        s_ra = np.zeros((K, B), dt_); s_rb = np.zeros((K, B), dt_)
        s_rsig = np.zeros((K, B), dt_); s_rmu = np.zeros((K, B), dt_)
        s_rg = np.zeros((K if gap else 0, B), dt_)
        s_p = np.zeros((m, B), dt_); s_n0 = np.zeros((m, B), dt_); s_d0 = np.zeros((m, B), dt_)
        gx = np.zeros((m, B), dtype=dt_)
        gnew = np.empty((m, B), dtype=dt_)
        gN = np.empty((m, B), dtype=dt_)
        gD = np.empty((m, B), dtype=dt_)
        gns = np.empty((m, B), dtype=dt_)
        gds = np.empty((m, B), dtype=dt_)
        gzs = np.empty(B, dtype=dt_)
        f = X.dtype.type                  # as in _forward
        one = f(1.0)
        c = (p / dt).astype(X.dtype) if mode == FUSED else np.zeros_like(p)
        fa, fb = (f(dt), one) if mode == EULER else (one, f(dt))
        for t in range(T - 1, -1, -1):
            gx += gX[t]
            gns[:] = 0.0
            gds[:] = 0.0
            for q in range(unfolds - 1, -1, -1):
                x = XU[t, q]
                xn = XU[t, q + 1] if q + 1 < unfolds else X[t]
                if mode == FUSED:
                    for i in range(m):
                        ci = c[i]
                        for b in range(B):
                            n_ = gx[i, b] / P1[t, q, i, b]   # dx'/dN = 1/den
                            d_ = -n_ * xn[i, b]              # dx'/dD = -x'/den
                            gN[i, b] = n_
                            gD[i, b] = d_
                            gnew[i, b] = ci * n_
                            s_p[i, b] += x[i, b] * n_ + d_   # dx'/dc, c = p / dt
                else:
                    for i in range(m):
                        pi = p[i]
                        for b in range(B):
                            sf, tg, g_ = P1[t, q, i, b], P2[t, q, i, b], fa * gx[i, b]
                            gN[i, b] = g_ * pi * fb * (one - tg * tg)
                            gD[i, b] = -g_ * x[i, b] * fb * sf * (one - sf)
                            gnew[i, b] = gx[i, b] - g_ * sf
                            s_p[i, b] += g_ * tg
                gns += gN
                gds += gD
                for k in range(K):
                    s, d = rs[k], rd[k]
                    al, be, sg, mu = ra[k], rb[k], rsig[k], rmu[k]
                    for b in range(B):    # two loops (see the sensory ones below)
                        a = A[t, q, k, b]
                        s_ra[k, b] += gN[d, b] * a
                        s_rb[k, b] += gD[d, b] * a
                        gzs[b] = (gN[d, b] * al + gD[d, b] * be) * a * (one - a)
                    for b in range(B):
                        gz = gzs[b]
                        s_rsig[k, b] += gz * (x[s, b] - mu)
                        s_rmu[k, b] += gz
                        gnew[s, b] += gz * sg
                    if gap:
                        g = rg[k]
                        for b in range(B):
                            s_rg[k, b] += gN[d, b] * x[s, b]
                            gnew[s, b] += gN[d, b] * g
                gx[:] = gnew
            s_n0 += gns                   # per-neuron and per-frame terms, summed over the unfolds
            s_d0 += gds
            if want_nx:
                gNX[t] = gns
            for k in range(KS):
                s, d = ss[k], sd[k]
                al, be, sg, mu = sa[k], sb[k], ssig[k], smu[k]
                for b in range(B):        # two loops, as in _forward: fewer arrays each, fewer alias checks
                    a = AS[t, k, b]
                    s_sa[k, b] += gns[d, b] * a
                    s_sb[k, b] += gds[d, b] * a
                    gzs[b] = (gns[d, b] * al + gds[d, b] * be) * a * (one - a)
                for b in range(B):
                    gz = gzs[b]
                    s_ssig[k, b] += gz * (u[t, s, b] - mu)
                    s_smu[k, b] += gz
                    gu[t, s, b] += gz * sg
        g_p = s_p.sum(axis=1) * (1.0 / dt if mode == FUSED else 1.0)
        return (gu, gx, s_sa.sum(axis=1), s_sb.sum(axis=1), s_ssig.sum(axis=1), -ssig * s_smu.sum(axis=1),
                s_ra.sum(axis=1), s_rb.sum(axis=1), s_rsig.sum(axis=1), -rsig * s_rmu.sum(axis=1), s_rg.sum(axis=1),
                s_n0.sum(axis=1), s_d0.sum(axis=1), g_p, gNX)


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().contiguous().numpy()


def _batch_last(t: torch.Tensor | None, dtype) -> np.ndarray:
    """(B, T, k) -> a (T, k, B) numpy copy (batch innermost); None -> an empty (0, 0, 0) array."""
    return np.zeros((0, 0, 0), dtype) if t is None else t.detach().permute(1, 2, 0).numpy().copy()


def _numpy_params(sa, sb, ssig, smu, ra, rb, rsig, rmu, rg, n0, d0, p) -> list:
    """The kernel's parameter arrays: sensory alpha, beta, sigma, mu, recurrent ditto, gamma (rg None -> empty),
    n0, d0, p as numpy (views of the tensors' data where contiguous)."""
    if rg is None:
        rg = sa.new_zeros(0)
    return [_np(t) for t in (sa, sb, ssig, smu, ra, rb, rsig, rmu, rg, n0, d0, p)]


def _kernel_forward(u, nx, x0, idx, q, dt, unfolds, eps, mode):
    """u (B, T, n), nx (B, T, m) or None, x0 (B, m) on the parameter arrays q (_numpy_params) and synapse lists idx
    -> (u batch-last (T, n, B), _forward's arrays (X (T, m, B), XU, A, P1, P2), sensory activations AS (T, Ks, B))."""
    ss, sd, rs, rd = idx
    dtype = np.float32 if u.dtype == torch.float32 else np.float64
    un = _batch_last(u, dtype)
    AS = _sensory(un, ss, q[2], q[3])
    out = _forward(AS, _batch_last(nx, dtype), _np(x0.T), sd, q[0], q[1], rs, rd, *q[4:], dt, unfolds, eps, mode)
    return un, out, AS


class _ChemSequence(torch.autograd.Function):
    """(u, NX, x0, sensory alpha, beta, sigma, mu, recurrent alpha, beta, sigma, mu, gamma, n0, d0, p) -> X (B, T, m);
    analytic backward. NX (B, T, m) and gamma may be None (no per-frame term, no gap junctions); q: the same
    parameters as the kernel's numpy views (_gathered), passed along so they are converted once."""

    @staticmethod
    def forward(ctx, u, nx, x0, sa, sb, ssig, smu, ra, rb, rsig, rmu, rg, n0, d0, p, q, idx, dt, unfolds, eps, mode):
        un, (X, XU, A, P1, P2), AS = _kernel_forward(u, nx, x0, idx, q, dt, unfolds, eps, mode)
        ctx.saved = (un, X, XU, A, AS, P1, P2, idx, q, dt, mode, nx is not None, rg is not None)
        return torch.from_numpy(X).permute(2, 0, 1).contiguous()   # (B, T, m), a copy: X stays private

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gX):
        un, X, XU, A, AS, P1, P2, (ss, sd, rs, rd), q, dt, mode, has_nx, has_gap = ctx.saved
        gXT = _np(gX.permute(1, 2, 0)).astype(X.dtype, copy=False)
        gu, gx0, gsa, gsb, gssig, gsmu, gra, grb, grsig, grmu, grg, gn0, gd0, gp, gnx = _backward(
            gXT, un, X, XU, A, AS, P1, P2, ss, sd, *q[:4], rs, rd, *q[4:9], q[11], dt, mode, has_nx)
        T = torch.from_numpy
        return (T(gu).permute(2, 0, 1), T(gnx).permute(2, 0, 1) if has_nx else None, T(gx0).T,
                T(gsa), T(gsb), T(gssig), T(gsmu), T(gra), T(grb), T(grsig), T(grmu), T(grg) if has_gap else None,
                T(gn0), T(gd0), T(gp), None, None, None, None, None, None)


def _synapses(cell) -> tuple:
    """Synapse lists (rs, rd, ss, sd) of the (fixed) wiring masks, as numpy and torch indices, cached on the cell."""
    cache = getattr(cell, "_fast_cache", None)
    if cache is None:
        rs, rd = torch.nonzero(cell.mask.cpu(), as_tuple=True)
        ss, sd = torch.nonzero(cell.sensory_mask.cpu(), as_tuple=True)
        cache = cell._fast_cache = (tuple(i.numpy().astype(np.int64) for i in (ss, sd, rs, rd)), (rs, rd), (ss, sd))
    return cache


def _gathered(cell, build, dtype) -> tuple:
    """``build(cell)`` -> dense (sensory alpha, beta, sigma, mu), (recurrent ditto), gap, sensory gap, n0, d0, p;
    returned gathered at the wiring's synapses in ``dtype``. Without autograd (the closed-loop step) the result
    is kept on the cell with a copy of every parameter's values, and reused while they are all equal to it:
    any change (an optimiser step, load_state_dict, a write through ``.data``) rebuilds it. The last item is
    the kernel's numpy views of the gathered values (_numpy_params)."""
    params = list(cell.parameters())
    if not torch.is_grad_enabled():
        hit = cell.__dict__.get("_fast_params")
        if (hit is not None and hit[0] == (build, dtype) and len(hit[1]) == len(params)
                and all(q.shape == c.shape and torch.equal(q, c) for q, c in zip(params, hit[1]))):
            return hit[2]
    _, R, S = _synapses(cell)
    sens, rec, gap, sg, *per_neuron = build(cell)
    out = ([t[S].to(dtype) for t in sens], [t[R].to(dtype) for t in rec], None if gap is None else gap[R].to(dtype),
           None if sg is None else sg.to(dtype), *(t.to(dtype) for t in per_neuron))
    out = (*out, _numpy_params(*out[0], *out[1], out[2], *out[4:]))
    if not torch.is_grad_enabled():
        cell.__dict__["_fast_params"] = ((build, dtype), [q.detach().clone() for q in params], out)
    return out


def _run(cell, u, x0, dt, unfolds, eps, mode, build) -> torch.Tensor:
    """Run the kernel on the parameters ``build`` gives (see _gathered); u (B, T, n) -> (B, T, m) in u's dtype."""
    dtype = u.dtype
    if dtype not in (torch.float32, torch.float64):
        u = u.float()
    sens, rec, gap, sg, n0, d0, p, q = _gathered(cell, build, u.dtype)
    nx, x0, idx = None if sg is None else u @ sg, x0.to(u.dtype).contiguous(), _synapses(cell)[0]
    if not torch.is_grad_enabled():      # the closed-loop step: no autograd node, nothing kept for a backward pass
        X = _kernel_forward(u, nx, x0, idx, q, float(dt), int(unfolds), float(eps), mode)[1][0]
        return torch.from_numpy(X).permute(2, 0, 1).to(dtype)
    out = _ChemSequence.apply(u.contiguous(), nx, x0, *sens, *rec, gap, n0, d0, p, q, idx, float(dt), int(unfolds),
                              float(eps), mode)
    return out.to(dtype)


def _ltc_params(cell) -> tuple:
    """ltc and mixed (module docstring); mixed adds gap junctions, g (x_j - x_i) and g (u_j - x_i)."""
    sw, w, gl = cell.pos(cell.sensory_w), cell.pos(cell.w), cell.pos(cell.gleak)
    gap = sg = None
    d0 = gl
    if hasattr(cell, "gap"):
        sg, gap = cell.pos(cell.sensory_gap) * cell.sensory_mask, cell.pos(cell.gap) * cell.mask
        d0 = gl + sg.sum(0) + gap.sum(0)
    return ((sw * cell.sensory_erev, sw, cell.sensory_sigma, cell.sensory_mu), (w * cell.erev, w, cell.sigma, cell.mu),
            gap, sg, gl * cell.vleak, d0, cell.pos(cell.cm))


def _sltc_params(cell) -> tuple:
    """sltc (paper eq. 6): g_i collects h, f_i collects w (module docstring)."""
    gl = cell.pos(cell.gleak)
    return ((cell.sensory_h, cell.pos(cell.sensory_w), cell.sensory_sigma, cell.sensory_mu),
            (cell.h, cell.pos(cell.w), cell.sigma, cell.mu), None, None, gl, gl, cell.vleak)


def ltc_sequence(cell, u: torch.Tensor, x0: torch.Tensor, dt: float, unfolds: int, eps: float) -> torch.Tensor:
    """States after each frame (B, T, m) of the fused-solver ``ltc`` or ``mixed`` cell on mapped input u (B, T, n)."""
    return _run(cell, u, x0, dt, unfolds, eps, FUSED, _ltc_params)


def sltc_sequence(cell, u, x0, dt, unfolds, eps, mode=EULER) -> torch.Tensor:
    """States after each frame (B, T, m) of the saturated chemical cell ``sltc`` (paper eq. 6)."""
    return _run(cell, u, x0, dt, unfolds, eps, mode, _sltc_params)


KERNELS[("ltc", "fused")] = ltc_sequence
KERNELS[("mixed", "fused")] = ltc_sequence
KERNELS[("sltc", "euler")] = sltc_sequence
KERNELS[("sltc", "saturated_euler")] = lambda *a: sltc_sequence(*a, mode=SATURATED_EULER)
