"""Fused sequence kernel for the LRC cell (synbench.neurons.lrc): whole sequence, forward and analytic backward.

As the LTC kernel (synbench.neurons.fast): the wiring's synapses are packed as lists (src, dst, params), the
sensory sums g0 = g_l + sum_k h^s_k s_k and f0 = g_l + sum_k w^s_k s_k (s_k = S(sigma^s_k (x~_j - mu^s_k))) are
computed once per frame, and a numba loop runs the sub-steps. torch keeps what autograd handles at no cost:
the positivity of the parameters, the input part of the elastance's argument zu = x~ W_e[:n] + b_e (one
matmul) and the masks. Per frame t and sub-step q, on the state v (m, B) and the recurrent synapses k: j -> i:

    r_k = S(sigma_k (v_j - mu_k));  G_i = g0_i + sum_k h_k r_k;  F_i = f0_i + sum_k w_k r_k
    drive_i = v_l,i tanh(G_i);      decay_i = S(F_i) (forget gate) or tau_i
    eps_i = dt' | S(z_i) dt' | (S(z_i + delta_i) - S(z_i - delta_i)) dt',  z = zu_t + W_e[n:]^T v
    explicit: v <- v + eps (drive - decay v);   hybrid: v <- (v + eps drive) / (1 + eps decay)

The backward pass re-walks the sub-steps in reverse with the exact derivative of each; the gradient of the
state's elastance map W_e[n:] (sum over t, q of v (x) dz) is one matmul in torch after the kernel. Batch
innermost in every array (one stride-1 loop per synapse, as synbench.neurons.fast). CPU, float32 or float64.
"""
from __future__ import annotations

import numpy as np
import torch

from synbench.neurons.fast import _batch_last, _synapses
from synbench.neurons.fast_math import KERNELS, numba

INTERP, ASYMMETRIC, SYMMETRIC = 0, 1, 2       # elastance modes (synbench.neurons.lrc.ELASTANCES, in order)

