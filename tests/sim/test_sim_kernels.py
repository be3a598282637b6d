"""The compiled kernels of the simulator against their oracles: a scalar ray/segment
solve, the NumPy reference of every pixel, Pillow's bilinear resize; the noise table."""

import hashlib
from io import BytesIO

import numpy as np
import pytest
from PIL import Image

from tinyplaces.sim import render as rd
from tinyplaces.sim import simulate
from tinyplaces.sim import world as w

K = rd.compiled()
needs_numba = pytest.mark.skipif(K is None, reason="numba is not installed")


def _walls_only(rng, n, H=2.5):
    """A Baked of ``n`` random full-height walls whose texels are their own numbers."""
    B = rd.Baked()
    B.P0 = rng.uniform(-4, 4, (n, 2))
    B.E = rng.uniform(-3, 3, (n, 2))
    B.length = np.hypot(B.E[:, 0], B.E[:, 1])
    B.kind = np.zeros(n, np.int8)
    B.zb, B.zt = np.zeros(n), np.full(n, H)
    B.cu0, B.cmin, B.cmax = np.zeros(n), np.zeros(n, np.int64), np.zeros(n, np.int64)
    B.vmax, B.colh, B.cbase = np.zeros(n, np.int64), np.ones(n, np.int64), np.arange(n)
    B.density, B.height = 64.0, H
    B.grid, B.grid_density, B.floor_origin = (4, 4), 1.0, (-5.0, -5.0)
    B.off_floor, B.off_ceil, B.off_top = n, n + 16, n + 32
    B.bank = np.zeros((n + 32 + n, 3), np.float32)
    B.opaque = np.ones(len(B.bank), bool)
    B.walls, B.others = np.arange(n), np.zeros(0, np.int64)
    return B


def _nearest_wall(B, x, y, D):
    """The scalar oracle: (face, depth) of the nearest wall seen from its front along D,
    by a linear solve per face; None where none is hit or a face is too close to call."""
    best = []
    for j in range(len(B.P0)):
        A = np.array([[D[0], -B.E[j, 0]], [D[1], -B.E[j, 1]]])
        t, s = np.linalg.solve(A, B.P0[j] - [x, y])
        front = np.dot(D, [-B.E[j, 1], B.E[j, 0]]) < 0
        if min(abs(t - 0.02), abs(s), abs(s - 1)) < 1e-9:
            return None
        if t > 0.02 and 0 <= s <= 1 and front:
            best.append((t, j))
    best.sort()
    if len(best) > 1 and best[1][0] - best[0][0] < 1e-9:
        return None
    return (best[0][1], best[0][0]) if best else None


