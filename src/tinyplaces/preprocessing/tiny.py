"""Tiny images: decode, grayscale, centre-crop to 4:3, area-average to 32x24.

Reference: A. Torralba, R. Fergus, W. T. Freeman, "80 million tiny images", IEEE PAMI
30(11), 2008; used at 32x24 grayscale by Hasasneh, Frenoux & Tarroux (ICINCO 2012).

The reduction is an exact area average: output pixel ``(i, j)`` is the mean of the
source over the rectangle it covers, fractional pixels weighted by their covered area.
It is two small matrix products, ``T = Wy @ A @ Wx.T`` with ``Wy`` (24, h) and ``Wx``
(32, w) the overlap weights (rows summing to one), so a non-integer factor (640 -> 32
is 20, but 80 -> 32 is 2.5) costs nothing extra.

JPEG fast path: libjpeg decodes at 1/2, 1/4 or 1/8 scale in the DCT domain (PIL's
``Image.draft``), luma only, so each decoded pixel is (to JPEG's rounding) the mean of
its 2x2, 4x4 or 8x8 block. That equals the full decode + area average only when the
output cells' edges fall on block edges: a 640x480 frame has 20x20-pixel cells, so 1/8
scale (cells of 2.5 blocks, sharing the straddled blocks) would be off by up to ~20 gray
levels at edges, while 1/4 scale (cells of exactly 5x5 decoded pixels) stays within one
gray level. :func:`jpeg_scale` picks the coarsest scale that keeps the crop box and the
cells aligned to decoded pixels (1/4 for 640x480, 1/8 for 256x256), else the coarsest
that still leaves four decoded pixels per cell. The entropy decoding is not skipped, so
the gain is the IDCT, chroma and colour work (3-6x a plain full decode + resize,
depending on how much the frames compress); the tests bound the difference.

Decoder: when the optional ``simplejpeg`` is installed (``pip install
'tinyplaces[jpeg]'``), YCbCr and gray JPEGs given as bytes are decoded by it at the same
scale, to luma, straight into a NumPy array: the same libjpeg-turbo scaled decode as
Pillow's draft mode (the tests check equal tiny images on real photographs and simulated
frames), without Pillow's per-frame image object, which was ~15% of a frame's time
(``benchmarks/bench_tiny.py`` measures both beside the bare decode). Anything else
(other colour spaces, no scaling to gain, an error of any kind) goes through Pillow,
whose errors are the ones reported.

Bit depth: Pillow's ``convert("L")`` clips images of more than 8 bits (a 16-bit
photograph would come out white), so :func:`gray_levels` scales those to 8-bit units
instead ("I;16" by 1/257, "I" read as 16-bit, "F" as fractions of white); see there.

Orientation: a file's EXIF Orientation tag (a phone's photograph stored sideways, shown
upright) is applied before the crop, as every image viewer does: the tiny image is of
the picture as shown. Such JPEGs are decoded by Pillow (draft mode where both stored
sides are multiples of the scale, so that the turned block grid is the shown image's;
else in full), then turned. A camera's frames carry no such tag and keep the fast path.

Frames already decoded (a camera driver's arrays) go through :func:`tiny_frame`: the
array becomes the image its lossless 8-bit file would decode to, then follows the same
full-decode path as a file.
"""

import functools
import io
import math
import os
import re
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
from PIL import Image, ImageOps

from tinyplaces._validation import (
    Integral,
    Interval,
    StrOptions,
    validate_parameter_constraints,
)
from tinyplaces.datasets._sources import read_frame, read_frames
from tinyplaces.exceptions import InputError

try:  # optional: libjpeg-turbo's scaled decode with less overhead per frame than Pillow
    import simplejpeg as _simplejpeg
except ImportError:  # pragma: no cover - depends on the environment
    _simplejpeg = None

__all__ = ["HEIGHT", "WIDTH", "area_weights", "crop_box", "frame_image", "gray_levels",
           "jpeg_orientation", "jpeg_scale", "mirror_images", "tiny_frame", "tiny_from_array",
           "tiny_image", "tiny_images"]

HEIGHT, WIDTH = 24, 32
ASPECT = WIDTH / HEIGHT  # 4:3