if numba is not None:
    from numba import njit

    from synbench.neurons.fast import _sensory
    from synbench.neurons.fast_dense import _wg, _wtx
    from synbench.neurons.fast_math import _JIT, _sigmoid, _tanh

    @njit(**_JIT)
    def _forward(AS, sd, sh, sw, gl, ZU, v0, rs, rd, sig, mu, h, w, We, vl, rate, delta, dt, unfolds, elast, forget,
                 hybrid):
        """AS (T, Ks, B) the sensory activations (fast._sensory) of the sensory synapses (dst sd, h sh, w sw), gl (m,)
        the leak, ZU (T, m, B) (empty for interp), v0 (m, B), recurrent synapse lists (src, dst, sigma, mu, h, w),
        We (m, m) the state rows of the elastance map (empty for interp), vl, rate, delta (m,) (rate empty with the
        forget gate, delta unless symmetric). Returns X (T, m, B) after each frame and, for the backward pass, per
        sub-step (T, U, ...): VU the state before it, R (K, B) the activations, TG tanh(G), SF the decay, EP eps,
        S1, S2 the elastance's sigmoids (S(z) or S(z + delta), S(z - delta); empty for interp)."""
        T, KS, B = AS.shape
        m = v0.shape[0]
        K = rs.shape[0]
        dty = AS.dtype
        f = dty.type                              # constants in the data's type: float32 stays 8 lanes wide
        el = elast != INTERP
        X = np.empty((T, m, B), dty)
        VU = np.empty((T, unfolds, m, B), dty)
        R = np.empty((T, unfolds, K, B), dty)
        TG = np.empty((T, unfolds, m, B), dty)
        SF = np.empty((T, unfolds, m, B), dty)
        EP = np.empty((T, unfolds, m, B), dty)
        S1 = np.empty((T, unfolds, m, B) if el else (0, 0, 0, 0), dty)
        S2 = np.empty((T, unfolds, m, B) if elast == SYMMETRIC else (0, 0, 0, 0), dty)
        v = v0.copy()
        G0 = np.empty((m, B), dty)
        F0 = np.empty((m, B), dty)
        G = np.empty((m, B), dty)
        F = np.empty((m, B), dty)
        z = np.empty((m, B), dty)
        a = np.empty(B, dty)
        fdt = f(dt)
        for t in range(T):
            for i in range(m):            # the sensory sums and the leak: constant over the sub-steps
                G0[i, :] = gl[i]
                F0[i, :] = gl[i]
            for k in range(KS):
                d, hk, wk = sd[k], sh[k], sw[k]
                for b in range(B):
                    G0[d, b] += hk * AS[t, k, b]
                    F0[d, b] += wk * AS[t, k, b]
            for q in range(unfolds):
                VU[t, q] = v
                G[:] = G0
                F[:] = F0
                for k in range(K):
                    s, d, sg, mk, hk, wk = rs[k], rd[k], sig[k], mu[k], h[k], w[k]
                    for b in range(B):            # two loops: fewer arrays each, fewer alias checks
                        a[b] = _sigmoid(sg * (v[s, b] - mk))
                    for b in range(B):
                        r = a[b]
                        R[t, q, k, b] = r
                        G[d, b] += hk * r
                        F[d, b] += wk * r
                if el:
                    z[:] = ZU[t]
                    _wtx(We, v, z)
                for i in range(m):
                    vli = vl[i]
                    rt = f(0.0) if forget else rate[i]
                    di = f(0.0) if elast != SYMMETRIC else delta[i]
                    for b in range(B):
                        tg = _tanh(G[i, b])
                        dec = _sigmoid(F[i, b]) if forget else rt
                        if elast == INTERP:
                            e = fdt
                        elif elast == ASYMMETRIC:
                            s1 = _sigmoid(z[i, b])
                            S1[t, q, i, b] = s1
                            e = s1 * fdt
                        else:
                            s1, s2 = _sigmoid(z[i, b] + di), _sigmoid(z[i, b] - di)
                            S1[t, q, i, b] = s1
                            S2[t, q, i, b] = s2
                            e = (s1 - s2) * fdt
                        TG[t, q, i, b] = tg
                        SF[t, q, i, b] = dec
                        EP[t, q, i, b] = e
                        x = v[i, b]       # v[i] feeds G, F and z only through the sums above, already taken
                        if hybrid:
                            v[i, b] = (x + e * vli * tg) / (f(1.0) + e * dec)
                        else:
                            v[i, b] = x + e * (vli * tg - dec * x)
            X[t] = v
        return X, VU, R, TG, SF, EP, S1, S2

    @njit(**_JIT)
    def _backward(gX, u, X, VU, R, TG, SF, EP, S1, S2, AS, ss, sd, ssig, smu, sh, sw, rs, rd, sig, mu, h, w, We, vl, dt,
                  elast, forget, hybrid):
        """Reverse mode through _forward. gX (T, m, B), u (T, n, B) the mapped input; the other arrays as _forward's
        (ss, ssig, smu: the sensory synapses' sources, sigma, mu). Returns gu (T, n, B), gv0 (m, B), per sensory
        synapse g sigma, mu, h, w (Ks,), per recurrent synapse g sigma, mu, h, w (K,), per neuron g gl, vl, rate,
        delta (m,), and GZ (T, U, m, B) the gradient of each sub-step's z (empty for interp): gzu = GZ summed over
        the sub-steps, g We = VU (x) GZ."""
        T, unfolds, m, B = VU.shape
        K, KS = rs.shape[0], ss.shape[0]
        dty = X.dtype
        f = dty.type
        one = f(1.0)
        fdt = f(dt)
        el = elast != INTERP
        gu = np.zeros_like(u)
        gG0 = np.empty((m, B), dty)
        gF0 = np.empty((m, B), dty)
        GZ = np.zeros((T, unfolds, m, B) if el else (0, 0, 0, 0), dty)
        s_ssig = np.zeros((KS, B), dty); s_smu = np.zeros((KS, B), dty)
        s_sh = np.zeros((KS, B), dty); s_sw = np.zeros((KS, B), dty)
        s_gl = np.zeros((m, B), dty)
        s_sig = np.zeros((K, B), dty); s_mu = np.zeros((K, B), dty)
        s_h = np.zeros((K, B), dty); s_w = np.zeros((K, B), dty)
        s_vl = np.zeros((m, B), dty); s_rate = np.zeros((m, B), dty); s_delta = np.zeros((m, B), dty)
        gv = np.zeros((m, B), dty)
        gnew = np.empty((m, B), dty)
        gG = np.empty((m, B), dty)
        gF = np.empty((m, B), dty)
        gz = np.empty((m, B), dty)
        gr = np.empty(B, dty)
        for t in range(T - 1, -1, -1):
            gv += gX[t]
            gG0[:] = 0.0
            gF0[:] = 0.0
            for q in range(unfolds - 1, -1, -1):
                v = VU[t, q]
                vn = VU[t, q + 1] if q + 1 < unfolds else X[t]
                for i in range(m):
                    vli = vl[i]
                    for b in range(B):
                        g_, e, tg, dec = gv[i, b], EP[t, q, i, b], TG[t, q, i, b], SF[t, q, i, b]
                        if hybrid:
                            den = one + e * dec
                            gd = g_ / den
                            gnew[i, b] = gd
                            g_e = gd * (vli * tg - dec * vn[i, b])
                            g_drive = gd * e
                            g_dec = -gd * e * vn[i, b]
                        else:
                            gnew[i, b] = g_ - g_ * e * dec
                            g_e = g_ * (vli * tg - dec * v[i, b])
                            g_drive = g_ * e
                            g_dec = -g_ * e * v[i, b]
                        s_vl[i, b] += g_drive * tg
                        gG[i, b] = g_drive * vli * (one - tg * tg)
                        if forget:
                            gF[i, b] = g_dec * dec * (one - dec)
                        else:
                            gF[i, b] = 0.0
                            s_rate[i, b] += g_dec
                        if elast == ASYMMETRIC:
                            s1 = S1[t, q, i, b]
                            gz[i, b] = g_e * fdt * s1 * (one - s1)
                        elif elast == SYMMETRIC:
                            s1, s2 = S1[t, q, i, b], S2[t, q, i, b]
                            p1, p2 = s1 * (one - s1), s2 * (one - s2)
                            gz[i, b] = g_e * fdt * (p1 - p2)
                            s_delta[i, b] += g_e * fdt * (p1 + p2)
                gG0 += gG
                gF0 += gF
                if el:
                    GZ[t, q] = gz
                    _wg(We, gz, gnew)            # z = zu + We^T v: dv += We dz
                for k in range(K):
                    s, d, sg, mk, hk, wk = rs[k], rd[k], sig[k], mu[k], h[k], w[k]
                    for b in range(B):            # two loops, as in _forward
                        r = R[t, q, k, b]
                        s_h[k, b] += gG[d, b] * r
                        s_w[k, b] += gF[d, b] * r
                        gr[b] = (gG[d, b] * hk + gF[d, b] * wk) * r * (one - r)
                    for b in range(B):
                        g = gr[b]
                        s_sig[k, b] += g * (v[s, b] - mk)
                        s_mu[k, b] += g
                        gnew[s, b] += g * sg
                gv[:] = gnew
            s_gl += gG0
            s_gl += gF0
            for k in range(KS):
                sk, d, sg, mk, hk, wk = ss[k], sd[k], ssig[k], smu[k], sh[k], sw[k]
                for b in range(B):            # two loops, as in _forward
                    a_ = AS[t, k, b]
                    s_sh[k, b] += gG0[d, b] * a_
                    s_sw[k, b] += gF0[d, b] * a_
                    gr[b] = (gG0[d, b] * hk + gF0[d, b] * wk) * a_ * (one - a_)
                for b in range(B):
                    g = gr[b]
                    s_ssig[k, b] += g * (u[t, sk, b] - mk)
                    s_smu[k, b] += g
                    gu[t, sk, b] += g * sg
        return (gu, gv, s_ssig.sum(axis=1), -ssig * s_smu.sum(axis=1), s_sh.sum(axis=1), s_sw.sum(axis=1),
                s_sig.sum(axis=1), -sig * s_mu.sum(axis=1), s_h.sum(axis=1), s_w.sum(axis=1), s_gl.sum(axis=1),
                s_vl.sum(axis=1), s_rate.sum(axis=1), s_delta.sum(axis=1), GZ)


