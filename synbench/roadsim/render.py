"""Batched camera renderer: N cars, each on its own road, in one call (numpy or numba, bit-identical).

Per ground pixel: car-frame ground point -> world point -> road Frenet (s, d) by foot-point
iteration from s_car + forward distance -> analytic shading (asphalt grain, solid edge lines, dashed
centre line, verge texture with bushes, snow on shoulders and between wheel tracks in winter, haze);
other pixels get the sky gradient or the world-fixed tree line (rotates with yaw). Both backends
run the same float64 operations in the same order (no FMA: numba runs without fastmath), so their
images agree bit for bit; every transcendental function is precomputed in numpy (looks.py).
"""
from __future__ import annotations

import numpy as np

from synbench.errors import UserError
from synbench.roadsim.camera import Camera
from synbench.roadsim.looks import FINE, TEX, TREES, Look
from synbench.roadsim.road import RoadPack

try:  # a core dependency (pyproject); the numpy backend stands in where it does not import
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

TEXEL = 0.1            # m per verge-texture texel (tile 51.2 m)
FINE_TEXEL = 0.04      # m per asphalt/snow-grain texel (tile 10.24 m)
LINE_W = 0.15          # painted line width, m
DASH_PERIOD = 12.0     # centre-line dash period, m
DASH_ON = 3.0          # painted part of each period, m
TRACK_OFF = 0.85       # wheel tracks sit this far either side of a lane centre, m
TRACK_W = 0.35         # half width of a wheel track, m
FAR = 1.0e4            # lateral offset given to pixels whose foot point did not converge, m
ITERS = 3              # foot-point iterations per pixel
TREE_SCALE = TREES / (2 * np.pi)
# reciprocals: the per-pixel code multiplies (a division costs several multiplies); both backends
# use the very same constants, so they still agree bit for bit
INV_TEXEL, INV_FINE = 1.0 / TEXEL, 1.0 / FINE_TEXEL
INV_PERIOD, INV_DASH, INV_TRACK, INV_SNOW_EDGE = 1.0 / DASH_PERIOD, 1.0 / DASH_ON, 1.0 / TRACK_W, 1.0 / 0.12


def geometry(road_cfg) -> np.ndarray:
    """(half width of the pavement, lateral position of the edge lines, lane width), m."""
    lw = float(road_cfg.lane_width_m)
    return np.array([lw + float(road_cfg.shoulder_m), lw, lw])


def backend_name(name: str) -> str:
    """'auto' -> 'numba' when numba imports, else 'numpy'; 'numba' without numba is a UserError."""
    if name == "auto":
        return "numba" if numba is not None else "numpy"
    if name == "numba" and numba is None:
        raise UserError("roadsim.backend=numba but numba does not import here (pip install numba); "
                        "use roadsim.backend=auto or numpy")
    if name not in ("numba", "numpy"):
        raise UserError(f"roadsim.backend={name!r} is not valid; valid: auto, numba, numpy")
    return name


