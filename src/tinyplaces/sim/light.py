"""Illumination: cloudy, sunny and night light baked into the surfaces of a scene.

Light is computed once per sequence (the furniture and people of a run are part of the
scene) at every texel of every surface, floor and ceiling, at a quarter (walls) or half
(floor, ceiling) of the texture resolution and interpolated bilinearly, then multiplied by
the albedo. The model, per room (walls separate the rooms; light does not pass doors):

* daylight (cloudy, sunny): ambient ``A`` plus each window of the room as an area source,
  ``E += L_sky * area * cos(theta_p) * cos(theta_w) / (pi * (d**2 + 0.25))``;
* direct sun (sunny): ``E += L_sun * max(0, n . s)`` where the ray from the texel towards
  the sun leaves the room through a window pane (not a mullion) and meets no furniture
  on the way: bright patches with hard shadow edges;
* lamps (night everywhere; by day in rooms without windows such as the corridor): point
  sources on the ceiling, ``E += I * cos(theta_p) * cos(theta_l) / (d**2 + 0.2)``;
* windows show the sky by day (over-exposed in the sun) and are dark at night; screens
  and lit lamps emit.

All quantities are linear radiance in arbitrary units; the camera
(:mod:`tinyplaces.sim.render`) exposes and tone-maps them.
"""

import numpy as np
from scipy import ndimage

from tinyplaces.exceptions import InputError
from tinyplaces.sim import textures as tx

CONDITIONS = ("cloudy", "night", "sunny")

# per condition: sky radiance in windows, ambient by day, sun, lamp intensity, lamps on
# in rooms with windows, ambient at night
LIGHT = {
    "cloudy": {
        "sky": 1.6,
        "ambient": 0.22,
        "sun": 0.0,
        "lamp": 0.55,
        "lamps_everywhere": False,
        "window_glow": 1.0,
    },
    "sunny": {
        "sky": 6.0,
        "ambient": 0.4,
        "sun": 5.0,
        "lamp": 0.55,
        "lamps_everywhere": False,
        "window_glow": 1.0,
    },
    "night": {
        "sky": 0.0,
        "ambient": 0.05,
        "sun": 0.0,
        "lamp": 0.75,
        "lamps_everywhere": True,
        "window_glow": 0.0,
    },
}
LAMP_RADIANCE = 6.0
SCREEN_RADIANCE = 0.9


def check_condition(condition):
    if condition not in CONDITIONS:
        raise InputError(
            f"Unknown illumination condition {condition!r}; expected one of {list(CONDITIONS)}."
        )


class RoomLights:
    """Light sources of one room: windows (centre, inward normal, area, pane segment) and
    lamps; ``sun_occluders`` the box faces that cast shadows."""

    def __init__(self, room, height, occluders):
        self.windows = []  # (cx, cy, cz, nx, ny, area, ax, ay, bx, by)
        r = room
        for side, a, b in r.windows:
            if side == "N":
                seg, n = ((a, r.y1), (b, r.y1)), (0.0, -1.0)
            elif side == "S":
                seg, n = ((a, r.y0), (b, r.y0)), (0.0, 1.0)
            elif side == "E":
                seg, n = ((r.x1, a), (r.x1, b)), (-1.0, 0.0)
            else:
                seg, n = ((r.x0, a), (r.x0, b)), (1.0, 0.0)
            (ax, ay), (bx, by) = seg
            L = np.hypot(bx - ax, by - ay)
            self.windows.append(
                ((ax + bx) / 2, (ay + by) / 2, 1.55, n[0], n[1], L * 1.3, ax, ay, bx, by)
            )
        self.lamps = [(x, y, height - 0.03) for x, y in r.lamps]
        self.has_windows = bool(self.windows)
        # corridors and windowless rooms keep their lamps on by day
        self.lamps_by_day = room.code == "CR" or not self.windows
        self.occ = np.array(occluders, np.float64).reshape(-1, 6)  # x0 y0 x1 y1 zb zt
        # the same as arrays, for the kernels
        self.window_array = np.array([w[:6] for w in self.windows], np.float64).reshape(-1, 6)
        self.pane_array = np.array([w[6:] for w in self.windows], np.float64).reshape(-1, 4)
        self.lamp_array = np.array(self.lamps, np.float64).reshape(-1, 3)


def irradiance(P, N, lights, cond, sun_dir, *, kernels=True):
    """Irradiance (n,) at points ``P`` (n, 3) with unit normals ``N`` (n, 3).

    ``kernels=False``: the NumPy reference, whatever is installed (the compiled kernels
    of :mod:`tinyplaces.sim._kernels` give the same numbers).
    """
    from tinyplaces.sim.render import compiled

    K = compiled() if kernels else None
    p = LIGHT[cond]
    E = np.full(len(P), p["ambient"] if cond != "night" else p["ambient"], np.float64)
    lamps_on = p["lamps_everywhere"] or lights.lamps_by_day
    if K is not None:
        day = cond != "night"
        K.window_and_lamp_light(
            np.ascontiguousarray(P, np.float64), np.ascontiguousarray(N, np.float64),
            lights.window_array if day else lights.window_array[:0], p["sky"] * 1.0,
            0.12 if day and not lights.has_windows else 0.0,
            lights.lamp_array if lamps_on else lights.lamp_array[:0], p["lamp"] * 1.0, E)
    else:
        _window_and_lamp_light(P, N, lights, cond, E, lamps_on)
    if p["sun"] > 0 and lights.has_windows:
        ndots = N @ sun_dir
        cand = ndots > 0
        if cand.any():
            lit = _sunlit(P[cand], lights, sun_dir, K)
            E[np.flatnonzero(cand)[lit]] += p["sun"] * ndots[cand][lit]
    return E