@needs_numba
def test_kernel_finds_the_nearest_wall_of_a_scalar_solve_on_random_rays():
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(60):
        B = _walls_only(rng, int(rng.integers(1, 16)))
        x, y, heading = *rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)
        width, height = int(rng.integers(8, 40)), 24
        idx = rd.bank_index(B, x, y, heading, width, height)
        f = (width / 2) / np.tan(rd.FOV / 2)
        for i in range(width):
            a = (i + 0.5 - width / 2) / f
            D = np.array([np.cos(heading) + a * np.sin(heading),
                          np.sin(heading) - a * np.cos(heading)])
            got = _nearest_wall(B, x, y, D)
            if got is None:
                continue
            j, t = got
            if 0.5 / f * t > rd.CAMERA_HEIGHT - 0.01:  # so far the floor meets the horizon
                continue
            # the horizon rows see the wall at the camera's height
            assert idx[height // 2, i] == j and idx[height // 2 - 1, i] == j
            # above its top edge the ceiling, below its foot the floor
            top = height / 2 - (B.height - rd.CAMERA_HEIGHT) * f / t - 0.5
            if int(np.floor(top)) - 1 >= 0:
                assert idx[int(np.floor(top)) - 1, i] >= B.off_ceil
            foot = height / 2 + rd.CAMERA_HEIGHT * f / t - 0.5
            if int(np.ceil(foot)) + 1 < height:
                assert B.off_floor <= idx[int(np.ceil(foot)) + 1, i] < B.off_ceil
            checked += 1
    assert checked > 300


@pytest.fixture(scope="module")
def baked_labs():
    """Two labs lit as in their runs (furniture, people, doors, sun), and their tours."""
    out = []
    settings = {"random_state": 0, "max_frames": None}
    for lab, seq in (("freiburg", "seq1_sunny1"), ("saarbruecken", "seq1_night2")):
        scene, dyn, poses, *_ = w._journey(lab, seq, settings)
        out.append((rd.bake(scene, scene.surfaces + dyn, seq.split("_")[1][:-1]), poses))
    return out


@needs_numba
@pytest.mark.parametrize("size", [(320, 240), (81, 61), (64, 48)])
def test_kernel_ray_cast_equals_the_numpy_reference(baked_labs, size):
    rng = np.random.default_rng(size[0])
    for B, poses in baked_labs:
        # poses of the tour, then the same places looking anywhere, moved a little
        pick = rng.choice(len(poses), 12, replace=False)
        for k, i in enumerate(pick):
            x, y, heading = poses[i, :3]
            if k % 2:
                x, y = x + rng.normal(0, 0.3), y + rng.normal(0, 0.3)
                heading = rng.uniform(-np.pi, np.pi)
            a = rd.bank_index(B, x, y, heading, *size)
            b = rd.bank_index(B, x, y, heading, *size, kernels=False)
            np.testing.assert_array_equal(a, b)


@needs_numba
@pytest.mark.parametrize("cond", ["cloudy", "night", "sunny"])
def test_kernel_irradiance_equals_the_numpy_reference(cond):
    """Windows, lamps and the sun through the panes past the boxes' shadows, at random
    points and normals of every room of a lab."""
    from tinyplaces.sim import light as lt
    from tinyplaces.sim import plan as pl

    rng = np.random.default_rng(1)
    scene = pl.build_plan("saarbruecken", "A", np.random.default_rng(0))
    occ = [(*s.p0, *s.p1, s.zb, s.zt) for s in scene.surfaces if s.kind == 1]
    sun = lt.sun_direction(scene.style)
    lit_somewhere = False
    for room in scene.rooms.values():
        lights = lt.RoomLights(room, scene.height, occ)
        n = 400
        P = np.column_stack([rng.uniform(room.x0, room.x1, n), rng.uniform(room.y0, room.y1, n),
                             rng.uniform(0, scene.height, n)])
        N = rng.normal(size=(n, 3))
        N[: n // 4, :2] = 0.0                  # floors and ceilings
        N[n // 4 : n // 2, 2] = 0.0            # walls
        N /= np.linalg.norm(N, axis=1, keepdims=True)
        a = lt.irradiance(P, N, lights, cond, sun)
        b = lt.irradiance(P, N, lights, cond, sun, kernels=False)
        np.testing.assert_array_equal(a, b)
        lit_somewhere |= bool((a > lt.LIGHT[cond]["ambient"] + 1.0).any())
    assert lit_somewhere or cond != "sunny"


@needs_numba
@pytest.mark.parametrize("cond", ["cloudy", "night", "sunny"])
@pytest.mark.parametrize("size", [(32, 24), (33, 25)])
def test_kernel_camera_equals_the_numpy_reference(cond, size):
    rng = np.random.default_rng(0)
    w_, h_ = size
    cams = [rd.Camera(np.random.default_rng(5), w_, h_, cond, kernels=k) for k in (True, False)]
    for turn in (0.0, 0.3, 1.5, 4.0, 9.0):   # no blur, then 2 to 15 columns
        rad = rng.gamma(2.0, 0.1 if cond != "night" else 0.01, (h_, w_, 3)).astype(np.float32)
        a, b = (cam.develop(rad, turn) for cam in cams)
        np.testing.assert_array_equal(a, b)
        assert cams[0].exposure == cams[1].exposure


@needs_numba
@pytest.mark.parametrize("shape", [(1, 1), (1, 5), (6, 1), (2, 3), (7, 9), (24, 32),
                                   (240, 320)])
def test_kernel_enlargement_is_pillows_bilinear_resize(shape):
    img = np.random.default_rng(0).integers(0, 256, (*shape, 3), dtype=np.uint8)
    out = np.empty((2 * shape[0], 2 * shape[1], 3), np.uint8)
    K.upsample2(img, out)
    ref = np.asarray(Image.fromarray(img).resize((2 * shape[1], 2 * shape[0]), Image.BILINEAR))
    np.testing.assert_array_equal(out, ref)
    # into an RGBX buffer: the first three bytes of each pixel, the fourth set to 0
    out4 = np.full((2 * shape[0], 2 * shape[1], 4), 7, np.uint8)
    K.upsample2(img, out4)
    np.testing.assert_array_equal(out4[..., :3], ref)
    assert (out4[..., 3] == 0).all()
    with pytest.raises(ValueError, match="3 or 4 bytes"):
        K.upsample2(img, np.empty((2 * shape[0], 2 * shape[1], 5), np.uint8))
    # an out of any strides: three of four bytes, every other row, the axes swapped
    for view in (np.zeros((2 * shape[0], 2 * shape[1], 4), np.uint8)[..., :3],
                 np.zeros((4 * shape[0], 2 * shape[1], 3), np.uint8)[::2],
                 np.zeros((2 * shape[1], 2 * shape[0], 3), np.uint8).transpose(1, 0, 2)):
        K.upsample2(img, view)
        np.testing.assert_array_equal(view, ref)
    K.upsample2(np.asfortranarray(img), out)                  # and an img of any strides
    np.testing.assert_array_equal(out, ref)
    # an img that is a view into out itself: read before it is overwritten
    inside = np.zeros_like(out)
    inside[:shape[0], :shape[1]] = img
    K.upsample2(inside[:shape[0], :shape[1]], inside)
    np.testing.assert_array_equal(inside, ref)
    with pytest.raises(ValueError, match="read-only"):
        frozen = np.zeros_like(out)
        frozen.flags.writeable = False
        K.upsample2(img, frozen)
    with pytest.raises(ValueError, match=r"\(h, w, 3\) uint8"):
        K.upsample2(img[0, 0], out)
    K.upsample2(np.zeros((0, 10**6, 3), np.uint8), np.zeros((0, 2 * 10**6, 3), np.uint8))
    # and the JPEG written through it is the one of Pillow's resize, whatever the
    # scratch buffer's fourth byte holds
    buf = BytesIO()
    Image.fromarray(ref).save(buf, "JPEG", quality=82)
    size = (2 * shape[1], 2 * shape[0])
    assert rd.encode_jpeg(img, size) == buf.getvalue()
    assert rd.encode_jpeg(img, size, buffer=out4) == buf.getvalue()
    with pytest.raises(ValueError, match="buffer must be"):   # the layout before RGBX
        rd.encode_jpeg(img, size, buffer=out)


def test_noise_table_is_a_standard_normal():
    z = rd._NORMAL.astype(np.float64)
    assert np.all(np.diff(z) > 0) and np.allclose(z, -z[::-1], atol=1e-6)
    assert abs(z.mean()) < 1e-6 and abs(z.var() - 1.0) < 1e-3 and 4.0 < z.max() < 4.5


def test_sensor_noise_has_the_std_of_its_model():
    """On a flat field (no vignetting) the noise seen after gamma is the model's sigma
    (luma, plus 0.4 of it in each colour) times the slope of the gamma curve, with the
    rounding to 8 bits."""
    h, w_ = 96, 128
    for kernels in (True, False):
        cam = rd.Camera(np.random.default_rng(2), w_, h, "cloudy", kernels=kernels)
        cam.vignette = np.ones_like(cam.vignette)
        rad = np.full((h, w_, 3), 0.2, np.float32)
        img = cam.develop(rad).astype(np.float64)
        level = 0.2 * cam.exposure   # the auto-exposure brings it near KEY
        assert level == pytest.approx(rd.KEY, rel=0.01)
        sigma = np.sqrt(0.00004 + 0.0006 * level) * (cam.exposure / 0.5) * np.sqrt(1 + 0.4**2)
        slope = 255.0 / 2.2 * level ** (1 / 2.2 - 1)
        expect = np.sqrt((slope * sigma) ** 2 + 1 / 12)
        assert img[..., 1].std() == pytest.approx(expect, rel=0.05)
        assert img[..., 1].mean() == pytest.approx(255 * level ** (1 / 2.2), abs=0.5)


def test_kernels_and_the_numpy_reference_write_the_same_world(tmp_path, monkeypatch):
    kw = dict(labs=["ljubljana"], sequences=["seq1_sunny2"], image_size=(64, 48),
              max_frames=6, n_jobs=1)

    def digest(root):
        return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
                for p in sorted(root.rglob("*.jpeg"))}

    a = digest(simulate(tmp_path / "a", **kw))
    monkeypatch.setattr(rd, "compiled", lambda: None)
    b = digest(simulate(tmp_path / "b", **kw))
    assert len(a) == 6 and a == b