def render(pack: RoadPack, cam: Camera, look: Look, geom: np.ndarray, x, y, yaw, s_hint,
           backend: str = "auto", out: np.ndarray | None = None) -> np.ndarray:
    """Frames uint8 (N, H, W, 3) RGB of car n at world pose (x[n], y[n], yaw[n]) (m, m, rad) on
    road n of ``pack``; ``s_hint`` (N,) is the car's arc length on its road (m), the foot-point guess.
    ``out``: a C-contiguous uint8 (N, H, W, 3) array to render into (and return), e.g. a shared-memory slot."""
    n = len(pack.count)
    pose = [np.ascontiguousarray(np.broadcast_to(np.asarray(v, np.float64), (n,))) for v in (x, y, yaw, s_hint)]
    if out is None:
        out = np.empty((n, cam.height * cam.width, 3), np.uint8)
    elif out.shape != (n, cam.height, cam.width, 3) or out.dtype != np.uint8 or not out.flags.c_contiguous:
        raise ValueError(f"render: out is {out.dtype}{list(out.shape)}, expected C-contiguous "
                         f"uint8{[n, cam.height, cam.width, 3]}")
    else:
        out = out.reshape(n, cam.height * cam.width, 3)          # a view: the kernels write into the caller's array
    args = (cam.rays, look, pack, geom, *pose)
    if backend_name(backend) == "numba":
        _render_numba(out, cam.width, *args, cam=cam)
    else:
        chunk = max(1, (1 << 19) // max(1, len(cam.rays.gx)))   # bound the numpy temporaries (~4 MB each)
        for a in range(0, n, chunk):
            sl = slice(a, a + chunk)
            _render_numpy(out[sl], cam.rays, look, pack, geom, *(p[sl] for p in pose), rows=np.arange(n)[sl])
    return out.reshape(n, cam.height, cam.width, 3)


# ------------------------------------------------------------------------------------ shading (both backends)
def _ground(pal, c, kn, nv, nr, dark, cov, snow, on, h):
    """Channel c (float, 0-255 before rounding) of ground pixels: the verge colour (texture nv,
    darkening dark) and the pavement (grain nr, paint coverage cov, snow) blended by ``on``, then the
    haze h. Scalars in the numba kernel, arrays in the numpy backend: the same float64 operations."""
    g = pal[0, c] + (nv - 0.5) * kn[0]
    g = g * (1.0 - dark) + pal[1, c] * dark
    rd = pal[2, c] + (nr - 0.5) * kn[1]
    rd = rd * (1.0 - cov) + pal[3, c] * cov
    rd = rd * (1.0 - snow) + g * snow
    v = rd * on + g * (1.0 - on)
    return v * (1.0 - h) + pal[4, c] * h


# ------------------------------------------------------------------------------------ numpy
def _clip01(v):
    return np.minimum(np.maximum(v, 0.0), 1.0)


def _render_numpy(out, rays, look, pack, geom, px, py, yaw, s_hint, rows):
    pc, ps = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    # sky and tree line everywhere first; ground pixels are overwritten below
    it = np.floor((yaw[:, None] + rays.azim[None, :]) * TREE_SCALE).astype(np.int64) & (TREES - 1)
    trees = (rays.elev[None, :] < look.treeline[it]) & (rays.elev[None, :] > -0.05)
    col = np.where(trees[..., None], look.palette[5][None, None, :], look.sky[None, :, :])
    out[:] = np.floor(np.minimum(np.maximum(col, 0.0), 255.0) + 0.5).astype(np.uint8)

    gx, gy = rays.gx[None, :], rays.gy[None, :]
    wx = px[:, None] + pc * gx - ps * gy
    wy = py[:, None] + ps * gx + pc * gy
    s = s_hint[:, None] + gx
    r = rows[:, None]
    hi = pack.count[rows][:, None] - 1
    inv_ds = 1.0 / pack.ds
    for _ in range(ITERS):
        i = np.minimum(np.maximum(np.floor(s * inv_ds + 0.5).astype(np.int64), 0), hi)
        row = pack.table[r, i]
        dx = wx - row[..., 0]
        dy = wy - row[..., 1]
        t = dx * row[..., 2] + dy * row[..., 3]
        s = i * pack.ds + t
    sh, ch = row[..., 3], row[..., 2]
    d = (-dx) * sh + dy * ch
    d = np.where(np.abs(t) > pack.ds, FAR, d)
    # |cos| of the angle between the viewing ray and the road normal: lines seen edge-on alias
    # with the (long) depth footprint, lines seen across with the lateral one
    q = np.abs((-(wx - px[:, None])) * sh + (wy - py[:, None]) * ch) * rays.inv_dist[None, :]

    fl, fd = rays.fp_lat[None, :], rays.fp_depth[None, :]
    kn = look.knobs
    tx = np.floor(wx * INV_TEXEL).astype(np.int64) & (TEX - 1)
    ty = np.floor(wy * INV_TEXEL).astype(np.int64) & (TEX - 1)
    nf = look.tex[ty, tx].astype(np.float64)   # widened before any arithmetic, as the numba kernel does
    wm = _clip01(fd * 2.5)
    nv = nf * (1.0 - wm) + look.tex_low[ty, tx].astype(np.float64) * wm
    dark = _clip01((nv - kn[2]) * 8.0)
    fx = np.floor(wx * INV_FINE).astype(np.int64) & (FINE - 1)
    fy = np.floor(wy * INV_FINE).astype(np.int64) & (FINE - 1)
    nr = 0.5 + (look.fine[fy, fx].astype(np.float64) - 0.5) * (1.0 - _clip01(fd * 5.0))
    ad = np.abs(d)
    ia = 1.0 / np.maximum(np.maximum(fl, fd * q), 1e-3)
    fade = np.minimum(1.0, LINE_W * ia)
    cov_e = _clip01((LINE_W * 0.5 - np.abs(ad - geom[1])) * ia + 0.5) * fade
    sm = s - DASH_PERIOD * np.floor(s * INV_PERIOD)
    wf = _clip01(fd * INV_DASH)
    dash = np.where(sm < DASH_ON, 1.0, 0.0) * (1.0 - wf) + (DASH_ON / DASH_PERIOD) * wf
    cov_c = _clip01((LINE_W * 0.5 - ad) * ia + 0.5) * fade * dash
    cov = np.maximum(cov_e, cov_c) * (1.0 - kn[3] * _clip01((nr - 0.35) * 3.0))
    snow_sh = kn[4] * _clip01((ad - (geom[1] - 0.45 + 0.8 * (nf - 0.5))) * INV_SNOW_EDGE + 0.5)
    u = np.abs(ad - geom[2] * 0.5)
    track = _clip01(1.0 - np.abs(u - TRACK_OFF) * INV_TRACK)
    snow = np.maximum(snow_sh, kn[5] * (1.0 - track) * _clip01((nf - 0.3) * 2.5))
    on = _clip01((geom[0] - ad) * ia + 0.5)
    h = look.haze_w[None, :]
    pal = look.palette
    g_idx = np.flatnonzero(rays.ground_index >= 0)
    for c in range(3):
        v = _ground(pal, c, kn, nv, nr, dark, cov, snow, on, h)
        out[:, g_idx, c] = np.floor(np.minimum(np.maximum(v, 0.0), 255.0) + 0.5).astype(np.uint8)


# ------------------------------------------------------------------------------------ numba
#: rows of Plan.gtab: per ground pixel, the car-independent factors of the shading (each computed
#: in numpy by the very operation the per-pixel code would apply, so using it changes no bit)
#: rows of the kernel's per-(car, row) scratch buffer: the values pass 1 gathers for pass 2
B_WX, B_WY, B_S, B_T, B_DX, B_DY, B_SH, B_CH, B_NF, B_NL, B_FN = range(11)
G_X, G_Y, G_INV_DIST, G_FL, G_FD, G_WM, G_WM1, G_NRW, G_WF1, G_DFAR, G_H1, G_HAZE = range(12)   # G_HAZE..+2: pal[4, c] * h


class Plan:
    """Per (camera, look) tables of the numba kernel, built once: everything that does not depend on the car.

    gtab (12 + 2, G) float64: G_* rows; row_k (H + 1,) int64: ground pixels of image row r are
    k = row_k[r] .. row_k[r+1]-1, at pixels gpix[k]; sky pixels of row r are sky_pix[row_s[r]:row_s[r+1]]
    with their final colour sky_u8 (P, 3) unless they are tree-line candidates (tree_pix[row_t[r]:row_t[r+1]],
    the sky pixels whose elevation lies between -0.05 rad and the highest tree top), drawn tree_u8 (3,).
    """

    def __init__(self, cam: Camera, look: Look):
        rays, h, w = cam.rays, cam.height, cam.width
        gi = rays.ground_index.reshape(h, w)
        fd = rays.fp_depth
        wm = _clip01(fd * 2.5)
        wf = _clip01(fd * INV_DASH)
        haze = look.haze_w
        rows = [rays.gx, rays.gy, rays.inv_dist, rays.fp_lat, fd, wm, 1.0 - wm, 1.0 - _clip01(fd * 5.0),
                1.0 - wf, (DASH_ON / DASH_PERIOD) * wf, 1.0 - haze] + [look.palette[4, c] * haze for c in range(3)]
        self.gtab = np.ascontiguousarray(np.stack(rows))
        self.gpix = np.flatnonzero(rays.ground_index >= 0).astype(np.int64)
        self.row_k = np.concatenate([[0], np.cumsum((gi >= 0).sum(axis=1))]).astype(np.int64)
        sky = rays.ground_index < 0
        cand = sky & (rays.elev > -0.05) & (rays.elev < look.treeline.max())
        self.sky_pix = np.flatnonzero(sky).astype(np.int64)
        self.row_s = np.concatenate([[0], np.cumsum(sky.reshape(h, w).sum(axis=1))]).astype(np.int64)
        self.tree_pix = np.flatnonzero(cand).astype(np.int64)
        self.row_t = np.concatenate([[0], np.cumsum(cand.reshape(h, w).sum(axis=1))]).astype(np.int64)
        u8 = lambda v: np.floor(np.minimum(np.maximum(v, 0.0), 255.0) + 0.5).astype(np.uint8)   # noqa: E731
        self.sky_u8 = np.ascontiguousarray(u8(look.sky))
        self.tree_u8 = u8(look.palette[5])
        self.tex2 = np.ascontiguousarray(np.stack([look.tex, look.tex_low], axis=-1))   # one cache line for both samples
        self.width = int((gi >= 0).sum(axis=1).max(initial=1)) or 1   # scratch length: most ground pixels in a row


_PLANS: dict = {}


def plan_for(cam: Camera, look: Look) -> Plan:
    """The (cached) Plan of ``cam`` and ``look`` (looks.look_for hands out the same Look object per key)."""
    key = (cam, id(look))
    hit = _PLANS.get(key)
    if hit is None or hit[0] is not look:
        if len(_PLANS) > 32:
            _PLANS.clear()
        hit = _PLANS[key] = (look, Plan(cam, look))
    return hit[1]


#: image rows per parallel task: enough work to amortise the task's scratch buffers
ROWS_PER_TASK = 16


def _render_numba(out, width, rays, look, pack, geom, px, py, yaw, s_hint, *, cam: Camera):
    pl = plan_for(cam, look)
    _kernel2(out, cam.height, pl.gtab, pl.gpix, pl.row_k, pl.sky_pix, pl.row_s, pl.tree_pix, pl.row_t, pl.sky_u8,
             pl.tree_u8, pl.width, rays.elev, rays.azim, look.palette, look.knobs, pl.tex2, look.fine,
             look.treeline, pack.table, pack.count, float(pack.ds), geom, px, py, np.cos(yaw), np.sin(yaw), yaw, s_hint)


def _chan_py(pal, c, kn, nv, nr, dark, cov, snow, on, h1, hz):
    """Channel c of a ground pixel as uint8: _ground's operations with the haze factors 1 - h, pal[4, c] * h
    taken from the plan."""
    g = pal[0, c] + (nv - 0.5) * kn[0]
    g = g * (1.0 - dark) + pal[1, c] * dark
    rd = pal[2, c] + (nr - 0.5) * kn[1]
    rd = rd * (1.0 - cov) + pal[3, c] * cov
    rd = rd * (1.0 - snow) + g * snow
    v = rd * on + g * (1.0 - on)
    v = v * h1 + hz
    return np.uint32(np.floor(min(max(v, 0.0), 255.0) + 0.5))


def _shade_py(m, k0, gtab, buf, rgb, xn, yn, ds, pal, kn, geom):
    """Pass 2 of the kernel: the shading of the m ground pixels k0.. of one (car, row) from the gathered
    values buf (B_* rows), packed r | g << 8 | b << 16 into rgb[j]. One store stream and no branches,
    so LLVM vectorises it (k unsigned: a signed index gets numba's negative-index wraparound, a select
    that makes every gtab load look like a gather, and LLVM's cost model then keeps the loop scalar)."""
    for j in range(m):
        k = np.uint64(k0 + j)
        sh = buf[B_SH, j]
        ch = buf[B_CH, j]
        d = (-buf[B_DX, j]) * sh + buf[B_DY, j] * ch
        d = FAR if abs(buf[B_T, j]) > ds else d
        q = abs((-(buf[B_WX, j] - xn)) * sh + (buf[B_WY, j] - yn) * ch) * gtab[G_INV_DIST, k]
        fd = gtab[G_FD, k]
        nf = buf[B_NF, j]
        nv = nf * gtab[G_WM1, k] + buf[B_NL, j] * gtab[G_WM, k]
        dark = min(max((nv - kn[2]) * 8.0, 0.0), 1.0)
        ad = abs(d)
        ia = 1.0 / max(max(gtab[G_FL, k], fd * q), 1e-3)
        on = min(max((geom[0] - ad) * ia + 0.5, 0.0), 1.0)
        nr = 0.5 + (buf[B_FN, j] - 0.5) * gtab[G_NRW, k]
        fade = min(1.0, LINE_W * ia)
        cov_e = min(max((LINE_W * 0.5 - abs(ad - geom[1])) * ia + 0.5, 0.0), 1.0) * fade
        s = buf[B_S, j]
        sm = s - DASH_PERIOD * np.floor(s * INV_PERIOD)
        dash = (gtab[G_WF1, k] if sm < DASH_ON else 0.0) + gtab[G_DFAR, k]
        cov_c = min(max((LINE_W * 0.5 - ad) * ia + 0.5, 0.0), 1.0) * fade * dash
        cov = max(cov_e, cov_c) * (1.0 - kn[3] * min(max((nr - 0.35) * 3.0, 0.0), 1.0))
        snow_sh = kn[4] * min(max((ad - (geom[1] - 0.45 + 0.8 * (nf - 0.5))) * INV_SNOW_EDGE + 0.5, 0.0), 1.0)
        u = abs(ad - geom[2] * 0.5)
        track = min(max(1.0 - abs(u - TRACK_OFF) * INV_TRACK, 0.0), 1.0)
        snow = max(snow_sh, kn[5] * (1.0 - track) * min(max((nf - 0.3) * 2.5, 0.0), 1.0))
        h1 = gtab[G_H1, k]
        r = _chan(pal, 0, kn, nv, nr, dark, cov, snow, on, h1, gtab[G_HAZE, k])
        g = _chan(pal, 1, kn, nv, nr, dark, cov, snow, on, h1, gtab[G_HAZE + 1, k])
        b = _chan(pal, 2, kn, nv, nr, dark, cov, snow, on, h1, gtab[G_HAZE + 2, k])
        rgb[j] = r | (g << np.uint32(8)) | (b << np.uint32(16))


def _kernel2_py(out, height, gtab, gpix, row_k, sky_pix, row_s, tree_pix, row_t, sky_u8, tree_u8, scratch_w,
                elev, azim, pal, kn, tex2, fine, treeline, road, count, ds, geom, px, py, pc, ps, yaw, s_hint):
    """The numpy backend's operations per pixel, in three passes per (car, image row): a scalar pass
    with the gathers (foot point on the road table, texture samples), a branch-free pass with all the
    shading arithmetic (which LLVM vectorises), and the copy into the frame. Branch-free means the
    pavement terms are also computed where on == 0 (rd * 0 + g * 1 == g exactly, as in numpy)."""
    n_cars = out.shape[0]
    jobs = n_cars * height
    tasks = (jobs + ROWS_PER_TASK - 1) // ROWS_PER_TASK
    inv_ds = 1.0 / ds
    for task in numba.prange(tasks):
        buf = np.empty((11, scratch_w))
        rgb = np.empty(scratch_w, np.uint32)
        for job in range(task * ROWS_PER_TASK, min(jobs, (task + 1) * ROWS_PER_TASK)):
            n = job // height
            r = job - n * height
            # sky and tree line
            for a in range(row_s[r], row_s[r + 1]):
                p = sky_pix[a]
                out[n, p, 0] = sky_u8[p, 0]
                out[n, p, 1] = sky_u8[p, 1]
                out[n, p, 2] = sky_u8[p, 2]
            for a in range(row_t[r], row_t[r + 1]):
                p = tree_pix[a]
                it = int(np.floor((yaw[n] + azim[p]) * TREE_SCALE)) & (TREES - 1)
                if elev[p] < treeline[it]:
                    out[n, p, 0] = tree_u8[0]
                    out[n, p, 1] = tree_u8[1]
                    out[n, p, 2] = tree_u8[2]
            k0 = row_k[r]
            m = row_k[r + 1] - k0
            if m == 0:
                continue
            hi = count[n] - 1
            xn, yn, cn, sn, s0 = px[n], py[n], pc[n], ps[n], s_hint[n]
            # pass 1: gathers. The foot-point iterations stop once the sample index repeats: the rest would
            # repeat it exactly, so this gives numpy's ITERS iterations bit for bit (and was 1.23x faster
            # than running all of them branch-free, 375 cars at 78x200, measured on one and two threads).
            # int() truncates where numpy floors: both give the same index after the clamp to >= 0
            # (they differ only on (-1, 0), which the clamp sends to 0), for |s| / ds < 2**62
            rn = road[n]
            for j in range(m):
                kj = np.uint64(k0 + j)
                gx = gtab[G_X, kj]
                gy = gtab[G_Y, kj]
                wx = xn + cn * gx - sn * gy
                wy = yn + sn * gx + cn * gy
                s = s0 + gx
                i = 0
                dx = 0.0
                dy = 0.0
                t = 0.0
                prev = -1
                for _ in range(ITERS):
                    i = min(max(int(s * inv_ds + 0.5), 0), hi)
                    if i == prev:
                        break
                    prev = i
                    u = np.uint64(i)   # unsigned: no negative-index wraparound in the address arithmetic
                    dx = wx - rn[u, 0]
                    dy = wy - rn[u, 1]
                    t = dx * rn[u, 2] + dy * rn[u, 3]
                    s = i * ds + t
                buf[B_WX, j] = wx
                buf[B_WY, j] = wy
                buf[B_S, j] = s
                buf[B_T, j] = t
                buf[B_DX, j] = dx
                buf[B_DY, j] = dy
                buf[B_SH, j] = rn[i, 3]
                buf[B_CH, j] = rn[i, 2]
                tx = np.uint64(int(np.floor(wx * INV_TEXEL)) & (TEX - 1))
                ty = np.uint64(int(np.floor(wy * INV_TEXEL)) & (TEX - 1))
                buf[B_NF, j] = tex2[ty, tx, 0]
                buf[B_NL, j] = tex2[ty, tx, 1]
                fx = np.uint64(int(np.floor(wx * INV_FINE)) & (FINE - 1))
                fy = np.uint64(int(np.floor(wy * INV_FINE)) & (FINE - 1))
                buf[B_FN, j] = fine[fy, fx]
            # pass 2: shading, branch-free
            _shade(m, k0, gtab, buf, rgb, xn, yn, ds, pal, kn, geom)
            # pass 3: into the frame
            for j in range(m):
                p = gpix[k0 + j]
                v = rgb[j]
                out[n, p, 0] = v & 255
                out[n, p, 1] = (v >> 8) & 255
                out[n, p, 2] = v >> 16


def _render_numba_v1(out, width, rays, look, pack, geom, px, py, yaw, s_hint):
    _kernel(out, width, rays.ground_index, rays.gx, rays.gy, rays.inv_dist, rays.fp_lat, rays.fp_depth, rays.elev, rays.azim,
            look.sky, look.haze_w, look.palette, look.knobs, look.tex, look.tex_low, look.fine, look.treeline,
            pack.table, pack.count, float(pack.ds), geom,
            px, py, np.cos(yaw), np.sin(yaw), yaw, s_hint)


def _kernel_v1_py(out, width, gidx, gxa, gya, inv_dist, fpl, fpd, elev, azim, sky, haze_w, pal, kn, tex, tex_low, fine,
               treeline, road, count, ds, geom, px, py, pc, ps, yaw, s_hint):
    """Scalar twin of _render_numpy, one (car, image row) per parallel iteration. Its two shortcuts
    (stop iterating once the foot-point sample repeats; skip the pavement terms where on == 0) give
    exactly the values the full computation would."""
    n_cars = out.shape[0]
    height = out.shape[1] // width
    for job in numba.prange(n_cars * height):
        n = job // height
        row = job - n * height
        hi = count[n] - 1
        inv_ds = 1.0 / ds
        for col in range(width):
            p = row * width + col
            k = gidx[p]
            if k < 0:
                it = int(np.floor((yaw[n] + azim[p]) * TREE_SCALE)) & (TREES - 1)
                tree = elev[p] < treeline[it] and elev[p] > -0.05
                for c in range(3):
                    v = pal[5, c] if tree else sky[p, c]
                    out[n, p, c] = np.uint8(np.floor(min(max(v, 0.0), 255.0) + 0.5))
                continue
            gx = gxa[k]
            gy = gya[k]
            wx = px[n] + pc[n] * gx - ps[n] * gy
            wy = py[n] + ps[n] * gx + pc[n] * gy
            s = s_hint[n] + gx
            i = -1
            dx = 0.0
            dy = 0.0
            t = 0.0
            for _ in range(ITERS):
                j = min(max(int(np.floor(s * inv_ds + 0.5)), 0), hi)
                if j == i:   # same sample again: the rest of the iterations would repeat this one exactly
                    break
                i = j
                dx = wx - road[n, i, 0]
                dy = wy - road[n, i, 1]
                t = dx * road[n, i, 2] + dy * road[n, i, 3]
                s = i * ds + t
            sh = road[n, i, 3]
            ch = road[n, i, 2]
            d = (-dx) * sh + dy * ch
            if abs(t) > ds:
                d = FAR
            q = abs((-(wx - px[n])) * sh + (wy - py[n]) * ch) * inv_dist[k]
            fl = fpl[k]
            fd = fpd[k]
            tx = int(np.floor(wx * INV_TEXEL)) & (TEX - 1)
            ty = int(np.floor(wy * INV_TEXEL)) & (TEX - 1)
            nf = tex[ty, tx]
            wm = min(max(fd * 2.5, 0.0), 1.0)
            nv = nf * (1.0 - wm) + tex_low[ty, tx] * wm
            dark = min(max((nv - kn[2]) * 8.0, 0.0), 1.0)
            ad = abs(d)
            ia = 1.0 / max(max(fl, fd * q), 1e-3)
            on = min(max((geom[0] - ad) * ia + 0.5, 0.0), 1.0)
            h = haze_w[k]
            if on == 0.0:   # verge only: rd * 0 + g * 1 == g exactly, so skip the pavement terms
                for c in range(3):
                    g = pal[0, c] + (nv - 0.5) * kn[0]
                    g = g * (1.0 - dark) + pal[1, c] * dark
                    v = g * (1.0 - h) + pal[4, c] * h
                    out[n, p, c] = np.uint8(np.floor(min(max(v, 0.0), 255.0) + 0.5))
                continue
            fx = int(np.floor(wx * INV_FINE)) & (FINE - 1)
            fy = int(np.floor(wy * INV_FINE)) & (FINE - 1)
            nr = 0.5 + (fine[fy, fx] - 0.5) * (1.0 - min(max(fd * 5.0, 0.0), 1.0))
            fade = min(1.0, LINE_W * ia)
            cov_e = min(max((LINE_W * 0.5 - abs(ad - geom[1])) * ia + 0.5, 0.0), 1.0) * fade
            sm = s - DASH_PERIOD * np.floor(s * INV_PERIOD)
            wf = min(max(fd * INV_DASH, 0.0), 1.0)
            dash = (1.0 if sm < DASH_ON else 0.0) * (1.0 - wf) + (DASH_ON / DASH_PERIOD) * wf
            cov_c = min(max((LINE_W * 0.5 - ad) * ia + 0.5, 0.0), 1.0) * fade * dash
            cov = max(cov_e, cov_c) * (1.0 - kn[3] * min(max((nr - 0.35) * 3.0, 0.0), 1.0))
            snow_sh = kn[4] * min(max((ad - (geom[1] - 0.45 + 0.8 * (nf - 0.5))) * INV_SNOW_EDGE + 0.5, 0.0), 1.0)
            u = abs(ad - geom[2] * 0.5)
            track = min(max(1.0 - abs(u - TRACK_OFF) * INV_TRACK, 0.0), 1.0)
            snow = max(snow_sh, kn[5] * (1.0 - track) * min(max((nf - 0.3) * 2.5, 0.0), 1.0))
            for c in range(3):
                v = _ground_jit(pal, c, kn, nv, nr, dark, cov, snow, on, h)
                out[n, p, c] = np.uint8(np.floor(min(max(v, 0.0), 255.0) + 0.5))


_ground_jit = numba.njit(inline="always", cache=True)(_ground) if numba is not None else _ground
_kernel = numba.njit(parallel=True, cache=True)(_kernel_v1_py) if numba is not None else None
_chan = numba.njit(inline="always", cache=True)(_chan_py) if numba is not None else None
_shade = numba.njit(nogil=True, cache=True)(_shade_py) if numba is not None else None
_kernel2 = numba.njit(parallel=True, nogil=True, cache=True)(_kernel2_py) if numba is not None else None
