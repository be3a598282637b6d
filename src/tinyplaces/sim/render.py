"""A 2.5-D ray caster and a camera model: compiled kernels (:mod:`tinyplaces.sim._kernels`,
numba) and their NumPy reference, which gives the same bytes where numba is missing.

One ray per image column is cast against the vertical faces of the scene (walls,
lintels, furniture boxes of limited height). The nearest full-height wall gives the
background of the column; up to ``N_LAYERS`` nearer faces are drawn over it from far to
near, each between its bottom and top edge; a box face hit from inside (its back) is
drawn in the colour of the box top, which leaves exactly the top surface visible behind
the front face. Floor and ceiling pixels get their depth from the row alone
(``depth = camera height / tan(angle below the horizon)``). Everything a pixel shows is
an index into one bank of baked radiances (walls, floor, ceiling, box tops), gathered
once per frame.

Camera: pinhole, horizontal field of view ``FOV`` (COLD's exact value is not available
here; 58 degrees is assumed), optical axis horizontal at ``CAMERA_HEIGHT``; auto-exposure
that follows the scene brightness with a lag and a limited range, vignetting, horizontal
motion blur proportional to the turn rate, signal-dependent sensor noise growing with the
gain (standard normals looked up from 16 random bits), gamma 2.2, then JPEG. Shapes: the
internal image is (h, w, 3) float32, rows top to bottom, columns left to right.
"""

import functools
import io
import logging

import numpy as np
from PIL import Image
from scipy.special import ndtri

from tinyplaces.sim import light as lt
from tinyplaces.sim import textures as tx

FOV = np.deg2rad(58.0)
CAMERA_HEIGHT = 1.05
N_LAYERS = 6
EXPOSURE_TIME = 1.0 / 25.0
KEY = 0.17

logger = logging.getLogger(__name__)


@functools.lru_cache(maxsize=1)
def compiled():
    """The compiled kernels (:mod:`tinyplaces.sim._kernels`), or None without numba.

    Both paths give the same images (tested); the NumPy one is 3-5x slower.
    """
    try:
        from tinyplaces.sim import _kernels
    except ImportError as e:
        logger.warning("numba not available (%s): the simulator runs its NumPy code, "
                       "several times slower", e)
        return None
    return _kernels


def warm_up():
    """Import the kernels and compile them (or load them from numba's cache) for the
    argument types of :func:`render_sequence`'s calls: done once before worker processes
    are forked, they inherit the compiled code instead of compiling it each."""
    K = compiled()
    if K is None:
        return
    f64, i64 = np.zeros((1, 2)), np.zeros(1, np.int64)
    one = np.zeros(1)
    K.raycast(f64, f64 + 1.0, np.zeros(1, np.int8), one, one + 1.0, one, i64, i64, i64,
              one + 1.0, np.ones(8, bool), i64, i64, i64, i64 + 1, 0.0, 0.0, 1.0, 0.0, 2, 2,
              1.0, CAMERA_HEIGHT, 1.0, 2.5, np.float32(2.5), 1, 1, 1.0, 0.0, 0.0, 1, 2, 3,
              N_LAYERS, np.zeros((2, 2), np.int32))
    bits = np.frombuffer(bytes(24), np.uint16)
    out = np.empty((2, 2, 3), np.uint8)
    K.develop(np.zeros((8, 3), np.float32), np.zeros((2, 2), np.int32), np.float32(1.0),
              np.ones((2, 2, 1), np.float32)[..., 0], 0, np.float32(1.0), bits[:4].reshape(2, 2),
              bits[4:7].reshape(1, 1, 3), _NORMAL, _GAMMA, out)
    K.upsample2(out, np.empty((4, 4, 3), np.uint8))
    P = np.zeros((1, 3))
    K.window_and_lamp_light(P, P, np.zeros((1, 6)), 1.0, 0.0, P, 1.0, np.zeros(1))
    K.sunlit(P, np.zeros((1, 4)), np.zeros((1, 6)), 1.0, 0.0, 1.0, np.zeros(1, bool))