def _window_and_lamp_light(P, N, lights, cond, E, lamps_on):
    p = LIGHT[cond]
    if cond != "night":
        for cx, cy, cz, nx, ny, area, *_ in lights.windows:
            dx, dy, dz = cx - P[:, 0], cy - P[:, 1], cz - P[:, 2]
            d2 = dx * dx + dy * dy + dz * dz
            d = np.sqrt(d2) + 1e-9
            cos_p = np.clip((N[:, 0] * dx + N[:, 1] * dy + N[:, 2] * dz) / d, 0, None)
            cos_w = np.clip(-(nx * dx + ny * dy) / d, 0, None)
            E += p["sky"] * area * cos_p * cos_w / (np.pi * (d2 + 0.25))
        if not lights.has_windows:
            E += 0.12
    if lamps_on:
        for lx, ly, lz in lights.lamps:
            dx, dy, dz = lx - P[:, 0], ly - P[:, 1], lz - P[:, 2]
            d2 = dx * dx + dy * dy + dz * dz
            d = np.sqrt(d2) + 1e-9
            cos_p = np.clip((N[:, 0] * dx + N[:, 1] * dy + N[:, 2] * dz) / d, 0, None)
            cos_l = np.clip(-dz / d, 0, None)
            E += p["lamp"] * cos_p * (0.3 + 0.7 * cos_l) / (d2 + 0.2)


def _sunlit(P, lights, s, K=None):
    """Whether the ray from each point towards the sun leaves through a window pane."""
    sh = s[:2] / (np.hypot(s[0], s[1]) + 1e-12)
    k = s[2] / (np.hypot(s[0], s[1]) + 1e-12)  # rise per metre travelled
    if K is not None:
        lit = np.empty(len(P), bool)
        K.sunlit(np.ascontiguousarray(P, np.float64), lights.pane_array, lights.occ,
                 float(sh[0]), float(sh[1]), float(k), lit)
        return lit
    tau_win = np.full(len(P), np.inf)
    for *_, ax, ay, bx, by in lights.windows:
        ex, ey = bx - ax, by - ay
        den = sh[0] * ey - sh[1] * ex
        if abs(den) < 1e-9:
            continue
        qx, qy = ax - P[:, 0], ay - P[:, 1]
        tau = (qx * ey - qy * ex) / den
        sig = (qx * sh[1] - qy * sh[0]) / den
        z = P[:, 2] + tau * k
        L = np.hypot(ex, ey)
        u = sig * L
        pane = (np.mod(u, 0.8) > 0.07) & (np.abs(z - 1.85) > 0.04)  # mullions, transom
        ok = (tau > 0) & (sig >= 0) & (sig <= 1) & (z > 0.96) & (z < 2.14) & pane
        tau_win = np.where(ok & (tau < tau_win), tau, tau_win)
    lit = np.isfinite(tau_win)
    if lit.any() and len(lights.occ):
        idx = np.flatnonzero(lit)
        Q = P[idx]
        o = lights.occ
        ex, ey = o[:, 2] - o[:, 0], o[:, 3] - o[:, 1]
        den = sh[0] * ey - sh[1] * ex  # (F,)
        good = np.abs(den) > 1e-9
        o, ex, ey, den = o[good], ex[good], ey[good], den[good]
        for start in range(0, len(idx), 8192):
            q = Q[start : start + 8192]
            qx = o[None, :, 0] - q[:, 0:1]
            qy = o[None, :, 1] - q[:, 1:2]
            tau = (qx * ey - qy * ex) / den
            sig = (qx * sh[1] - qy * sh[0]) / den
            z = q[:, 2:3] + tau * k
            hit = (
                (tau > 1e-3)
                & (sig >= 0)
                & (sig <= 1)
                & (z >= o[None, :, 4])
                & (z <= o[None, :, 5])
                & (tau < tau_win[idx[start : start + 8192], None])
            )
            lit[idx[start : start + 8192]] &= ~hit.any(axis=1)
    return lit


def sun_direction(style):
    az, el = style["sun_azimuth"], style["sun_elevation"]
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def shade(albedo, kind, E, cond, room_glow=0.0):
    """Radiance (h, w, 3) float32 of texels from albedo, kind and irradiance (h, w)."""
    p = LIGHT[cond]
    rad = albedo * E[..., None].astype(np.float32)
    if (kind == tx.WINDOW).any():
        m = kind == tx.WINDOW
        sky = albedo[m] * p["sky"] * p["window_glow"]
        if cond == "night":  # dark glass: a faint reflection of the lit room
            sky = 0.01 + 0.12 * room_glow * albedo[m]
        rad[m] = sky
    if (kind == tx.EMISSIVE).any():
        m = kind == tx.EMISSIVE
        rad[m] = albedo[m] * SCREEN_RADIANCE
    if (kind == tx.TRANSPARENT).any():
        rad[kind == tx.TRANSPARENT] = -1.0
    return rad


def upsample(E, shape):
    """Bilinear upsampling of a coarse light map to ``shape``."""
    if E.shape == tuple(shape):
        return E
    zoom = (shape[0] / E.shape[0], shape[1] / E.shape[1])
    out = ndimage.zoom(E, zoom, order=1, mode="nearest", grid_mode=True)
    out = out[: shape[0], : shape[1]]
    if out.shape != tuple(shape):
        out = np.pad(out, ((0, shape[0] - out.shape[0]), (0, shape[1] - out.shape[1])), mode="edge")
    return out
