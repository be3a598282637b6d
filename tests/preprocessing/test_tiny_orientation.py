"""A file's EXIF Orientation is applied: the tiny image is of the picture as shown.

Oracle: Pillow's own ``ImageOps.exif_transpose`` of the full decode, then the exact area
mean (``tiny_from_array``). The pictures are made upright, stored turned as a phone
would store them, and tagged.
"""

import io

import numpy as np
import pytest
from PIL import Image, ImageOps

from tinyplaces.preprocessing import tiny, tiny_from_array, tiny_image
from tinyplaces.preprocessing.tiny import jpeg_orientation

T = Image.Transpose
# Orientation -> what shows the stored pixels (Pillow's table), and its inverse
SHOW = {2: T.FLIP_LEFT_RIGHT, 3: T.ROTATE_180, 4: T.FLIP_TOP_BOTTOM, 5: T.TRANSPOSE,
        6: T.ROTATE_270, 7: T.TRANSVERSE, 8: T.ROTATE_90}
STORE = {**SHOW, 6: T.ROTATE_90, 8: T.ROTATE_270}


def picture(size, seed=0):
    """An upright gray picture with no symmetry: a smooth scene, a bright top-left
    block, a dark band low on the right."""
    rng = np.random.default_rng(seed)
    w, h = size
    small = rng.random((6, 8))
    a = np.asarray(Image.fromarray((small * 255).astype(np.uint8)).resize(size,
                                                                         Image.BICUBIC),
                   dtype=np.float32)
    a[: h // 4, : w // 3] = 250
    a[3 * h // 4: 7 * h // 8, w // 2:] = 10
    return Image.fromarray(np.clip(a, 0, 255).astype(np.uint8))


def tagged(shown, orientation, fmt="JPEG"):
    """``shown`` stored as a camera turned by ``orientation`` stores it, tagged so."""
    stored = shown if orientation == 1 else shown.transpose(STORE[orientation])
    exif = Image.Exif()
    exif[0x0112] = orientation
    buf = io.BytesIO()
    kw = {"quality": 95} if fmt == "JPEG" else {}
    stored.save(buf, fmt, exif=exif.tobytes(), **kw)
    return buf.getvalue()


def as_shown(data):
    """The oracle: Pillow's full decode, turned by Pillow, exact area mean, rounded."""
    im = ImageOps.exif_transpose(Image.open(io.BytesIO(data))).convert("L")
    return np.clip(np.rint(tiny_from_array(np.asarray(im))), 0, 255)


def test_the_orientation_read_from_the_bytes_is_pillows():
    im = picture((64, 48))
    for v in range(1, 9):
        data = tagged(im, v)
        assert jpeg_orientation(data) == v == Image.open(io.BytesIO(data)).getexif()[0x0112]
    buf = io.BytesIO()
    im.save(buf, "JPEG")
    assert jpeg_orientation(buf.getvalue()) == 1                 # no EXIF at all
    # big-endian EXIF written by hand, behind an APP1 that is not EXIF and a fill byte
    tiff = (b"MM\x00\x2a\x00\x00\x00\x08" + b"\x00\x01"
            + b"\x01\x12\x00\x03\x00\x00\x00\x01\x00\x06\x00\x00" + b"\x00\x00\x00\x00")
    xmp = b"http://ns.adobe.com/xap/1.0/\x00<x/>"
    plain = buf.getvalue()
    seg = (b"\xff\xe1" + (len(xmp) + 2).to_bytes(2, "big") + xmp + b"\xff"
           + b"\xff\xe1" + (len(tiff) + 8).to_bytes(2, "big") + b"Exif\x00\x00" + tiff)
    hand = plain[:2] + seg + plain[2:]
    assert jpeg_orientation(hand) == 6 == Image.open(io.BytesIO(hand)).getexif()[0x0112]
    # an EXIF block cut short, or an Orientation out of range: the pixels as stored
    def with_app1(payload):
        return (plain[:2] + b"\xff\xe1" + (len(payload) + 2).to_bytes(2, "big") + payload
                + plain[2:])

    for payload in (b"Exif\x00\x00MM\x00\x2a",
                    b"Exif\x00\x00" + tiff.replace(b"\x00\x06\x00\x00", b"\x00\x09\x00\x00")):
        assert jpeg_orientation(with_app1(payload)) == 1


@pytest.mark.parametrize("size", [(640, 480), (645, 481)])
@pytest.mark.parametrize("orientation", range(1, 9))
def test_the_tiny_image_is_of_the_picture_as_shown(size, orientation):
    shown = picture(size, seed=orientation)
    data = tagged(shown, orientation)
    want = as_shown(data)
    full = tiny_image(data, fast=False)
    assert np.abs(full - want).max() <= 0.5 + 1e-6       # the full decode: exact
    # draft mode where it applies: as close as on upright files (tests/preprocessing/
    # test_tiny.py: odd sizes decode at a scale whose cells share blocks)
    fast = tiny_image(data).astype(int)
    assert np.abs(fast - want).mean() < 1.0 and np.abs(fast - want).max() <= 12
    if orientation != 1:   # the stored pixels, untagged, give another tiny image
        untagged = io.BytesIO()
        Image.open(io.BytesIO(data)).save(untagged, "JPEG", quality=95)
        assert np.abs(tiny_image(untagged.getvalue()).astype(int) - want).mean() > 10


def test_simplejpeg_leaves_turned_files_to_pillow(monkeypatch):
    pytest.importorskip("simplejpeg")
    shown = picture((640, 480))
    for v in (3, 6):
        data = tagged(shown, v)
        with_it = tiny_image(data)
        monkeypatch.setattr(tiny, "_simplejpeg", None)
        assert np.array_equal(with_it, tiny_image(data))
        monkeypatch.undo()


def test_other_formats_are_turned_too():
    shown = picture((64, 48))
    data = tagged(shown, 6, fmt="PNG")
    assert Image.open(io.BytesIO(data)).size == (48, 64)        # stored sideways
    assert np.abs(tiny_image(data) - as_shown(data)).max() <= 0.5 + 1e-6