def _np(t: torch.Tensor | None, dtype: torch.dtype, shape=(0,)) -> np.ndarray:
    """A contiguous numpy copy-or-view of t in ``dtype``; None -> an empty array of ``shape``."""
    if t is None:
        return np.zeros(shape, np.float32 if dtype == torch.float32 else np.float64)
    return t.detach().to(dtype).contiguous().numpy()


class _LRCSequence(torch.autograd.Function):
    """(u, zu, v0, sensory sigma, mu, h, w, recurrent sigma, mu, h, w (gathered at the synapses), We_v, gl, vl, rate,
    delta) -> V (B, T, m); analytic backward. zu, We_v None for interp, rate None with the forget gate, delta None
    unless symmetric; the w's zeros without the forget gate."""

    @staticmethod
    def forward(ctx, u, zu, v0, ssig, smu, sh, sw, sig, mu, h, w, we, gl, vl, rate, delta, idx, dt, unfolds, elast,
                forget, hybrid):
        dty = np.float32 if u.dtype == torch.float32 else np.float64
        ss, sd, rs, rd = idx
        sp = [_np(x, u.dtype) for x in (ssig, smu, sh, sw)]
        rp = [_np(x, u.dtype) for x in (sig, mu, h, w)]
        we_np, vl_np = _np(we, u.dtype, (0, 0)), _np(vl, u.dtype)
        un = _batch_last(u, dty)
        AS = _sensory(un, ss, sp[0], sp[1])
        out = _forward(AS, sd, sp[2], sp[3], _np(gl, u.dtype), _batch_last(zu, dty), _np(v0.T, u.dtype), rs, rd, *rp,
                       we_np, vl_np, _np(rate, u.dtype), _np(delta, u.dtype), float(dt), int(unfolds), int(elast),
                       bool(forget), bool(hybrid))
        ctx.saved = (un, AS, out, idx, sp, rp, we_np, vl_np, dt, elast, forget, hybrid, zu is not None,
                     rate is not None, delta is not None)
        return torch.from_numpy(out[0]).permute(2, 0, 1).contiguous()

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gV):
        un, AS, (X, VU, R, TG, SF, EP, S1, S2), (ss, sd, rs, rd), sp, rp, we_np, vl_np, dt, elast, forget, hybrid, \
            has_z, has_rate, has_delta = ctx.saved
        gXT = gV.detach().permute(1, 2, 0).contiguous().numpy().astype(X.dtype, copy=False)
        (gu, gv0, gssig, gsmu, gsh, gsw, gsig, gmu, gh, gw, ggl, gvl, grate, gdelta, GZ) = _backward(
            gXT, un, X, VU, R, TG, SF, EP, S1, S2, AS, ss, sd, *sp, rs, rd, *rp, we_np, vl_np, float(dt), int(elast),
            bool(forget), bool(hybrid))
        T = torch.from_numpy
        gzu = gwe = None
        if has_z:
            gzu = T(GZ.sum(axis=1)).permute(2, 0, 1)
            gwe = torch.einsum("tqjb,tqib->ji", T(VU), T(GZ))
        return (T(gu).permute(2, 0, 1), gzu, T(gv0).T, T(gssig), T(gsmu), T(gsh), T(gsw) if forget else None,
                T(gsig), T(gmu), T(gh), T(gw) if forget else None, gwe, T(ggl), T(gvl),
                T(grate) if has_rate else None, T(gdelta) if has_delta else None) + (None,) * 6


