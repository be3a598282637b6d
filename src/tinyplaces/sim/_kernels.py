"""Compiled (numba) kernels of the ray caster and the camera model.

Each kernel does, pixel by pixel, the arithmetic of its NumPy reference in
:mod:`tinyplaces.sim.render` (``_render_numpy``, ``_develop_numpy``), in the same
precision and the same order, so both give the same bytes (tested); the kernels only
skip the (h, w)-sized temporaries and the work the masks of the vectorised code throw
away. Imported lazily by :mod:`tinyplaces.sim.render` (importing numba takes a second or
two); compiled code is cached on disk (``cache=True``).
"""

import sys

import numpy as np
from numba import njit

_OPTS = {"cache": True, "nogil": True, "error_model": "numpy"}


@njit(**_OPTS)
def _in_front(P0, E, faces, x, y, c, sn):
    """The faces (of ``faces``, in their order) not entirely behind the camera at
    ``(x, y)`` looking along ``(c, sn)``: kept when either end is less than 5 cm behind
    the camera."""
    keep = np.empty(len(faces), np.bool_)
    for i in range(len(faces)):
        j = faces[i]
        keep[i] = ((P0[j, 0] - x) * c + (P0[j, 1] - y) * sn > -0.05
                   or (P0[j, 0] + E[j, 0] - x) * c + (P0[j, 1] + E[j, 1] - y) * sn > -0.05)
    return faces[keep].astype(np.int64)


@njit(**_OPTS)
def raycast(P0, E, kind, zb, zt, cu0, cmin, cmax, vmax, length, opaque, walls, others,
            cbase, colh, x, y, c, sn, width, height, f, ch, d, H, Hz, grid_h, grid_w, fd, gox, goy,
            off_floor, off_ceil, off_top, n_layers, idx):
    """Fill ``idx`` (height, width) int32 with the bank index each pixel shows."""
    half = height // 2
    b = np.empty(height, np.float64)
    b32 = np.empty(height, np.float32)
    for r in range(height):
        b[r] = (height / 2 - (r + 0.5)) / f
        b32[r] = np.float32(b[r])
    ch32 = np.float32(ch)
    d32 = np.float32(d)
    fx32 = np.float32((x - gox) * fd)
    fy32 = np.float32((y - goy) * fd)
    # faces not entirely behind the camera
    wsel = _in_front(P0, E, walls, x, y, c, sn)
    nw = len(wsel)
    if nw == 0:  # every wall behind: columns see none (the reference fails on this)
        wsel = walls.copy()
        nw = len(walls)
    osel = _in_front(P0, E, others, x, y, c, sn)
    no = len(osel)
    k = min(n_layers, no)
    lt = np.empty(n_layers, np.float64)
    ls = np.empty(n_layers, np.float64)
    lf = np.empty(n_layers, np.bool_)
    lj = np.empty(n_layers, np.int64)
    for i in range(width):
        a = (i + 0.5 - width / 2) / f
        Dx = c + a * sn
        Dy = sn - a * c
        # background: the nearest full-height wall seen from the front
        tbest = np.inf
        sbest = 0.0
        jbest = -1
        s_first = 0.0
        for q in range(nw):
            j = wsel[q]
            Ex, Ey = E[j, 0], E[j, 1]
            qx, qy = P0[j, 0] - x, P0[j, 1] - y
            den = Dx * Ey - Dy * Ex
            inv = 1.0 / den
            t = (qx * Ey - qy * Ex) * inv
            s = (qx * Dy - qy * Dx) * inv
            if q == 0:
                s_first = s
            if t > 0.02 and s >= 0.0 and s <= 1.0 and np.isfinite(t) and den > 0:
                if t < tbest:
                    tbest, sbest, jbest = t, s, j
        if jbest < 0:  # nothing hit: argmin of all-inf is the first face
            tmin = 50.0
            jbest = wsel[0]
            sbest = s_first
        else:
            tmin = tbest
        seg = jbest
        colw = np.int64(cu0[seg] + sbest * length[seg] * d)
        colw = min(max(colw, cmin[seg]), cmax[seg])
        t32 = np.float32(tmin)
        vm = np.int32(vmax[seg])
        col0 = np.int32(cbase[seg] + colw * colh[seg])
        dxf = np.float32(Dx)
        dyf = np.float32(Dy)
        for r in range(height):
            z = ch32 + b32[r] * t32
            if r >= half and z < 0.0:
                dd = np.float32((ch / -b[r]) * fd)
                gx = min(max(np.int32(dd * dxf + fx32), 0), grid_w - 1)
                gy = min(max(np.int32(dd * dyf + fy32), 0), grid_h - 1)
                idx[r, i] = gy * grid_w + gx + off_floor
            elif r < half and z > Hz:
                dd = np.float32((H - ch) / b[r] * fd)
                gx = min(max(np.int32(dd * dxf + fx32), 0), grid_w - 1)
                gy = min(max(np.int32(dd * dyf + fy32), 0), grid_h - 1)
                idx[r, i] = gy * grid_w + gx + off_ceil
            else:
                v = min(max(np.int32(z * d32), 0), vm)
                idx[r, i] = v + col0
        if k == 0:
            continue
        # furniture: the k nearest faces in front of the wall, drawn far to near
        nl = 0
        for q in range(no):
            j = osel[q]
            Ex, Ey = E[j, 0], E[j, 1]
            qx, qy = P0[j, 0] - x, P0[j, 1] - y
            den = Dx * Ey - Dy * Ex
            inv = 1.0 / den
            t = (qx * Ey - qy * Ex) * inv
            s = (qx * Dy - qy * Dx) * inv
            fr = den > 0
            if not (t > 0.02 and s >= 0.0 and s <= 1.0 and np.isfinite(t) and t < tmin
                    and (fr or kind[j] == 1)):
                continue
            if nl < k:
                p = nl
                nl += 1
            elif t < lt[nl - 1]:
                p = nl - 1
            else:
                continue
            while p > 0 and lt[p - 1] > t:  # keep the list sorted near to far
                lt[p], ls[p], lf[p], lj[p] = lt[p - 1], ls[p - 1], lf[p - 1], lj[p - 1]
                p -= 1
            lt[p], ls[p], lf[p], lj[p] = t, s, fr, j
        for p in range(nl - 1, -1, -1):
            tj, sj, fr, j = lt[p], ls[p], lf[p], lj[p]
            r_top = np.floor(height / 2 - (zt[j] - ch) / tj * f - 0.5)
            r_bot = np.ceil(height / 2 - (zb[j] - ch) / tj * f - 0.5)
            r0 = max(int(r_top) - 2, 0)
            r1 = min(int(r_bot) + 3, height)
            t32 = np.float32(tj)
            zb32, zt32 = np.float32(zb[j]), np.float32(zt[j])
            cc = min(max(np.int64(cu0[j] + sj * length[j] * d), cmin[j]), cmax[j])
            cc = np.int32(cbase[j] + cc * colh[j])
            vm = np.int32(vmax[j])
            for r in range(r0, r1):
                zz = ch32 + b32[r] * t32
                if zz >= zb32 and zz <= zt32:
                    if fr:
                        vv = min(max(np.int32((zz - zb32) * d32), 0), vm)
                        li = vv + cc
                    else:
                        li = off_top + j
                    if opaque[li]:
                        idx[r, i] = li