def mirror_images(tiny):
    """Flat tiny images mirrored left to right, (n, 768) float32.

    The view of the same room from the mirrored pose: PlaceRecognizer's ``augment="flip"``
    learns from each training frame and its mirror image.

    Parameters
    ----------
    tiny : array-like of shape (n, 768)
        Flat tiny images (rows of 24 x 32 pixels, row-major).
    """
    T = np.asarray(tiny, dtype=np.float32)
    return np.ascontiguousarray(T.reshape(len(T), HEIGHT, WIDTH)[:, :, ::-1]).reshape(
        len(T), HEIGHT * WIDTH)


@functools.lru_cache(maxsize=256)
def area_weights(n_in, n_out, start=0.0, length=None):
    """Area-averaging weights, shape (n_out, n_in), float32, rows summing to one.

    Output cell ``j`` covers ``[start + j*s, start + (j+1)*s)`` of the input axis with
    ``s = length / n_out`` (``length`` defaults to ``n_in - start``); its weight on input
    pixel ``i`` (covering ``[i, i+1)``) is ``|overlap| / s``.
    """
    length = n_in - start if length is None else length
    if not (start >= -1e-9 and start + length <= n_in + 1e-9 and length > 0):
        raise InputError(f"area_weights: the span [{start}, {start + length}) does not lie "
                         f"inside an axis of {n_in} pixels.")
    s = length / n_out
    edges = start + s * np.arange(n_out + 1)
    pix = np.arange(n_in, dtype=np.float64)
    lo = np.maximum(edges[:-1, None], pix[None, :])
    hi = np.minimum(edges[1:, None], pix[None, :] + 1)
    w = np.clip(hi - lo, 0.0, None) / s
    w /= w.sum(axis=1, keepdims=True)  # exact row sums despite float edges
    w = w.astype(np.float32)
    w.setflags(write=False)
    return w


def crop_box(width, height):
    """The centred 4:3 box ``(x0, y0, w, h)`` (floats) inside a ``width x height`` image:
    the full image when it is 4:3, else the widest centred 4:3 rectangle."""
    if width * HEIGHT > height * WIDTH:  # too wide
        w = height * ASPECT
        return ((width - w) / 2.0, 0.0, w, float(height))
    h = width / ASPECT
    return (0.0, (height - h) / 2.0, float(width), h)


def tiny_from_array(gray, box=None):
    """Area-average a 2-D gray image (h, w) over ``box`` (default: the centred 4:3 crop)
    to a (24, 32) float32 array in the input's units (no rounding)."""
    gray = np.asarray(gray)
    if gray.ndim != 2:
        raise InputError(f"tiny_from_array expects a 2-D gray image; got shape {gray.shape}.")
    h, w = gray.shape
    x0, y0, bw, bh = crop_box(w, h) if box is None else box
    if bw < WIDTH - 1e-9 or bh < HEIGHT - 1e-9:
        # each tiny pixel would be a fraction of one pixel: a mosaic of a few pixels,
        # which the classifier answers like any frame
        raise InputError(f"the image is {w} x {h} pixels: its centred 4:3 part "
                         f"({bw:g} x {bh:g}) is smaller than a {WIDTH} x {HEIGHT} tiny "
                         "image, so it holds too little of a camera frame to recognize.")
    wy = area_weights(h, HEIGHT, y0, bh)  # (24, h)
    wx = area_weights(w, WIDTH, x0, bw)  # (32, w)
    return wy @ gray.astype(np.float32) @ wx.T  # (24, 32)


def jpeg_scale(width, height, box):
    """The libjpeg scale divisor (8, 4, 2 or 1) for a ``width x height`` JPEG cropped to
    ``box``: the largest that maps the box's edges and every output cell edge onto
    decoded-pixel edges (so block means add up exactly), else the largest that leaves
    at least two decoded pixels per cell."""
    x0, y0, bw, bh = box
    for s in (8, 4, 2):
        edges = (x0 / s, y0 / s, bw / s / WIDTH, bh / s / HEIGHT)
        if all(abs(e - round(e)) < 1e-9 for e in edges) and edges[2] >= 1:
            return s
    for s in (8, 4, 2):
        if bw / s >= 4 * WIDTH and bh / s >= 4 * HEIGHT:
            return s
    return 1


