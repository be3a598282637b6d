"""The optional simplejpeg decoder gives the tiny images of Pillow's draft-mode path.

simplejpeg and Pillow both run libjpeg-turbo's scaled decode; these tests hold the two
paths to equal tiny images, pixel for pixel, on real photographs (../shared/data, when
present), on simulated COLD frames, and on the encodings a camera or a user may hand in
(quality, chroma subsampling, progressive, gray); and check that whatever simplejpeg
does not take (another colour space, no scaling to gain, a broken file) and a machine
without simplejpeg get Pillow's answers and Pillow's errors.
"""

import io
import subprocess
import sys

import numpy as np
import pytest
from cold_tree import SHARED
from PIL import Image

from tinyplaces.preprocessing import tiny, tiny_image, tiny_images

pytest.importorskip("simplejpeg", reason="simplejpeg (the 'jpeg' extra) is not installed")

PHOTOS = SHARED / "places365-rooms"


def _jpeg(im, **kw):
    buf = io.BytesIO()
    im.save(buf, "JPEG", **kw)
    return buf.getvalue()


def _both_paths(monkeypatch, data):
    """(tiny image by the simplejpeg path, by Pillow, whether simplejpeg decoded it)."""
    used = []
    real = tiny._decode_tiny_simplejpeg

    def spy(d, batch=None):
        out = real(d, batch)
        used.append(out is not None)
        return out

    monkeypatch.setattr(tiny, "_decode_tiny_simplejpeg", spy)
    fast = tiny_image(data)
    monkeypatch.setattr(tiny, "_simplejpeg", None)
    pillow = tiny_image(data)
    monkeypatch.undo()
    return fast, pillow, used == [True]


@pytest.mark.skipif(not PHOTOS.is_dir(), reason="../shared/data/places365-rooms is absent")
def test_simplejpeg_equals_pillow_on_real_photographs(monkeypatch):
    paths = sorted(PHOTOS.glob("*/*/*.jpg"))[::97][:24]
    assert len(paths) >= 12
    decoded = 0
    for k, path in enumerate(paths):
        raw = path.read_bytes()  # the photograph's own file (256x256 and others)
        rgb = Image.open(path).convert("RGB")
        sizes = [(640, 480), (800, 600), (1280, 960)]
        variants = [raw] + [_jpeg(rgb.resize(sizes[k % 3], Image.BICUBIC),
                                  quality=(60, 85, 95)[k % 3],
                                  subsampling=(2, 0, 1)[k % 3], progressive=k % 2 == 1)]
        for data in variants:
            fast, pillow, used = _both_paths(monkeypatch, data)
            np.testing.assert_array_equal(fast, pillow, err_msg=str(path))
            decoded += used
    assert decoded >= len(paths)  # the simplejpeg path decoded them, it did not defer


def test_simplejpeg_equals_pillow_on_simulated_frames(tmp_path, monkeypatch):
    from tinyplaces.sim import simulate

    root = simulate(tmp_path, quick=True, labs=["saarbruecken"], sequences=["seq4_cloudy1"],
                    max_frames=12, image_size=(640, 480), n_jobs=1)
    frames = sorted(root.glob("**/*.jpeg"))
    assert len(frames) == 12
    for path in frames:
        fast, pillow, used = _both_paths(monkeypatch, path.read_bytes())
        assert used
        np.testing.assert_array_equal(fast, pillow, err_msg=str(path))
    items = [(str(p), "") for p in frames]
    with_sj, errors = tiny_images(items, n_jobs=2)
    monkeypatch.setattr(tiny, "_simplejpeg", None)
    without, _ = tiny_images(items, n_jobs=2)
    assert errors == []
    np.testing.assert_array_equal(with_sj, without)


def test_gray_and_odd_sized_jpegs_equal_pillow(monkeypatch):
    rng = np.random.default_rng(0)
    for size in [(640, 480), (645, 481), (800, 480), (256, 256), (64, 48), (100, 75)]:
        yy, xx = np.mgrid[0:size[1], 0:size[0]]
        base = 128 + 60 * np.sin(xx / 7.0) * np.cos(yy / 11.0)
        gray = np.clip(base + rng.normal(0, 8, base.shape), 0, 255).astype(np.uint8)
        for im in (Image.fromarray(gray), Image.fromarray(np.stack([gray, 255 - gray,
                                                                    gray // 2], -1))):
            fast, pillow, used = _both_paths(monkeypatch, _jpeg(im, quality=90))
            np.testing.assert_array_equal(fast, pillow, err_msg=f"{size} {im.mode}")
            # 100x75 has no scale to gain (1/1): Pillow decodes it
            assert used == (size != (100, 75)), size


def test_what_simplejpeg_does_not_take_goes_to_pillow(tmp_path, monkeypatch):
    rng = np.random.default_rng(1)
    cmyk = Image.fromarray(rng.integers(0, 256, (480, 640, 4), dtype=np.uint8), "CMYK")
    fast, pillow, used = _both_paths(monkeypatch, _jpeg(cmyk))
    assert not used
    np.testing.assert_array_equal(fast, pillow)
    # a truncated frame and bytes that are no image: the errors are Pillow's, as before
    good = _jpeg(Image.fromarray(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)))
    (tmp_path / "cut.jpeg").write_bytes(good[: len(good) // 2])
    (tmp_path / "junk.jpeg").write_bytes(b"\xff\xd8\xff" + b"no jpeg at all" * 10)
    items = [(str(tmp_path / "cut.jpeg"), ""), (str(tmp_path / "junk.jpeg"), "")]
    images, errors = tiny_images(items)
    monkeypatch.setattr(tiny, "_simplejpeg", None)
    images_pillow, errors_pillow = tiny_images(items)
    assert errors == errors_pillow and len(errors) == 2
    np.testing.assert_array_equal(images, images_pillow)


def test_without_simplejpeg_pillow_decodes_the_same():
    """A machine without simplejpeg: the import fails, Pillow decodes, same tiny image."""
    code = (
        "import sys, io; sys.modules['simplejpeg'] = None\n"
        "import numpy as np; from PIL import Image\n"
        "from tinyplaces.preprocessing import tiny\n"
        "assert tiny._simplejpeg is None\n"
        "rng = np.random.default_rng(0)\n"
        "buf = io.BytesIO()\n"
        "Image.fromarray(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)).save(buf, 'JPEG')\n"
        "sys.stdout.write(tiny.tiny_image(buf.getvalue()).tobytes().hex())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    rng = np.random.default_rng(0)
    data = _jpeg(Image.fromarray(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)))
    assert tiny._simplejpeg is not None
    assert bytes.fromhex(out) == tiny_image(data).tobytes()