class Baked:
    """The arrays of a scene lit under one condition, ready to render.

    ``bank`` (n_texels, 3) float32 holds every radiance: the wall/furniture textures
    (one after the other, each column by column, so that the pixels of an image column
    read neighbouring texels), then the floor grid, the ceiling grid and one top colour
    per face; ``opaque`` (n_texels,) bool marks non-transparent texels. Face ``j`` shows
    texel ``cbase[j] + u * colh[j] + v`` at atlas column ``u`` (in ``cmin[j]..cmax[j]``)
    and row ``v`` (in ``0..vmax[j]``).
    """


def bake(scene, surfaces, cond, *, room_of_point=None):
    """Light ``surfaces`` (static and dynamic) of ``scene`` under ``cond``."""
    lt.check_condition(cond)
    d = scene.density
    H = scene.height
    sun = lt.sun_direction(scene.style)
    occ = {code: [] for code in scene.rooms}
    for s in surfaces:
        if s.kind == 1:
            occ.setdefault(s.room, []).append((*s.p0, *s.p1, s.zb, s.zt))
    lights = {code: lt.RoomLights(r, H, occ.get(code, [])) for code, r in scene.rooms.items()}
    # ---- atlas: one entry per (texture, placement) -----------------------------------
    entries = {}
    seg_entry = []
    for s in surfaces:
        L = float(np.hypot(s.p1[0] - s.p0[0], s.p1[1] - s.p0[1]))
        ex, ey = (s.p1[0] - s.p0[0]) / L, (s.p1[1] - s.p0[1]) / L
        ox, oy = s.p0[0] - ex * s.u0, s.p0[1] - ey * s.u0
        key = (id(s.texture), round(ox, 3), round(oy, 3), round(ex, 3), round(ey, 3), s.zb)
        if key not in entries:
            entries[key] = (s.texture, (ox, oy), (ex, ey), s.zb, s.room)
        seg_entry.append(key)
    keys = list(entries)
    widths = [entries[k][0].rgb.shape[1] for k in keys]
    offs = np.concatenate([[0], np.cumsum(widths)])
    sizes = [entries[k][0].rgb.shape[0] * entries[k][0].rgb.shape[1] for k in keys]
    base = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    n_atlas = int(base[-1])
    atlas = np.empty((n_atlas, 3), np.float32)
    opaque = np.empty(n_atlas, bool)
    for i, k in enumerate(keys):
        tex, (ox, oy), (ex, ey), zb, room = entries[k]
        h, w = tex.rgb.shape[:2]
        step = 4
        vs = np.arange(step // 2, h + step // 2, step)[: (h + step - 1) // step]
        us = np.arange(step // 2, w + step // 2, step)[: (w + step - 1) // step]
        Z, U = np.meshgrid(zb + (vs + 0.5) / d, (us + 0.5) / d, indexing="ij")
        P = np.stack([ox + ex * U, oy + ey * U, Z], -1).reshape(-1, 3)
        N = np.broadcast_to(np.array([-ey, ex, 0.0]), P.shape)
        E = lt.irradiance(P, N, lights[room], cond, sun).reshape(Z.shape)
        E = lt.upsample(E, (h, w))
        rad = lt.shade(tex.rgb, tex.kind, E, cond, room_glow=0.3)
        atlas[base[i] : base[i + 1]] = rad.transpose(1, 0, 2).reshape(-1, 3)
        opaque[base[i] : base[i + 1]] = (tex.kind != tx.TRANSPARENT).T.reshape(-1)
    # ---- floor and ceiling grids ------------------------------------------------------
    fd = d / 2
    bx0, by0, bx1, by1 = scene.bounds
    gw = int(np.ceil((bx1 - bx0) * fd))
    gh = int(np.ceil((by1 - by0) * fd))
    falb = np.full((gh, gw, 3), 0.15, np.float32)
    for x0, y0, x1, y1, t in scene.floor_rects:
        c0, r0 = int((x0 - bx0) * fd), int((y0 - by0) * fd)
        c1, r1 = int(np.ceil((x1 - bx0) * fd)), int(np.ceil((y1 - by0) * fd))
        th, tw = min(r1 - r0, t.rgb.shape[0]), min(c1 - c0, t.rgb.shape[1])
        falb[r0 : r0 + th, c0 : c0 + tw] = t.rgb[:th, :tw]
    calb = np.empty((gh, gw, 3), np.float32)
    cg = tx.ceiling(
        np.random.default_rng(7), gh, gw, fd, scene.style["ceiling"], scene.style["ceiling_panels"]
    )
    calb[:] = cg.rgb
    ckind = np.zeros((gh, gw), np.uint8)
    room_idx = np.full((gh, gw), -1, np.int32)
    codes = list(scene.rooms)
    for j, code in enumerate(codes):
        r = scene.rooms[code]
        m = 0.08
        c0, r0 = max(int((r.x0 - m - bx0) * fd), 0), max(int((r.y0 - m - by0) * fd), 0)
        c1, r1 = int(np.ceil((r.x1 + m - bx0) * fd)), int(np.ceil((r.y1 + m - by0) * fd))
        room_idx[r0:r1, c0:c1] = np.where(room_idx[r0:r1, c0:c1] < 0, j, room_idx[r0:r1, c0:c1])
        lamps_on = lt.LIGHT[cond]["lamps_everywhere"] or lights[code].lamps_by_day
        for lx, ly in r.lamps:  # fluorescent fixtures 1.2 x 0.3 m
            a0, b0 = int((lx - 0.6 - bx0) * fd), int((ly - 0.15 - by0) * fd)
            a1, b1 = int((lx + 0.6 - bx0) * fd), int((ly + 0.15 - by0) * fd)
            calb[b0:b1, a0:a1] = (0.97, 0.97, 0.95)
            calb[b0 : b0 + 1, a0:a1] = 0.4
            calb[b1 - 1 : b1, a0:a1] = 0.4
            if lamps_on:
                ckind[b0 + 1 : b1 - 1, a0:a1] = tx.EMISSIVE
    room_idx[room_idx < 0] = 0
    fE = np.zeros((gh, gw), np.float64)
    cE = np.zeros((gh, gw), np.float64)
    step = 2
    rr, cc = np.mgrid[step // 2 : gh : step, step // 2 : gw : step]
    X = bx0 + (cc + 0.5) / fd
    Y = by0 + (rr + 0.5) / fd
    ridx = room_idx[rr, cc]
    fEc = np.zeros(X.shape)
    cEc = np.zeros(X.shape)
    for j, code in enumerate(codes):
        m = ridx == j
        if not m.any():
            continue
        n = int(m.sum())
        P = np.stack([X[m], Y[m], np.zeros(n)], -1)
        fEc[m] = lt.irradiance(
            P, np.broadcast_to([0.0, 0.0, 1.0], P.shape), lights[code], cond, sun
        )
        P[:, 2] = H
        cEc[m] = lt.irradiance(
            P, np.broadcast_to([0.0, 0.0, -1.0], P.shape), lights[code], cond, sun
        )
    fE = lt.upsample(fEc, (gh, gw))
    cE = lt.upsample(cEc, (gh, gw))
    frad = lt.shade(falb, np.zeros((gh, gw), np.uint8), fE, cond)
    crad = lt.shade(calb, np.zeros((gh, gw), np.uint8), cE + 0.04, cond)
    crad[ckind == tx.EMISSIVE] = lt.LAMP_RADIANCE
    # ---- faces -> arrays -------------------------------------------------------------
    S = len(surfaces)
    P0 = np.array([s.p0 for s in surfaces], np.float64)
    P1 = np.array([s.p1 for s in surfaces], np.float64)
    tops = np.zeros((S, 3), np.float32)
    for i, s in enumerate(surfaces):
        mx, my = (s.p0[0] + s.p1[0]) / 2, (s.p0[1] + s.p1[1]) / 2
        E = lt.irradiance(
            np.array([[mx, my, s.zt]]), np.array([[0.0, 0.0, 1.0]]), lights[s.room], cond, sun
        )[0]
        tops[i] = np.asarray(s.top, np.float32) * E
    key_index = {k: i for i, k in enumerate(keys)}
    col0 = np.array([offs[key_index[k]] for k in seg_entry], np.float64)
    colw = np.array([widths[key_index[k]] for k in seg_entry], np.int64)
    texh = np.array([entries[k][0].rgb.shape[0] for k in seg_entry], np.int64)
    u0 = np.array([s.u0 for s in surfaces])
    B = Baked()
    B.density = d
    B.height = H
    B.kind = np.array([s.kind for s in surfaces], np.int8)
    B.P0, B.E = P0, P1 - P0
    B.length = np.hypot(B.E[:, 0], B.E[:, 1])
    B.zb = np.array([s.zb for s in surfaces])
    B.zt = np.array([s.zt for s in surfaces])
    B.cu0 = col0 + u0 * d
    B.cmin = col0.astype(np.int64)
    B.cmax = (col0 + colw - 1).astype(np.int64)
    B.vmax = texh - 1
    B.colh = texh
    B.cbase = np.array([base[key_index[k]] - offs[key_index[k]] * texh_k
                        for k, texh_k in zip(seg_entry, texh, strict=True)], np.int64)
    B.floor_origin = (bx0, by0)
    B.grid = (gh, gw)
    B.grid_density = fd
    B.off_floor = n_atlas
    B.off_ceil = n_atlas + gh * gw
    B.off_top = n_atlas + 2 * gh * gw
    B.bank = np.concatenate(
        [atlas, frad.reshape(-1, 3).astype(np.float32, copy=False),
         crad.reshape(-1, 3).astype(np.float32, copy=False), tops]
    )
    B.opaque = np.concatenate([opaque, np.ones(2 * gh * gw + S, bool)])
    B.walls = np.flatnonzero(B.kind == 0)
    B.others = np.flatnonzero(B.kind != 0)
    return B


def _cast(B, sel, x, y, Dx, Dy):
    """Ray/face intersections: depth t (w, k) and position s in [0, 1] along each face."""
    Ex, Ey = B.E[sel, 0], B.E[sel, 1]
    qx, qy = B.P0[sel, 0] - x, B.P0[sel, 1] - y
    den = Dx[:, None] * Ey[None, :] - Dy[:, None] * Ex[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / den
        t = (qx * Ey - qy * Ex)[None, :] * inv
        s = (qx[None, :] * Dy[:, None] - qy[None, :] * Dx[:, None]) * inv
    hit = (t > 0.02) & (s >= 0.0) & (s <= 1.0) & np.isfinite(t)
    return t, s, hit, den > 0


def render(B, x, y, heading, width, height):
    """Radiance image (height, width, 3) float32 seen from pose (x, y, heading)."""
    return np.take(B.bank, bank_index(B, x, y, heading, width, height), axis=0)


def bank_index(B, x, y, heading, width, height, *, kernels=True, out=None):
    """Index into ``B.bank`` (height, width) int32 of what each pixel shows.

    ``kernels=False``: the NumPy reference, whatever is installed; ``out``: a (height,
    width) int32 array to write the index into (and return).
    """
    K = compiled() if kernels else None
    if K is None:
        idx = _bank_index_numpy(B, x, y, heading, width, height)
        if out is None:
            return idx
        out[...] = idx
        return out
    if not len(B.walls):
        raise ValueError("a scene without full-height walls cannot be rendered")
    idx = np.empty((height, width), np.int32) if out is None else out
    f = (width / 2) / np.tan(FOV / 2)
    # NumPy compares float32 heights with a Python float in float32
    Hz = np.float32(B.height) if isinstance(B.height, float) else np.float64(B.height)
    K.raycast(B.P0, B.E, B.kind, B.zb, B.zt, B.cu0, B.cmin, B.cmax, B.vmax, B.length,
              B.opaque, B.walls, B.others, B.cbase, B.colh, float(x), float(y),
              float(np.cos(heading)), float(np.sin(heading)), int(width), int(height),
              float(f), CAMERA_HEIGHT, float(B.density), float(B.height), Hz,
              int(B.grid[0]), int(B.grid[1]), float(B.grid_density),
              float(B.floor_origin[0]), float(B.floor_origin[1]), int(B.off_floor),
              int(B.off_ceil), int(B.off_top), N_LAYERS, idx)
    return idx


def _bank_index_numpy(B, x, y, heading, width, height):
    f = (width / 2) / np.tan(FOV / 2)
    a = (np.arange(width) + 0.5 - width / 2) / f
    c, sn = np.cos(heading), np.sin(heading)
    Dx = c + a * sn  # forward + a * right; right = (sin, -cos)
    Dy = sn - a * c
    rows = np.arange(height)
    b = (height / 2 - (rows + 0.5)) / f  # (h,) slope, positive up
    ch = CAMERA_HEIGHT
    d = B.density
    # ---- cull faces entirely behind the camera ---------------------------------------
    fx0 = (B.P0[:, 0] - x) * c + (B.P0[:, 1] - y) * sn
    fx1 = (B.P0[:, 0] + B.E[:, 0] - x) * c + (B.P0[:, 1] + B.E[:, 1] - y) * sn
    ahead = (fx0 > -0.05) | (fx1 > -0.05)
    walls = B.walls[ahead[B.walls]]
    others = B.others[ahead[B.others]]
    # ---- background: nearest full-height wall per column ------------------------------
    t, s, hit, front = _cast(B, walls, x, y, Dx, Dy)
    tw = np.where(hit & front, t, np.inf)
    iw = np.argmin(tw, axis=1)
    cols = np.arange(width)
    tmin = tw[cols, iw]
    tmin = np.where(np.isfinite(tmin), tmin, 50.0)
    seg = walls[iw]
    sw = s[cols, iw]
    colw = np.clip((B.cu0[seg] + sw * B.length[seg] * d).astype(np.int64), B.cmin[seg], B.cmax[seg])
    # float32 / int32 from here: the per-pixel work dominates the frame time
    b32 = b.astype(np.float32)
    z = np.float32(ch) + b32[:, None] * tmin.astype(np.float32)[None, :]  # (h, w) height seen
    v = (z * np.float32(d)).astype(np.int32)
    np.clip(v, 0, B.vmax[seg].astype(np.int32)[None, :], out=v)
    idx = v
    idx += (B.cbase[seg] + colw * B.colh[seg]).astype(np.int32)[None, :]
    gh, gw = B.grid
    fd = B.grid_density
    ox, oy = B.floor_origin
    half = height // 2
    Dx32, Dy32 = Dx.astype(np.float32), Dy.astype(np.float32)
    # floor (lower half) and ceiling (upper half): depth from the row alone
    with np.errstate(divide="ignore"):
        depths = ((ch / -b[half:]), (B.height - ch) / b[:half])
    for rows_, depth, off, mask in (
        (slice(half, None), depths[0], B.off_floor, z[half:] < 0.0),
        (slice(0, half), depths[1], B.off_ceil, z[:half] > B.height),
    ):
        with np.errstate(invalid="ignore"):  # the horizon row of an odd height: masked
            dd = (depth * fd).astype(np.float32)[:, None]
            gx = (dd * Dx32[None, :] + np.float32((x - ox) * fd)).astype(np.int32)
            gy = (dd * Dy32[None, :] + np.float32((y - oy) * fd)).astype(np.int32)
        np.clip(gx, 0, gw - 1, out=gx)
        np.clip(gy, 0, gh - 1, out=gy)
        gy *= np.int32(gw)
        gy += gx
        gy += np.int32(off)
        np.copyto(idx[rows_], gy, where=mask)
    # ---- furniture layers, far to near ------------------------------------------------
    if len(others):
        t, s, hit, front = _cast(B, others, x, y, Dx, Dy)
        kind = B.kind[others]
        ok = hit & (t < tmin[:, None]) & (front | (kind == 1)[None, :])
        tf = np.where(ok, t, np.inf)
        k = min(N_LAYERS, tf.shape[1])
        # the k nearest, near to far; at equal depth the face listed first comes first
        # (and is drawn last, on top)
        near = np.argsort(tf, axis=1, kind="stable")[:, :k][:, ::-1]  # far first
        tn = np.take_along_axis(tf, near, 1)
        for j in range(k):
            tj = tn[:, j]
            valid = np.isfinite(tj)
            if not valid.any():
                continue
            cidx = np.flatnonzero(valid)
            lj = near[cidx, j]
            segj = others[lj]
            tj = tj[cidx]
            sj = s[cidx, lj]
            fr = front[cidx, lj]
            zb, zt = B.zb[segj], B.zt[segj]
            r_top = np.floor(height / 2 - (zt - ch) / tj * f - 0.5).astype(np.int64)
            r_bot = np.ceil(height / 2 - (zb - ch) / tj * f - 0.5).astype(np.int64)
            r0 = max(int(r_top.min()), 0)
            r1 = min(int(r_bot.max()) + 1, height)
            if r1 <= r0:
                continue
            zz = np.float32(ch) + b32[r0:r1, None] * tj.astype(np.float32)[None, :]  # (rows, n)
            zb32, zt32 = zb.astype(np.float32), zt.astype(np.float32)
            m = (zz >= zb32[None, :]) & (zz <= zt32[None, :])
            cc = np.clip(
                (B.cu0[segj] + sj * B.length[segj] * d).astype(np.int64), B.cmin[segj], B.cmax[segj]
            ).astype(np.int32)
            vv = ((zz - zb32[None, :]) * np.float32(d)).astype(np.int32)
            np.clip(vv, 0, B.vmax[segj].astype(np.int32)[None, :], out=vv)
            vv += (B.cbase[segj] + cc * B.colh[segj]).astype(np.int32)[None, :]
            li = np.where(fr[None, :], vv, (B.off_top + segj).astype(np.int32)[None, :])
            m &= B.opaque[li]
            sub = idx[r0:r1][:, cidx]
            idx[r0:r1, cidx] = np.where(m, li, sub)
    return idx


class Camera:
    """Exposure, optics and sensor of the robot's camera; one per sequence (stateful).

    ``develop(radiance, turn_rate)`` returns the 8-bit RGB image (h, w, 3) uint8;
    ``kernels=False``: its NumPy reference, whatever is installed.
    """

    def __init__(self, rng, width, height, condition, *, kernels=True):
        self.rng = rng
        self.kernels = kernels
        self.exposure = None
        yy, xx = np.mgrid[0:height, 0:width]
        r2 = ((xx + 0.5 - width / 2) ** 2 + (yy + 0.5 - height / 2) ** 2) / (
            (width / 2) ** 2 + (height / 2) ** 2
        )
        self.vignette = (1.0 - 0.45 * r2).astype(np.float32)[..., None]
        self.f = (width / 2) / np.tan(FOV / 2)
        self.condition = condition
        # exposure range: the camera cannot brighten a dim night scene fully
        self.e_min, self.e_max = 0.1, 2.5

    def develop(self, rad, turn_rate=0.0):
        h, w = rad.shape[:2]
        return self.develop_index(rad.reshape(-1, 3), np.arange(h * w).reshape(h, w),
                                  turn_rate)

    def develop_index(self, bank, idx, turn_rate=0.0, *, out=None):
        """:meth:`develop` of the radiance image ``bank[idx]`` (the bank (n, 3) float32
        and the index (h, w) of :func:`bank_index`), without building it; ``out``: an
        (h, w, 3) uint8 array to write the image into (and return)."""
        sub = np.take(bank, idx[::4, ::4], axis=0)
        lum = sub[..., 0] * 0.3 + sub[..., 1] * 0.59 + sub[..., 2] * 0.11
        mean = float(np.mean(np.minimum(lum, 3.0))) + 1e-4
        target = float(np.clip(KEY / mean, self.e_min, self.e_max))
        if self.exposure is None:
            self.exposure = target
        else:  # the auto-exposure follows with a lag
            self.exposure *= (target / self.exposure) ** 0.3
        blur = int(abs(turn_rate) * EXPOSURE_TIME * self.f)
        k = min(blur, 15) if blur >= 2 else 0
        gain = np.float32(self.exposure / 0.5)
        h, w = idx.shape
        # sensor noise: standard normals by look-up of 16 random bits, in luminance at
        # every pixel and in colour at half resolution (as after demosaicing)
        n_chroma = 3 * (h // 2) * (w // 2) if h % 2 == 0 and w % 2 == 0 else 0
        bits = np.frombuffer(self.rng.bytes(2 * (h * w + n_chroma)), np.uint16)
        luma = bits[: h * w].reshape(h, w)
        chroma = bits[h * w :].reshape(h // 2 if n_chroma else 0, w // 2, 3)
        K = compiled() if self.kernels else None
        if K is None:
            gain_map = np.float32(self.exposure) * self.vignette[..., 0]  # (h, w)
            img = _develop_numpy(np.take(bank, idx, axis=0), gain_map, k, gain, luma, chroma)
            if out is None:
                return img
            out[...] = img
            return out
        if out is None:
            out = np.empty((h, w, 3), np.uint8)
        K.develop(np.ascontiguousarray(bank, np.float32), idx, np.float32(self.exposure),
                  self.vignette[..., 0], k, gain, luma, chroma, _NORMAL, _GAMMA, out)
        return out


def _develop_numpy(rad, gain_map, k, gain, luma, chroma):
    """The pixel work of :meth:`Camera.develop` in NumPy (the kernels' reference)."""
    img = rad * gain_map[..., None]
    if k:  # horizontal motion blur: a box over k columns
        cs = np.cumsum(np.pad(img, ((0, 0), (k, 0), (0, 0)), mode="edge"), axis=1)
        img = (cs[:, k:] - cs[:, :-k]) / np.float32(k)
    # shot noise (variance ~ signal) and read noise, times the gain
    y = np.clip(img[..., 1], 0.0, 1.0)
    sigma = np.sqrt(np.float32(0.00004) + np.float32(0.0006) * y) * gain
    img += (_NORMAL[luma] * sigma)[..., None]
    if chroma.size:
        h, w = sigma.shape
        c = _NORMAL[chroma] * (np.float32(0.4) * sigma[::2, ::2])[..., None]
        img.reshape(h // 2, 2, w // 2, 2, 3)[...] += c[:, None, :, None, :]
    # gamma 2.2 by look-up table on 12-bit linear values
    q = np.clip(img, 0.0, 1.0)
    q *= np.float32(4095.0)
    return np.take(_GAMMA, q.astype(np.int16))


_GAMMA = (np.linspace(0.0, 1.0, 4096) ** (1.0 / 2.2) * 255.0 + 0.5).astype(np.uint8)
_NORMAL = ndtri((np.arange(65536) + 0.5) / 65536).astype(np.float32)
"""Standard normal quantiles of 16-bit random numbers (tails cut at 4.3 sigma)."""


def encode_jpeg(img, size, quality=82, *, buffer=None):
    """JPEG bytes of ``img`` (h, w, 3) uint8, resized to ``size`` (width, height);
    ``buffer``: a (2h, 2w, 4) uint8 scratch array for the enlargement by 2."""
    h, w = img.shape[:2]
    K = compiled()
    if K is not None and tuple(size) == (2 * w, 2 * h):  # Pillow's bytes, 2x faster
        big = np.empty((2 * h, 2 * w, 4), np.uint8) if buffer is None else buffer
        if big.shape != (2 * h, 2 * w, 4) or big.dtype != np.uint8 or not (
                big.flags.c_contiguous):
            raise ValueError(f"buffer must be a C-contiguous (2h, 2w, 4) = {(2 * h, 2 * w, 4)} "
                             f"uint8 array; got {big.shape} {big.dtype}.")
        K.upsample2(np.ascontiguousarray(img), big)   # RGB and a 0 in each 4 bytes
        # Pillow keeps RGB as 4 bytes a pixel: an RGBX buffer is its image as it is (no
        # copy; the JPEG encoder reads R, G, B and skips X: the same bytes)
        im = Image.frombuffer("RGBX", tuple(size), big, "raw", "RGBX", 0, 1)
    else:
        im = Image.fromarray(img, "RGB")
    if im.size != tuple(size):
        im = im.resize(tuple(size), Image.BILINEAR)
    buf = io.BytesIO()
    im.save(buf, "JPEG", quality=quality)
    return buf.getvalue()