def gray_levels(im, name=None):
    """A decoded PIL image -> its gray levels (h, w) in 8-bit units (0..255).

    8-bit and colour modes go through Pillow's ``convert("L")`` (ITU-R 601-2 luma, the
    same weights as JPEG's Y) and stay uint8. Modes of more than 8 bits would be
    clipped at 255 by that conversion, so they are scaled instead, to float32 with no
    intermediate rounding (the area mean is rounded once, at the end):

    - ``"I;16"`` (any byte order): 16-bit, ``v / 257`` (that is ``255 * v / 65535``), so
      the 16-bit copy of an 8-bit image (``v * 257``) gives exactly its gray levels.
    - ``"I"`` (32-bit integer): the mode Pillow gives 16-bit data in other formats (PGM
      with a maxval above 255, rescaled by Pillow to 0..65535; older Pillow's 16-bit
      PNGs; ``convert("I")`` of an "I;16" image), so values in 0..65535 are read as
      16-bit, like "I;16". Not guessed from the range: a dark 16-bit frame whose values
      stay under 256 is dark, not an 8-bit image. Other values (a true 32-bit image,
      whose white level is unknown) raise ``ValueError``.
    - ``"F"`` (32-bit float): values in [0, 1] are fractions of white (``255 * v``);
      others (HDR, depth, unscaled data) raise ``ValueError``, as do NaN and infinity.

    ``name`` (the file, for instance) starts the error messages.
    """
    where = f"{name}: " if name else ""
    mode = im.mode
    if mode.startswith("I;16"):
        return np.asarray(im).astype(np.float32) / np.float32(257)  # (h, w)
    if mode == "I":
        v = np.asarray(im)  # (h, w) int32
        lo, hi = (int(v.min()), int(v.max())) if v.size else (0, 0)
        if lo < 0 or hi > 65535:
            raise InputError(f"{where}a 32-bit integer image (mode 'I') is read as 16-bit "
                             f"(0..65535), but its values lie in [{lo}, {hi}]: its white "
                             "level is unknown. Save it with 8 or 16 bits per pixel.")
        return v.astype(np.float32) / np.float32(257)
    if mode == "F":
        v = np.asarray(im)  # (h, w) float32
        if not np.isfinite(v).all():
            raise InputError(f"{where}a 32-bit float image (mode 'F') holds NaN or infinity.")
        lo, hi = (float(v.min()), float(v.max())) if v.size else (0.0, 0.0)
        if lo < 0 or hi > 1:
            raise InputError(f"{where}a 32-bit float image (mode 'F') is read as fractions "
                             f"of white in [0, 1], but its values lie in [{lo:g}, {hi:g}]. "
                             "Scale it to [0, 1] or save it with 8 or 16 bits per pixel.")
        return v * np.float32(255)
    if mode != "L":
        im = im.convert("L")
    return np.asarray(im)  # (h, w) uint8; decodes here


def _reduce(im, box, name=None, batch=None):
    """A decoded image -> (24, 32) uint8: gray levels, area mean over ``box``, rounded
    (or :data:`_DEFERRED`: see :func:`_reduce_gray`)."""
    return _reduce_gray(gray_levels(im, name), box, batch)


def _block_plan(shape, dtype, box):
    """``(y0, x0, ky, kx)`` where the cells of ``box`` in 8-bit gray levels of ``shape``
    are whole blocks of ky x kx pixels, an odd number n <= 255 of them (5 x 5 for a
    640x480 JPEG decoded at 1/4), else None. Such cells are averaged exactly in integers,
    ``(sum + n // 2) // n``: the float path's result (a mean of n levels, n odd, lies at
    least 1/2n from a half, far beyond float32's error), and uint16 holds 255 n + n // 2."""
    x0, y0, bw, bh = box
    bw, bh = min(bw, shape[1] - x0), min(bh, shape[0] - y0)
    kx, ky = bw / WIDTH, bh / HEIGHT
    if (dtype == np.uint8 and all(v == int(v) for v in (x0, y0, kx, ky))
            and int(kx * ky) % 2 == 1 and kx * ky <= 255):
        return int(y0), int(x0), int(ky), int(kx)
    return None