@njit(**_OPTS)
def develop(bank, idx, exposure, vignette, k, gain, luma_u, chroma_u, normal, gamma, out):
    """The camera's pixel work (see ``render._develop_numpy``) on the radiance image
    ``bank[idx]`` (bank (n, 3) float32, idx (h, w) int): ``exposure`` x ``vignette``
    (h, w) float32, horizontal box blur over ``k`` columns (k < 2: none),
    luma noise and colour noise, standard normals ``normal[luma_u]`` (h, w) and
    ``normal[chroma_u]`` (h/2, w/2, 3) (``chroma_u`` empty: none), gamma look-up ``gamma``
    on 12-bit values; fills ``out`` (h, w, 3) uint8."""
    h, w = idx.shape[0], idx.shape[1]
    img = np.empty((w, 3), np.float32)
    cs = np.empty((w + 15, 3), np.float32)
    sig = np.empty(w, np.float32)
    crow = np.zeros(((w + 1) // 2, 3), np.float32)   # a row pair's colour noise
    kk = np.float32(k)
    c0 = np.float32(0.00004)
    c1 = np.float32(0.0006)
    c4 = np.float32(0.4)
    one = np.float32(1.0)
    zero = np.float32(0.0)
    q12 = np.float32(4095.0)
    chroma = chroma_u.shape[0] > 0
    for r in range(h):
        for j in range(w):
            g = exposure * vignette[r, j]
            t = np.intp(idx[r, j])
            for ch in range(3):
                img[j, ch] = bank[t, ch] * g
        if k >= 2:  # cumulative sums over the row padded with k copies of its first pixel
            for ch in range(3):
                acc = np.float32(0.0)
                for m in range(k):
                    acc += img[0, ch]
                    cs[m, ch] = acc
                for j in range(w):
                    acc += img[j, ch]
                    cs[k + j, ch] = acc
            for j in range(w):
                for ch in range(3):
                    img[j, ch] = (cs[k + j, ch] - cs[j, ch]) / kk
        for j in range(w):
            yv = min(max(img[j, 1], zero), one)
            sig[j] = np.sqrt(c0 + c1 * yv) * gain
        # the colour noise follows the sigma of the even rows and columns; it is the same
        # for the 2 x 2 pixels of a colour sample, so made once for a row pair
        if chroma and r % 2 == 0:
            for jj in range((w + 1) // 2):
                s = c4 * sig[2 * jj]
                for ch in range(3):
                    crow[jj, ch] = normal[chroma_u[r // 2, jj, ch]] * s
        for j in range(w):
            ln = normal[luma_u[r, j]] * sig[j]
            for ch in range(3):
                v = img[j, ch] + ln
                if chroma:
                    v += crow[j // 2, ch]
                v = min(max(v, zero), one) * q12
                out[r, j, ch] = gamma[np.uint16(v)]   # 0..4095: no index wraps


# A pixel of the enlargement as one uint64 of four 16-bit lanes (R, G, B, 0), so that
# one integer operation blends all three channels: a lane's 3 a + b + 2 is at most 1022,
# so no lane carries into the next, and after the shift by 2 the bits that came down
# from the lane above are masked off. The lanes' order in memory is the machine's.
_LANE_SHIFT = (0, 16, 32) if sys.byteorder == "little" else (48, 32, 16)
_TWOS = np.uint64(0x0002000200020002)
_LOW_BYTES = np.uint64(0x00FF00FF00FF00FF)


@njit(**_OPTS)
def _blend(near, far, out):
    """``out = (3 near + far + 2) >> 2`` element by element: a loop of one output,
    which the compiler turns into vector instructions (two outputs a loop it does not)."""
    for p in range(out.shape[0]):
        out[p] = (near[p] * 3 + far[p] + 2) >> 2


@njit(**_OPTS)
def _widen(row, pad, q):
    """The row (w, 3) uint8 enlarged 2x along its width into ``q`` (2w,) uint64 (a
    pixel's channels in 16-bit lanes); ``pad`` (w + 2,) uint64 scratch, the row with its
    edge pixels repeated."""
    w = row.shape[0]
    s0, s1, s2 = np.uint64(_LANE_SHIFT[0]), np.uint64(_LANE_SHIFT[1]), np.uint64(_LANE_SHIFT[2])
    for j in range(w):
        pad[j + 1] = ((np.uint64(row[j, 0]) << s0) | (np.uint64(row[j, 1]) << s1)
                      | (np.uint64(row[j, 2]) << s2))
    pad[0] = pad[1]
    pad[w + 1] = pad[w]
    two = np.uint64(2)
    for j in range(w):
        a = pad[j + 1] * np.uint64(3) + _TWOS
        q[2 * j] = ((a + pad[j]) >> two) & _LOW_BYTES
        q[2 * j + 1] = ((a + pad[j + 2]) >> two) & _LOW_BYTES


def upsample2(img, out):
    """Bilinear 2x enlargement of ``img`` (h, w, 3) uint8 into ``out`` (2h, 2w, 3) or an
    RGBX buffer (2h, 2w, 4), whose fourth byte is set to 0: the bytes of Pillow's
    ``resize(BILINEAR)``. Rows first, then columns, each output pixel
    (3 * nearest + next nearest + 2) // 4 of its two nearest source pixels, edges
    repeated. The widened rows are kept as 16-bit lanes, four a pixel, so that the
    columns' pass is one vectorised blend of whole rows. ``out`` may have any strides
    (one not C-contiguous is written through a contiguous copy)."""
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"upsample2 enlarges (h, w, 3) uint8 images; got {img.shape} "
                         f"{img.dtype}.")
    h, w = img.shape[:2]
    if out.ndim != 3 or out.shape[:2] != (2 * h, 2 * w) or out.shape[2] not in (3, 4) \
            or out.dtype != np.uint8 or not out.flags.writeable:
        raise ValueError(f"upsample2 writes 3 or 4 bytes a pixel into a writeable (2h, 2w) "
                         f"= {(2 * h, 2 * w)} uint8 array; got {out.shape} {out.dtype}"
                         f"{'' if out.flags.writeable else ', read-only'}.")
    if h == 0 or w == 0:           # nothing to write (the kernel reads a first row)
        return
    if np.may_share_memory(img, out):   # rows are written before later ones are read
        img = img.copy()
    if out.flags.c_contiguous:
        _upsample2(img, out)
    else:
        whole = np.empty(out.shape, np.uint8)
        _upsample2(img, whole)
        out[...] = whole


@njit(**_OPTS)
def _upsample2(img, out):
    """:func:`upsample2` into a C-contiguous ``out``."""
    h, w = img.shape[0], img.shape[1]
    lanes = out.shape[2]
    n = 8 * w                                  # 16-bit lanes of an enlarged row
    ring = np.zeros((3, 2 * w), np.uint64)     # the widened rows r - 1, r, r + 1
    lane = ring.view(np.int16)                 # (3, n)
    pad = np.zeros(w + 2, np.uint64)
    if lanes == 4:
        flat = out.reshape(2 * h, n)
    else:
        flat = np.empty((2, n), np.uint8)      # a row of RGBX, then its RGB copied out
    _widen(img[0], pad, ring[0])
    for r in range(h):
        cur = lane[r % 3]
        if r + 1 < h:
            _widen(img[r + 1], pad, ring[(r + 1) % 3])
        up = lane[(r - 1) % 3] if r > 0 else cur
        dn = lane[(r + 1) % 3] if r + 1 < h else cur
        k = 2 * r if lanes == 4 else 0
        _blend(cur, up, flat[k])
        _blend(cur, dn, flat[k + 1])
        if lanes == 3:
            for half in range(2):
                for j in range(2 * w):
                    for ch in range(3):
                        out[2 * r + half, j, ch] = flat[half, 4 * j + ch]


@njit(**_OPTS)
def window_and_lamp_light(P, N, windows, sky, between, lamps, lamp, E):
    """Add to ``E`` (n,) the light of ``windows`` (k, 6: centre x, y, z, inward normal x,
    y, area) at sky radiance ``sky``, then ``between``, then the light of ``lamps`` (m, 3)
    at intensity ``lamp``, at the points ``P`` (n, 3) of normals ``N`` (see
    ``light.irradiance``, the reference)."""
    for i in range(P.shape[0]):
        e = E[i]
        px, py, pz = P[i, 0], P[i, 1], P[i, 2]
        n0, n1, n2 = N[i, 0], N[i, 1], N[i, 2]
        for q in range(windows.shape[0]):
            dx, dy, dz = windows[q, 0] - px, windows[q, 1] - py, windows[q, 2] - pz
            d2 = dx * dx + dy * dy + dz * dz
            d = np.sqrt(d2) + 1e-9
            cos_p = max((n0 * dx + n1 * dy + n2 * dz) / d, 0.0)
            cos_w = max(-(windows[q, 3] * dx + windows[q, 4] * dy) / d, 0.0)
            e += sky * windows[q, 5] * cos_p * cos_w / (np.pi * (d2 + 0.25))
        e += between
        for q in range(lamps.shape[0]):
            dx, dy, dz = lamps[q, 0] - px, lamps[q, 1] - py, lamps[q, 2] - pz
            d2 = dx * dx + dy * dy + dz * dz
            d = np.sqrt(d2) + 1e-9
            cos_p = max((n0 * dx + n1 * dy + n2 * dz) / d, 0.0)
            cos_l = max(-dz / d, 0.0)
            e += lamp * cos_p * (0.3 + 0.7 * cos_l) / (d2 + 0.2)
        E[i] = e


@njit(**_OPTS)
def sunlit(P, panes, occ, sh0, sh1, k, lit):
    """Whether the ray from each point of ``P`` (n, 3) towards the sun (horizontal unit
    direction (sh0, sh1), rise ``k`` per metre) leaves through a window pane (``panes``
    (p, 4): ax, ay, bx, by) before any occluding face (``occ`` (f, 6): x0, y0, x1, y1,
    zb, zt); fills ``lit`` (n,) bool. See ``light._sunlit``, the reference."""
    for i in range(P.shape[0]):
        px, py, pz = P[i, 0], P[i, 1], P[i, 2]
        tau_win = np.inf
        for q in range(panes.shape[0]):
            ax, ay = panes[q, 0], panes[q, 1]
            ex, ey = panes[q, 2] - ax, panes[q, 3] - ay
            den = sh0 * ey - sh1 * ex
            if abs(den) < 1e-9:
                continue
            qx, qy = ax - px, ay - py
            tau = (qx * ey - qy * ex) / den
            sig = (qx * sh1 - qy * sh0) / den
            z = pz + tau * k
            u = sig * np.hypot(ex, ey)
            pane = np.mod(u, 0.8) > 0.07 and abs(z - 1.85) > 0.04
            if (tau > 0 and sig >= 0 and sig <= 1 and z > 0.96 and z < 2.14 and pane
                    and tau < tau_win):
                tau_win = tau
        ok = np.isfinite(tau_win)
        if ok:
            for q in range(occ.shape[0]):
                ex, ey = occ[q, 2] - occ[q, 0], occ[q, 3] - occ[q, 1]
                den = sh0 * ey - sh1 * ex
                if not abs(den) > 1e-9:
                    continue
                qx, qy = occ[q, 0] - px, occ[q, 1] - py
                tau = (qx * ey - qy * ex) / den
                sig = (qx * sh1 - qy * sh0) / den
                z = pz + tau * k
                if (tau > 1e-3 and sig >= 0 and sig <= 1 and z >= occ[q, 4] and z <= occ[q, 5]
                        and tau < tau_win):
                    ok = False
                    break
        lit[i] = ok