def lrc_sequence(cell, u: torch.Tensor, v0: torch.Tensor, dt: float, unfolds: int, eps: float) -> torch.Tensor:
    """States after each frame (B, T, m) of the LRC cell on mapped input u (B, T, n). The cell's own sub-steps and
    dt' (model.ode_unfolds, elapsed_time) hold; Network's dt, unfolds and eps are not used."""
    from synbench.neurons.lrc import ELASTANCES

    dtype = u.dtype
    if dtype not in (torch.float32, torch.float64):
        u = u.float()
    idx, (rs, rd), (ss, sd) = _synapses(cell)      # the LTC kernel's lists, cached on the cell
    c, f = cell, u.dtype
    elast = ELASTANCES.index(c.elastance)
    zu = we = delta = rate = None
    if elast != INTERP:
        wem = c.elastance_w * c.elastance_mask
        zu = (u @ wem[: c.sensory].to(f) + c.elastance_b.to(f)).contiguous()
        we = wem[c.sensory:].to(f)
        if elast == SYMMETRIC:
            delta = c.pos(c.delta).to(f)
    sens = [x[ss, sd].to(f) for x in (c.sensory_sigma, c.sensory_mu, c.sensory_h)]
    rec = [x[rs, rd].to(f) for x in (c.sigma, c.mu, c.h)]
    if c.forget_gate:
        sens.append(c.pos(c.sensory_w)[ss, sd].to(f))
        rec.append(c.pos(c.w)[rs, rd].to(f))
    else:
        sens.append(sens[2].new_zeros(sens[2].shape))
        rec.append(rec[2].new_zeros(rec[2].shape))
        rate = c.pos(c.tau).to(f)
    out = _LRCSequence.apply(u.contiguous(), zu, v0.to(f).contiguous(), *sens, *rec, we, c.pos(c.gleak).to(f),
                             c.vleak.to(f), rate, delta, idx, c.dt, c.unfolds, elast, c.forget_gate,
                             c.update_rule == "hybrid")
    return out.to(dtype)


KERNELS[("lrc", None)] = lrc_sequence