def _reduce_blocks(grays, plan):
    """(n, h, w) uint8 gray levels -> (n, 24, 32) uint8, the rounded means of the blocks
    of ``plan`` (:func:`_block_plan`). A cell's rows are added first, then its columns,
    by strided additions of whole arrays (reductions over a short axis cost more)."""
    y0, x0, ky, kx = plan
    n = len(grays)
    cells = grays[:, y0:y0 + HEIGHT * ky, x0:x0 + WIDTH * kx].reshape(n, HEIGHT, ky,
                                                                     WIDTH * kx)
    rows = cells[:, :, 0].astype(np.uint16)
    for i in range(1, ky):
        rows += cells[:, :, i]
    rows = rows.reshape(n * HEIGHT * WIDTH, kx)
    sums = rows[:, 0].copy()
    for i in range(1, kx):
        sums += rows[:, i]
    sums += (kx * ky) // 2
    sums //= kx * ky
    return sums.astype(np.uint8).reshape(n, HEIGHT, WIDTH)


_DEFERRED = object()
"""What :func:`_reduce_gray` returns for a frame handed to a :class:`_BlockBatch`."""


class _BlockBatch:
    """The block means of many frames in one pass of whole arrays: a few NumPy calls a
    frame cost about as much as the additions, 35-45 us a frame after its decode against
    10-15 us in batches here (the decode itself ~520 us).

    :meth:`add` copies the frame's cells (only the box, not the whole decoded frame) into
    the buffer of its block size; a buffer is reduced into ``out`` at the frames'
    positions when it holds ``size`` frames, and every buffer when their cells pass
    ``max_bytes`` together, so that the memory held is bounded whatever the frames'
    sizes and their mix. A reduction that fails (memory) becomes an error of each of its
    frames, in :attr:`errors`, never a frame left at zeros without a word."""

    def __init__(self, out, size=64, max_bytes=16 << 20):
        self.out, self.size, self.max_bytes, self.position = out, size, max_bytes, None
        self.errors = []                 # (position, reason) of frames a reduction lost
        self._groups = {}                # (ky, kx) -> (positions, buffer of cells)
        self._held = 0                   # bytes of the cells waiting

    def add(self, gray, plan):
        y0, x0, ky, kx = plan
        key = (ky, kx)
        cells = gray[y0:y0 + HEIGHT * ky, x0:x0 + WIDTH * kx]
        group = self._groups.get(key)
        if group is None:
            slots = max(1, min(self.size, len(self.out), self.max_bytes // cells.nbytes))
            group = self._groups[key] = ([], np.empty((slots, *cells.shape), np.uint8))
        positions, buffer = group
        buffer[len(positions)] = cells
        positions.append(self.position)
        self._held += cells.nbytes
        if len(positions) == len(buffer):
            self._reduce(key)
        elif self._held >= self.max_bytes:
            self.flush()

    def _reduce(self, key):
        positions, buffer = self._groups.pop(key)
        self._held -= len(positions) * buffer[0].nbytes
        try:
            self.out[positions] = _reduce_blocks(buffer[:len(positions)], (0, 0, *key))
        except Exception as exc:  # noqa: BLE001 (memory: each frame is told, none lost)
            reason = f"cannot decode: {type(exc).__name__}: {exc}"
            self.errors += [(i, reason) for i in positions]

    def flush(self):
        """Reduce every frame waiting."""
        for key in list(self._groups):
            self._reduce(key)


def _reduce_gray(gray, box, batch=None):
    """Gray levels (h, w) -> (24, 32) uint8: area mean over ``box``, rounded. Cells of
    whole blocks (:func:`_block_plan`) are averaged in integers, by ``batch`` where one
    is given (the frame is then added to it, and :data:`_DEFERRED` returned)."""
    plan = _block_plan(gray.shape, gray.dtype, box)
    if plan is not None:
        if batch is not None:
            batch.add(gray, plan)
            return _DEFERRED
        return _reduce_blocks(gray[None], plan)[0]
    x0, y0, bw, bh = box
    bw, bh = min(bw, gray.shape[1] - x0), min(bh, gray.shape[0] - y0)
    tiny = tiny_from_array(gray, (x0, y0, bw, bh))
    return np.clip(np.rint(tiny), 0, 255).astype(np.uint8)


def _scaled_box(box, s):
    """``box`` in the pixels of a decode at scale 1/s: decoded pixel k covers source
    pixels [k*s, (k+1)*s)."""
    return tuple(v / s for v in box)


def _draft_scale(size, want):
    """The scale divisor Pillow's draft mode decodes a ``size`` JPEG at when asked for
    ``want``: the largest of 8, 4, 2, 1 not above ``min(w // want_w, h // want_h)``
    (``JpegImagePlugin.draft``); 2, not 4, for 645x481 asked for 162x121."""
    r = min(size[0] // want[0], size[1] // want[1])
    return next(m for m in (8, 4, 2, 1) if r >= m)


@functools.lru_cache(maxsize=64)
def _simplejpeg_plan(w, h):
    """For a ``w x h`` JPEG: ``(decoded (w, h), crop box in decoded pixels)`` at the
    scale Pillow's draft mode would take, or None where scaling gains nothing. Cached:
    a camera's frames share one size, and the plan costs ~10 us a frame otherwise."""
    box = crop_box(w, h)
    s = jpeg_scale(w, h, box)
    if s == 1:
        return None
    want = (math.ceil(w / s), math.ceil(h / s))
    m = _draft_scale((w, h), want)
    if m == 1:
        return None
    got = (math.ceil(w / m), math.ceil(h / m))
    # as the Pillow path: the scale asked for, or the ratio of the size decoded
    return got, _scaled_box(box, s if got == want else w / got[0])


def _decode_tiny_simplejpeg(data, batch=None):
    """JPEG bytes -> (24, 32) uint8 by simplejpeg's scaled luma decode at the scale
    Pillow's draft mode would take (:data:`_DEFERRED` with a ``batch``: see
    :func:`_reduce_gray`), or None where Pillow must decode (not YCbCr or gray, nothing to
    gain from scaling, any error)."""
    try:
        h, w, colorspace, _ = _simplejpeg.decode_jpeg_header(data)
        plan = _simplejpeg_plan(w, h) if colorspace in ("YCbCr", "Gray") else None
        if plan is None:
            return None
        (gw, gh), box = plan
        gray = _simplejpeg.decode_jpeg(data, colorspace="GRAY", min_height=gh,
                                       min_width=gw)  # (gh, gw, 1) uint8
    except Exception:  # noqa: BLE001 (Pillow decodes it again and reports its own error)
        return None
    if gray.shape[:2] != (gh, gw):  # another scale than Pillow's: let Pillow decode
        return None
    return _reduce_gray(gray[:, :, 0], box, batch)


_ORIENTATION = 0x0112   # the EXIF tag


def _tiff_orientation(tiff):
    """The Orientation (1-8) in the first IFD of an EXIF TIFF block, 1 where it has none
    or cannot be read."""
    order = {b"II": "little", b"MM": "big"}.get(bytes(tiff[:2]))
    if order is None or len(tiff) < 8:
        return 1
    ifd = int.from_bytes(tiff[4:8], order)
    if ifd + 2 > len(tiff):
        return 1
    for k in range(int.from_bytes(tiff[ifd:ifd + 2], order)):
        e = ifd + 2 + 12 * k
        if e + 12 > len(tiff):
            return 1
        if int.from_bytes(tiff[e:e + 2], order) == _ORIENTATION:
            v = int.from_bytes(tiff[e + 8:e + 10], order)  # a SHORT, first in its field
            return v if 1 <= v <= 8 else 1
    return 1


def jpeg_orientation(data):
    """The EXIF Orientation (1-8) of JPEG bytes, 1 where there is none: read from the
    APP1 "Exif" segment among the markers before the image data (a few microseconds; no
    decoding). 2-8: the stored pixels are to be mirrored and/or turned to be shown."""
    i, n = 2, len(data)
    while i + 4 <= n and data[i] == 0xFF:
        marker = data[i + 1]
        if marker == 0xFF:                         # a fill byte before a marker
            i += 1
            continue
        if marker in (0xD9, 0xDA):                 # the end, or the scan: no EXIF before
            return 1
        length = int.from_bytes(data[i + 2:i + 4], "big")
        if marker == 0xE1 and data[i + 4:i + 10] == b"Exif\0\0":
            return _tiff_orientation(data[i + 10:i + 2 + length])
        i += 2 + length
    return 1


def _orientation(im):
    """The EXIF Orientation (1-8) of an opened PIL image, 1 where it has none."""
    try:
        v = im.getexif().get(_ORIENTATION, 1)
    except Exception:  # noqa: BLE001 (an unreadable EXIF block: the pixels as stored)
        return 1
    return v if isinstance(v, int) and 1 <= v <= 8 else 1


def _decode_tiny(data, fast, name=None, batch=None):
    """bytes (or a decoded PIL image: a raw camera message) -> (24, 32) uint8: decode,
    grayscale, turn as its EXIF Orientation says, crop 4:3, area average, round. With a
    :class:`_BlockBatch`, :data:`_DEFERRED` where the batch averages the frame."""
    if fast and _simplejpeg is not None and isinstance(data, (bytes, bytearray)) \
            and data[:3] == b"\xff\xd8\xff" and jpeg_orientation(data) == 1:
        tiny = _decode_tiny_simplejpeg(data, batch)
        if tiny is not None:
            return tiny
    im = data if isinstance(data, Image.Image) else Image.open(io.BytesIO(data))
    turn = _orientation(im)
    size = im.size                                       # as stored
    shown = size if turn < 5 else size[::-1]             # 5-8 turn by a quarter
    x0, y0, bw, bh = crop_box(*shown)
    if fast and im.format == "JPEG":
        s = jpeg_scale(*shown, (x0, y0, bw, bh))
        # a turned image's block grid is the shown one's only if whole blocks fill it
        if s > 1 and (turn == 1 or (size[0] % s == 0 and size[1] % s == 0)):
            want = (math.ceil(size[0] / s), math.ceil(size[1] / s))
            im.draft("L", want)
            if im.size != want:  # Pillow chose another scale (_draft_scale): its ratio
                s = size[0] / im.size[0]
            x0, y0, bw, bh = _scaled_box((x0, y0, bw, bh), s)
    if turn != 1:
        im = ImageOps.exif_transpose(im)
    return _reduce(im, (x0, y0, bw, bh), name, batch)


# channels of an (h, w, c) frame -> the Pillow mode its 8-bit file decodes to
_FRAME_MODES = {1: "L", 3: "RGB", 4: "RGBA"}


def frame_image(frame, name="the frame"):
    """A decoded frame as an array -> the PIL image its lossless 8-bit file decodes to.

    ``frame`` is (h, w) gray or (h, w, c) with c = 1 (gray), 3 (RGB) or 4 (RGBA; alpha
    is ignored by the grayscale conversion, as for a file), uint8 in 0..255 or float in
    [0, 1]. Floats are rounded to 8 bits (``rint(255 * v)``), the levels their PNG would
    hold, so they take the one grayscale conversion of 8-bit images (Pillow has no float
    colour mode). Anything else raises ``ValueError`` naming ``name``, the shape, the
    dtype and the problem.
    """
    arr = np.asarray(frame)
    what = f"{name} (shape {arr.shape}, dtype {arr.dtype})"
    if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] not in _FRAME_MODES):
        hint = (" It looks channels-first (C, H, W): pass frame.transpose(1, 2, 0)."
                if arr.ndim == 3 and arr.shape[0] in _FRAME_MODES else "")
        raise InputError(f"{what}: a frame must be (H, W) gray or (H, W, C) with C = 1 "
                         f"(gray), 3 (RGB) or 4 (RGBA).{hint}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise InputError(f"{what}: the frame is empty.")
    if arr.dtype.kind == "f":
        if not np.isfinite(arr).all():
            raise InputError(f"{what}: the frame holds NaN or infinity.")
        lo, hi = float(arr.min()), float(arr.max())
        if lo < 0 or hi > 1:
            raise InputError(f"{what}: float frames must lie in [0, 1]; got values in "
                             f"[{lo:g}, {hi:g}] (uint8 frames are 0..255).")
        arr = np.rint(arr * 255).astype(np.uint8)
    elif arr.dtype != np.uint8:
        raise InputError(f"{what}: frames must be uint8 (0..255) or float in [0, 1] (divide "
                         "16-bit frames by 65535).")
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[..., 0]
    im = Image.fromarray(np.ascontiguousarray(arr))
    assert im.mode == ("L" if arr.ndim == 2 else _FRAME_MODES[arr.shape[2]]), im.mode
    return im


def tiny_frame(frame, name="the frame"):
    """One decoded frame given as an array -> its tiny image, (24, 32) uint8.

    The frame (see :func:`frame_image` for what it may be) is reduced exactly as
    :func:`tiny_image` reduces the same frame saved as a lossless 8-bit file (PNG): the
    same grayscale conversion, centred 4:3 crop and area average, rounded.

    Raises
    ------
    ValueError
        The array is no frame (wrong ndim or channels, empty, NaN, out of range, dtype).

    Examples
    --------
    >>> import numpy as np
    >>> frame = np.full((480, 640, 3), 200, dtype=np.uint8)
    >>> t = tiny_frame(frame)
    >>> t.shape, t.dtype, int(t.min())
    ((24, 32), dtype('uint8'), 200)
    """
    im = frame_image(frame, name)
    return _reduce(im, crop_box(*im.size), name)


def tiny_image(source, member="", *, fast=True):
    """One frame -> its tiny image, (24, 32) uint8.

    Parameters
    ----------
    source : str, Path, bytes or PIL image
        An image file, a tar file or a ROS bag (with ``member``), the encoded bytes, or
        a decoded image (a raw camera message, see
        :func:`tinyplaces.datasets.rosimage.message_frame`).
    member : str
        The tar member or bag message (``<topic>@<time ns>``), ``""`` for a plain file.
    fast : bool
        Use the JPEG reduced-scale decode (see the module notes).

    Returns
    -------
    ndarray of shape (24, 32), uint8
        The rounded area mean of the grayscale, centre-cropped-to-4:3 image.

    Raises
    ------
    OSError, ValueError
        The file is missing or cannot be decoded (PIL's own exception), or its gray
        levels have no known white (see :func:`gray_levels`).
    """
    if isinstance(source, (bytes, bytearray, Image.Image)):
        return _decode_tiny(source, fast, "the image bytes")
    source = os.fspath(source)
    name = f"{source}::{member}" if member else source
    return _decode_tiny(read_frame(source, member), fast, name)


def tiny_chunk(items, fast=True):
    """Tiny images of ``items`` (a list of ``(source, member)``: files, tar members, bag
    messages).

    Returns ``(images, errors)``: ``images`` (len(items), 24, 32) uint8 (zeros where a
    frame failed), ``errors`` a list of ``(position, reason)``. Never raises for a bad
    frame: a decoder handed untrusted bytes can raise almost anything, so every
    ``Exception`` is caught and reported with its type and message.
    """
    out = np.zeros((len(items), HEIGHT, WIDTH), dtype=np.uint8)
    errors = []
    batch = _BlockBatch(out) if len(items) > 1 else None   # one frame: nothing to batch
    for i, data, error in read_frames(items):  # a bag's frames come in the bag's order
        if error is None:
            try:
                if batch is not None:
                    batch.position = i
                tiny = _decode_tiny(data, fast, batch=batch)
                if tiny is not _DEFERRED:
                    out[i] = tiny
                continue
            except InputError as exc:   # decoded, but no frame to recognize: say why
                error = str(exc).rstrip(".")
            except Exception as exc:  # noqa: BLE001 (see docstring)
                error = f"cannot decode: {type(exc).__name__}: {_reason(exc)}"
        errors.append((i, error))
    if batch is not None:
        batch.flush()
        errors += batch.errors
    errors.sort()
    return out, errors


def _reason(exc):
    """The exception's message without the in-memory buffer Pillow names in it
    (``cannot identify image file <_io.BytesIO object at 0x7f...>``): the record names
    the file already, and a memory address means nothing to a reader."""
    return re.sub(r"\s*<_io\.BytesIO object at 0x[0-9a-fA-F]+>", "", str(exc)) or "?"


def effective_n_jobs(n_jobs):
    """``None``/1 -> 1; ``-1`` -> all usable cores; ``-k`` -> all but ``k - 1``."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    if n_jobs is None:
        return 1
    if n_jobs < 0:
        return max(1, cpus + 1 + n_jobs)
    return max(1, int(n_jobs))


def _chunks(n, chunk_size):
    return [(a, min(a + chunk_size, n)) for a in range(0, n, chunk_size)]


def tiny_images(items, *, fast=True, n_jobs=None, backend="threads", chunk_size=256,
                verbose=0):
    """Tiny images of many frames, in order, in parallel.

    Parameters
    ----------
    items : list of (source, member)
        Frames to reduce (``member`` ``""`` for a plain file).
    fast : bool, default=True
        JPEG reduced-scale decode.
    n_jobs : int or None, default=None
        Workers (``-1``: all cores). Pillow releases the GIL while it decodes, so
        threads scale; ``backend="processes"`` is there for decoders that do not.
    backend : {"threads", "processes"}, default="threads"
    chunk_size : int, default=256
        Frames per task at most; fewer with several workers, so that each gets four
        tasks at least (600 frames in chunks of 256 made 3 tasks for 2 workers: a
        quarter of their time idle).
    verbose : int, default=0
        Above 0, a rich progress bar on stderr when there is more than one chunk.

    Returns
    -------
    images : ndarray of shape (len(items), 24, 32), uint8
        Zeros in the rows of frames that failed.
    errors : list of (int, str)
        Position in ``items`` and reason of every frame that failed, in order.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from PIL import Image
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> Image.new("L", (640, 480), 200).save(d / "a.jpeg")
    >>> images, errors = tiny_images([(str(d / "a.jpeg"), ""), (str(d / "b.jpeg"), "")])
    >>> images.shape, int(images[0].min()), errors[0][0]
    ((2, 24, 32), 200, 1)
    """
    validate_parameter_constraints(
        {"fast": ["boolean"], "n_jobs": [Integral, None],
         "backend": [StrOptions({"threads", "processes"})],
         "chunk_size": [Interval(Integral, 1, None, closed="left")], "verbose": ["verbose"]},
        {"fast": fast, "n_jobs": n_jobs, "backend": backend, "chunk_size": chunk_size,
         "verbose": verbose}, caller_name="tiny_images")
    return _tiny_images(items, fast, n_jobs, backend, chunk_size, verbose)


def _tiny_images(items, fast, n_jobs, backend="threads", chunk_size=256, verbose=0):
    """:func:`tiny_images` with its arguments checked already (``TinyImages`` checks
    its parameters once, not on each of a robot's one-frame calls)."""
    items = list(items)
    n = len(items)
    images = np.zeros((n, HEIGHT, WIDTH), dtype=np.uint8)
    errors = []
    jobs = effective_n_jobs(n_jobs)
    if jobs > 1:  # 4 tasks a worker at least: none idles long while another ends its last
        chunk_size = max(1, min(chunk_size, math.ceil(n / (4 * jobs))))
    spans = _chunks(n, chunk_size)
    jobs = min(jobs, max(1, len(spans)))
    progress = _progress(n, verbose and len(spans) > 1)
    try:
        if jobs == 1:
            results = (tiny_chunk(items[a:b], fast) for a, b in spans)
            pool = None
        else:
            pool_cls = ThreadPoolExecutor if backend == "threads" else ProcessPoolExecutor
            pool = pool_cls(max_workers=jobs)
            results = pool.map(tiny_chunk, [items[a:b] for a, b in spans],
                               [fast] * len(spans))
        for (a, b), (imgs, errs) in zip(spans, results, strict=True):
            images[a:b] = imgs
            errors += [(a + i, reason) for i, reason in errs]
            if progress is not None:
                progress[0].advance(progress[1], b - a)
    finally:
        if progress is not None:
            progress[0].stop()
        if jobs > 1 and pool is not None:
            pool.shutdown(cancel_futures=True)
    return images, errors


def _progress(total, show):
    if not show:
        return None
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    prog = Progress("[progress.description]{task.description}", BarColumn(),
                    MofNCompleteColumn(), TimeRemainingColumn(),
                    console=Console(stderr=True), transient=True)
    task = prog.add_task("tiny images", total=total)
    prog.start()
    return prog, task
