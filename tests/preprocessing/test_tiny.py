import io
from pathlib import Path

import numpy as np
import pytest
from cold_tree import SHARED
from PIL import Image
from sklearn.base import clone

from tinyplaces.datasets import FrameIndex, FrameSkippedWarning
from tinyplaces.preprocessing import (
    TinyImages,
    area_weights,
    crop_box,
    tiny_from_array,
    tiny_image,
    tiny_images,
)

ROOMS = SHARED / "places365-rooms" / "eval"


def _oracle(gray, up, box=None):
    """Area average by brute force: replicate each pixel up x up (so every cell edge
    falls on the fine grid), cut the box, take block means."""
    fine = np.repeat(np.repeat(gray.astype(np.float64), up, 0), up, 1)
    if box is not None:
        x0, y0, w, h = (int(round(v * up)) for v in box)
        fine = fine[y0:y0 + h, x0:x0 + w]
    H, W = fine.shape
    return fine.reshape(24, H // 24, 32, W // 32).mean(axis=(1, 3))


def test_area_weights_rows_and_oracle():
    rng = np.random.default_rng(0)
    w = area_weights(80, 32)
    assert w.shape == (32, 80) and np.allclose(w.sum(1), 1)
    assert np.allclose(w[0, :3], [0.4, 0.4, 0.2])  # factor 2.5
    for h, wd, up in [(60, 80, 2), (480, 640, 1), (48, 64, 1), (30, 40, 4)]:
        g = rng.integers(0, 256, (h, wd)).astype(np.uint8)
        assert np.allclose(tiny_from_array(g), _oracle(g, up), atol=1e-3)


def test_centre_crop_to_four_by_three():
    rng = np.random.default_rng(1)
    assert crop_box(640, 480) == (0.0, 0.0, 640.0, 480.0)
    assert crop_box(800, 480) == (80.0, 0.0, 640.0, 480.0)
    assert crop_box(256, 256) == (0.0, 32.0, 256.0, 192.0)
    assert crop_box(645, 480) == (2.5, 0.0, 640.0, 480.0)
    g = rng.integers(0, 256, (480, 645)).astype(np.uint8)  # a fractional crop offset
    assert np.allclose(tiny_from_array(g), _oracle(g, 2, crop_box(645, 480)), atol=1e-3)
    wide = np.full((48, 96), 255, np.uint8)
    wide[:, 16:80] = rng.integers(0, 256, (48, 64))
    assert np.allclose(tiny_from_array(wide), tiny_from_array(wide[:, 16:80]))


def _photo_jpegs(n=12, size=(640, 480), quality=85):
    """640x480 JPEGs of real photographs when ../shared is here, else synthetic scenes."""
    rng = np.random.default_rng(2)
    out = []
    paths = sorted(ROOMS.glob("*/*.jpg"))[::50][:n] if ROOMS.is_dir() else []
    for k in range(n):
        if k < len(paths):
            im = Image.open(paths[k]).convert("RGB").resize(size, Image.BICUBIC)
        else:
            yy, xx = np.mgrid[0:size[1], 0:size[0]]
            base = 128 + 60 * np.sin(xx / (9 + k)) * np.cos(yy / (13 + k))
            arr = np.stack([base, base * 0.8, 255 - base], -1) + rng.normal(0, 6, (*base.shape, 3))
            im = Image.fromarray(np.clip(arr, 0, 255).astype(np.uint8))
        buf = io.BytesIO()
        im.save(buf, "JPEG", quality=quality)
        out.append(buf.getvalue())
    return out


def test_full_decode_path_is_exact_area_average():
    for data in _photo_jpegs(3):
        gray = np.asarray(Image.open(io.BytesIO(data)).convert("L"))
        exact = _oracle(gray, 1)
        got = tiny_image(data, fast=False)
        # rounded area mean: within half a gray level (ties may go either way)
        assert np.abs(got - exact).max() <= 0.5 + 1e-2
        assert np.mean(got == np.rint(exact)) > 0.99


def test_fast_jpeg_path_stays_close_to_full_decode():
    diffs = []
    for data in _photo_jpegs():
        fast = tiny_image(data, fast=True).astype(int)
        full = tiny_image(data, fast=False).astype(int)
        diffs.append(np.abs(fast - full))
    diffs = np.array(diffs)
    # 640x480 decodes at 1/4 scale, cells of exactly 5x5 decoded pixels: measured mean
    # ~0.05 and max 1 gray level out of 255 (1/8 scale would be off by up to ~20)
    assert diffs.mean() < 0.25
    assert diffs.max() <= 2


def test_integer_block_means_equal_the_float_path():
    """Cells of whole odd-sized blocks are averaged in integers: the same tiny image as
    the float area average, rounded (uniform noise, near-constant levels whose means
    sit next to a half, binary images), and the float path elsewhere (even blocks,
    fractional boxes)."""
    from tinyplaces.preprocessing.tiny import _reduce_gray

    rng = np.random.default_rng(7)
    for kx, ky in [(1, 1), (3, 3), (5, 5), (7, 7), (3, 5), (5, 1), (15, 17), (2, 2), (4, 3)]:
        for trial in range(12):
            h, w = 24 * ky + int(rng.integers(0, 3)), 32 * kx + int(rng.integers(0, 3))
            g = [rng.integers(0, 256, (h, w)),
                 np.full((h, w), rng.integers(0, 255)) + (rng.random((h, w)) < 0.5),
                 255 * (rng.random((h, w)) < 0.5)][trial % 3].astype(np.uint8)
            x0, y0 = int(rng.integers(0, w - 32 * kx + 1)), int(rng.integers(0, h - 24 * ky + 1))
            box = (float(x0), float(y0), 32.0 * kx, 24.0 * ky)
            ref = np.clip(np.rint(tiny_from_array(g, box)), 0, 255).astype(np.uint8)
            np.testing.assert_array_equal(_reduce_gray(g, box), ref, err_msg=f"{kx}x{ky}")
    g = rng.integers(0, 256, (120, 161)).astype(np.uint8)
    box = (0.5, 0.0, 160.0, 120.0)  # fractional: the float path
    ref = np.clip(np.rint(tiny_from_array(g, box)), 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(_reduce_gray(g, box), ref)


def test_frames_averaged_in_batches_equal_one_at_a_time(tmp_path, monkeypatch):
    """The block means of a chunk's frames are taken in batches (``_BlockBatch``): each
    frame lands at its own position, equal to the float area mean of its box, whatever
    the mix of plans and shapes, the flushes (by count and by bytes: the memory held
    stays under the bound) and the frames that fail or take the float path between
    them; a reduction that fails is an error of each of its frames."""
    from PIL import Image

    from tinyplaces.preprocessing import tiny as tiny_module
    from tinyplaces.preprocessing.tiny import (
        _DEFERRED,
        _BlockBatch,
        _reduce_gray,
        tiny_chunk,
        tiny_image,
    )

    rng = np.random.default_rng(3)
    frames, boxes = [], []
    for k in range(40):
        kx, ky = [(5, 5), (3, 3), (1, 1), (5, 5)][k % 4]
        h, w = 24 * ky + k % 3, 32 * kx + k % 2
        frames.append(rng.integers(0, 256, (h, w)).astype(np.uint8))
        boxes.append((float(k % 2), float(k % 3), 32.0 * kx, 24.0 * ky))
    for h, w in ((120, 160), (125, 165), (121, 170)):          # one plan, three shapes
        frames.append(rng.integers(0, 256, (h, w)).astype(np.uint8))
        boxes.append((0.0, 0.0, 160.0, 120.0))
    frames.append(rng.integers(0, 256, (120, 161)).astype(np.uint8))
    boxes.append((0.5, 0.0, 160.0, 120.0))                    # fractional: not batched

    def run(size, max_bytes):
        out = np.zeros((len(frames), 24, 32), np.uint8)
        batch = _BlockBatch(out, size=size, max_bytes=max_bytes)
        deferred, held = 0, 0
        for i, (g, box) in enumerate(zip(frames, boxes, strict=True)):
            batch.position = i
            tiny = _reduce_gray(g, box, batch)
            held = max(held, batch._held)
            if tiny is _DEFERRED:
                deferred += 1
            else:
                out[i] = tiny
        batch.flush()
        return out, batch, deferred, held

    for size, max_bytes in ((64, 16 << 20), (3, 16 << 20), (64, 50_000), (64, 1_000)):
        out, batch, deferred, held = run(size, max_bytes)
        assert deferred == 43 and batch.errors == [] and batch._held == 0
        assert held < max(max_bytes, 24 * 5 * 32 * 5)        # at most one frame over
        for i, (g, box) in enumerate(zip(frames, boxes, strict=True)):
            ref = np.clip(np.rint(tiny_from_array(g, box)), 0, 255).astype(np.uint8)
            np.testing.assert_array_equal(out[i], ref, err_msg=f"{i}")
    # through files: JPEGs of two sizes, a PNG, a broken file and a missing one between
    items = []
    for k in range(14):
        size = [(640, 480), (320, 240), (800, 600)][k % 3]
        path = tmp_path / f"{k}.{'png' if k == 5 else 'jpeg'}"
        Image.fromarray(rng.integers(0, 256, (size[1], size[0], 3)).astype(np.uint8)).save(path)
        items.append((str(path), ""))
    (tmp_path / "broken.jpeg").write_bytes(b"\xff\xd8\xff not a jpeg")
    items[3:3] = [(str(tmp_path / "broken.jpeg"), ""), (str(tmp_path / "missing.jpeg"), "")]
    images, errors = tiny_chunk(items)
    assert [i for i, _ in errors] == [3, 4]
    for i, (path, _) in enumerate(items):
        if i not in (3, 4):
            np.testing.assert_array_equal(images[i], tiny_image(path), err_msg=path)
        else:
            assert (images[i] == 0).all()
    # a reduction that fails (here: of more than one frame) leaves no frame unreported
    real = tiny_module._reduce_blocks

    def failing(cells, plan):
        if len(cells) > 1:
            raise MemoryError("no room for the batch")
        return real(cells, plan)

    monkeypatch.setattr(tiny_module, "_reduce_blocks", failing)
    out, batch, deferred, _ = run(4, 16 << 20)
    lost = sorted(i for i, _ in batch.errors)
    assert lost and all("MemoryError: no room for the batch" in r for _, r in batch.errors)
    assert all((out[i] == 0).all() for i in lost)
    assert len(lost) + sum(out[i].any() for i in range(len(frames))) == len(frames)
    images, errors = tiny_chunk(items)                     # and tiny_chunk says so
    bad = {i for i, _ in errors}
    assert len(bad) == len(errors) and {3, 4} < bad
    monkeypatch.undo()
    for i, (path, _) in enumerate(items):                  # the others are right
        if i in bad:
            assert (images[i] == 0).all()
        else:
            np.testing.assert_array_equal(images[i], tiny_image(path), err_msg=path)


def test_jpeg_scale_keeps_cells_aligned():
    from tinyplaces.preprocessing.tiny import jpeg_scale

    assert jpeg_scale(640, 480, crop_box(640, 480)) == 4
    assert jpeg_scale(256, 256, crop_box(256, 256)) == 8
    assert jpeg_scale(1280, 960, crop_box(1280, 960)) == 8
    assert jpeg_scale(800, 480, crop_box(800, 480)) == 4
    assert jpeg_scale(645, 480, crop_box(645, 480)) == 4  # no alignment: >= 4 px per cell
    assert jpeg_scale(64, 48, crop_box(64, 48)) == 2
    assert jpeg_scale(100, 75, crop_box(100, 75)) == 1
    assert jpeg_scale(40, 30, crop_box(40, 30)) == 1


def test_fast_path_on_odd_sizes_stays_close():
    for size in [(645, 481), (800, 480), (256, 256), (100, 75)]:
        for data in _photo_jpegs(2, size=size):
            fast = tiny_image(data, fast=True).astype(int)
            full = tiny_image(data, fast=False).astype(int)
            assert np.abs(fast - full).mean() < 1.0, size
            assert np.abs(fast - full).max() <= 12, size


def test_other_formats_and_modes(tmp_path):
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 256, (48, 64, 3)).astype(np.uint8)
    im = Image.fromarray(rgb)
    expected = np.clip(np.rint(tiny_from_array(np.asarray(im.convert("L")))), 0, 255)
    for name, img in [("a.png", im), ("b.png", im.convert("RGBA")), ("c.bmp", im)]:
        img.save(tmp_path / name)
        assert np.array_equal(tiny_image(tmp_path / name), expected), name
    Image.fromarray(rgb[..., 0]).save(tmp_path / "g.jpg", quality=95)  # gray JPEG
    g = tiny_image(tmp_path / "g.jpg").astype(int)
    assert np.abs(g - tiny_from_array(rgb[..., 0])).max() <= 3


def _frames(tmp_path, n=5):
    paths = []
    for i, data in enumerate(_photo_jpegs(n, size=(64, 48))):
        p = tmp_path / f"{i}.jpeg"
        p.write_bytes(data)
        paths.append(p)
    return paths


def test_tiny_images_order_and_parallel(tmp_path):
    paths = _frames(tmp_path, 6)
    one = np.stack([tiny_image(p) for p in paths])
    items = [(str(p), "") for p in paths] * 3
    for n_jobs, backend in [(1, "threads"), (2, "threads"), (2, "processes")]:
        imgs, errors = tiny_images(items, n_jobs=n_jobs, backend=backend, chunk_size=4)
        assert errors == []
        assert np.array_equal(imgs, np.concatenate([one] * 3))


def test_tiny_images_gives_every_worker_four_tasks(tmp_path, monkeypatch):
    from tinyplaces.preprocessing import tiny

    paths = _frames(tmp_path, 5)
    items = [(str(p), "") for p in paths] * 8  # 40 frames
    sizes = []
    real = tiny.tiny_chunk

    def spy(chunk, fast=True):
        sizes.append(len(chunk))
        return real(chunk, fast)

    monkeypatch.setattr(tiny, "tiny_chunk", spy)
    imgs, _ = tiny_images(items, n_jobs=2, chunk_size=256)
    assert sorted(sizes) == [5] * 8  # 40 frames, 2 workers: 8 tasks, not 1 of 40
    sizes.clear()
    assert np.array_equal(tiny_images(items, n_jobs=1, chunk_size=256)[0], imgs)
    assert sizes == [40]  # one worker: chunk_size as given
    sizes.clear()
    tiny_images(items, n_jobs=2, chunk_size=3)
    assert max(sizes) == 3 and sum(sizes) == 40  # never above chunk_size


def test_transformer_inputs(tmp_path):
    paths = _frames(tmp_path, 3)
    t = TinyImages()
    X = t.fit_transform([str(p) for p in paths])
    assert X.shape == (3, 768) and X.dtype == np.float32
    assert 0 <= X.min() and X.max() <= 1
    ref = np.stack([tiny_image(p) for p in paths]).reshape(3, -1) / np.float32(255)
    assert np.array_equal(X, ref)
    idx = FrameIndex({"source": [str(p) for p in paths], "label": ["a", "b", "c"]})
    assert np.array_equal(t.transform(idx), X)
    assert np.array_equal(t.transform(paths), X)  # Path objects
    tiny = (X * 255).round().astype(np.uint8)
    assert np.array_equal(t.transform(tiny.reshape(3, 24, 32)), X)
    assert np.array_equal(t.transform(X), X)
    assert t.transform(X.astype(np.float64)).dtype == np.float32
    with pytest.raises(ValueError, match=r"must lie in \[0, 1\]"):
        t.transform(X * 2)
    with pytest.raises(ValueError, match="shape"):
        t.transform(np.zeros((2, 10), np.uint8))
    with pytest.raises(ValueError, match="not one path"):
        t.transform(str(paths[0]))
    with pytest.raises(ValueError, match="uint8"):
        t.transform(np.zeros((2, 768), np.int64))
    assert clone(t).get_params() == t.get_params()
    with pytest.raises(ValueError, match="on_error"):
        TinyImages(on_error="ignore").fit()


def test_transform_checks_parameters_changed_after_a_valid_call(tmp_path):
    """transform checks the parameters once per set of values, not once for ever: a
    value set after a valid call is refused, even one equal to a valid one (1 == True)."""
    paths = [str(p) for p in _frames(tmp_path, 1)]
    t = TinyImages()
    t.transform(paths)
    for bad, name in (({"on_error": "ignore"}, "on_error"), ({"fast": 1}, "fast"),
                      ({"n_jobs": 1.0}, "n_jobs")):
        t.set_params(**bad)
        with pytest.raises(ValueError, match=name):
            t.transform(paths)
        t.set_params(on_error="raise", fast=True, n_jobs=None)
        t.transform(paths)


def test_corrupt_frames_raise_or_skip(tmp_path):
    paths = _frames(tmp_path, 3)
    data = paths[1].read_bytes()
    paths[1].write_bytes(data[: len(data) // 2])  # truncated JPEG
    garbage = tmp_path / "garbage.jpeg"
    garbage.write_bytes(b"\xff\xd8 not a jpeg at all")
    missing = tmp_path / "missing.jpeg"
    items = [paths[0], paths[1], garbage, paths[2], missing]
    with pytest.raises(ValueError, match=r"Cannot make a tiny image of .*1\.jpeg.*2 more frames"):
        TinyImages().transform(items)
    t = TinyImages(on_error="skip")
    with pytest.warns(FrameSkippedWarning) as rec:
        X = t.transform(items)
    assert len(rec) == 3 and "garbage.jpeg: cannot decode" in str(rec[1].message)
    assert X.shape == (2, 768)
    assert [s["position"] for s in t.skipped_] == [1, 2, 4]
    assert "truncated" in t.skipped_[0]["reason"].lower()  # PIL words it two ways
    assert t.skipped_[2]["reason"].startswith("cannot read: FileNotFoundError")
    good = TinyImages().transform([paths[0], paths[2]])
    assert np.array_equal(X, good)
    assert Path(t.skipped_[1]["source"]) == garbage


def test_frames_smaller_than_a_tiny_image_are_no_frames(tmp_path):
    """A 4000 x 3 image was reduced from its 4 x 3 centre (each tiny pixel an eighth of
    a pixel) and answered a room; a 1 x 1 image too. Under 32 x 24 pixels of 4:3 centre
    a file is skipped with the reason, an array refused; 32 x 24 itself is a frame."""
    rng = np.random.default_rng(0)
    sizes = {"wide.png": (4000, 3), "one.png": (1, 1), "ok.png": (32, 24),
             "tall.png": (20, 600)}
    for name, (w, h) in sizes.items():
        Image.fromarray(rng.integers(0, 256, (h, w)).astype(np.uint8)).save(tmp_path / name)
    t = TinyImages(on_error="skip")
    with pytest.warns(FrameSkippedWarning, match="smaller than a 32 x 24 tiny image"):
        X = t.transform([str(tmp_path / n) for n in sizes])
    assert X.shape == (1, 768) and [s["position"] for s in t.skipped_] == [0, 1, 3]
    assert t.skipped_[0]["reason"].startswith("the image is 4000 x 3 pixels: its centred "
                                              "4:3 part (4 x 3)")
    with pytest.raises(ValueError, match=r"20 x 600 pixels: its centred 4:3 part \(20 x 15"):
        TinyImages().transform([np.zeros((600, 20), np.uint8)])


# -- bit depth: 16-bit, "I" and "F" images are scaled, not clipped at 255 ----------------


def _gray_frames(n=3, size=(640, 480)):
    """8-bit gray frames (h, w): decoded photographs (or synthetic scenes), then noise."""
    frames = [np.asarray(Image.open(io.BytesIO(d)).convert("L")) for d in _photo_jpegs(n, size)]
    rng = np.random.default_rng(4)
    return frames + [rng.integers(0, 256, (size[1], size[0])).astype(np.uint8)]


def test_16_bit_images_give_the_tiny_image_of_their_8_bit_version(tmp_path):
    for k, gray in enumerate(_gray_frames()):
        Image.fromarray(gray).save(tmp_path / f"{k}-8.png")
        wide = gray.astype(np.uint16) * 257  # the 16-bit copy: 0..255 -> 0..65535
        assert wide.max() > 255  # convert("L") would clip these to white
        im16 = Image.fromarray(wide)
        im16.save(tmp_path / f"{k}-16.png")
        im16.save(tmp_path / f"{k}-16.tif")
        im16.convert("I").save(tmp_path / f"{k}-I.tif")  # 32-bit integer container
        Image.fromarray(gray.astype(np.float32) / 255).save(tmp_path / f"{k}-F.tif")
        header = f"P5\n{gray.shape[1]} {gray.shape[0]}\n65535\n".encode()
        (tmp_path / f"{k}-16.pgm").write_bytes(header + wide.astype(">u2").tobytes())
        ref = tiny_image(tmp_path / f"{k}-8.png").astype(int)
        assert ref.min() < 200  # a photograph, not a white page
        for name, mode in [("16.png", "I;16"), ("16.tif", "I;16"), ("I.tif", "I"),
                           ("F.tif", "F"), ("16.pgm", "I")]:
            path = tmp_path / f"{k}-{name}"
            assert Image.open(path).mode == mode, name
            diff = np.abs(tiny_image(path).astype(int) - ref)
            assert diff.max() <= 1, name  # within one gray level (1/255)
            assert diff.mean() < 0.05, name
    # the public path: same rows within 1/255
    t = TinyImages()
    X8 = t.transform([tmp_path / f"{k}-8.png" for k in range(4)])
    X16 = t.transform([tmp_path / f"{k}-16.png" for k in range(4)])
    assert np.abs(X16 - X8).max() <= 1 / 255 + 1e-6


def test_16_bit_levels_that_are_no_8_bit_copy():
    rng = np.random.default_rng(5)
    wide = rng.integers(0, 65536, (48, 64)).astype(np.uint16)
    wide[:24] //= 300  # a dark half: values < 256 stay dark, not read as 8-bit
    buf = io.BytesIO()
    Image.fromarray(wide).save(buf, "PNG")
    exact = _oracle(wide / 257.0, 2)  # area mean in 8-bit units, unrounded
    got = tiny_image(buf.getvalue())
    assert np.abs(got - exact).max() <= 0.5 + 1e-2
    assert got[:12].max() <= 1 and got[12:].mean() > 100


@pytest.mark.parametrize("values, mode, problem", [
    (np.full((48, 64), 200.0, np.float32), "F", r"\[200, 200\]"),
    (np.full((48, 64), -0.5, np.float32), "F", r"\[-0.5, -0.5\]"),
    (np.full((48, 64), np.nan, np.float32), "F", "NaN"),
    (np.full((48, 64), 70000, np.int32), "I", r"\[70000, 70000\]"),
    (np.full((48, 64), -1, np.int32), "I", r"\[-1, -1\]"),
])
def test_high_bit_depth_without_a_known_white_raises(tmp_path, values, mode, problem):
    path = tmp_path / "deep.tif"
    Image.fromarray(values).save(path)
    assert Image.open(path).mode == mode
    with pytest.raises(ValueError, match=rf"deep\.tif: .*mode '{mode}'.*{problem}"):
        tiny_image(path)
    with pytest.raises(ValueError, match=rf"Cannot make a tiny image of .*deep\.tif.*'{mode}'"):
        TinyImages().transform([path])
    t = TinyImages(on_error="skip")
    with pytest.warns(FrameSkippedWarning):
        assert t.transform([path]).shape == (0, 768)
    assert f"mode '{mode}'" in t.skipped_[0]["reason"]


# -- decoded frames given as arrays ------------------------------------------------------


def _colour_frames():
    """Decoded frames of several sizes and layouts, as a camera driver hands them."""
    rgb = [np.asarray(Image.open(io.BytesIO(d)).convert("RGB")) for d in _photo_jpegs(2)]
    rng = np.random.default_rng(6)
    return [
        rgb[0],                                                        # (480, 640, 3)
        np.asarray(Image.fromarray(rgb[1]).convert("L")),              # (480, 640)
        rng.integers(0, 256, (481, 645, 4)).astype(np.uint8),          # RGBA, odd crop
        rng.integers(0, 256, (256, 256, 3)).astype(np.uint8),          # square
        rng.integers(0, 256, (48, 64, 1)).astype(np.uint8),            # gray with an axis
        rng.integers(0, 256, (30, 40)).astype(np.uint8),               # smaller than 4x
    ]


def _saved_png(frame, path):
    Image.fromarray(frame[..., 0] if frame.ndim == 3 and frame.shape[2] == 1 else frame).save(path)
    return path


def test_frames_as_arrays_equal_their_lossless_files(tmp_path):
    frames = _colour_frames()
    copies = [f.copy() for f in frames]
    paths = [_saved_png(f, tmp_path / f"{i}.png") for i, f in enumerate(frames)]
    t = TinyImages()
    X = t.transform(frames)
    assert X.shape == (len(frames), 768) and X.dtype == np.float32
    assert np.array_equal(X, t.transform(paths))  # exactly, the same full-decode path
    assert all(np.array_equal(a, b) for a, b in zip(frames, copies, strict=True))  # unchanged
    from tinyplaces.preprocessing.tiny import tiny_frame

    for frame, path in zip(frames, paths, strict=True):
        assert np.array_equal(tiny_frame(frame), tiny_image(path))
    # stacked frames (n, H, W, C) and (n, H, W) give the rows of the list
    assert np.array_equal(t.transform(np.stack([frames[0]] * 2)), X[[0, 0]])
    # ((3, H, W) and (4, H, W) are refused as ambiguous with channels-first, see below)
    assert np.array_equal(t.transform(np.stack([frames[1]] * 5)), X[[1] * 5])
    assert np.array_equal(t.transform(frames[0][None]), X[:1])


def test_decoded_jpeg_frames_equal_the_file_full_decode(tmp_path):
    # the robot's case: np.asarray(Image.open(f)) of a camera's JPEG, at 640x480 and 320x240
    path = tmp_path / "f.jpg"
    for size in [(640, 480), (320, 240)]:
        for data in _photo_jpegs(2, size=size):
            path.write_bytes(data)
            frame = np.asarray(Image.open(path))  # (h, w, 3) uint8
            got = TinyImages().transform([frame])
            assert np.array_equal(got, TinyImages(fast=False).transform([path]))
            fast = TinyImages().transform([path])
            assert np.abs(got - fast).max() <= 2 / 255 + 1e-6  # the draft decode's bound


def test_float_frames_are_their_8_bit_levels(tmp_path):
    frames = _colour_frames()[:4]
    ref = TinyImages().transform(frames)
    for dtype in (np.float32, np.float64):
        assert np.array_equal(TinyImages().transform([f.astype(dtype) / 255 for f in frames]),
                              ref)
    rng = np.random.default_rng(7)
    x = rng.random((60, 80, 3))  # any fractions: like the PNG of rint(255 x)
    png = _saved_png(np.rint(x * 255).astype(np.uint8), tmp_path / "x.png")
    assert np.array_equal(TinyImages().transform([x]), TinyImages().transform([png]))


def test_tiny_arrays_stay_tiny():
    rng = np.random.default_rng(8)
    T = rng.random((3, 24, 32)).astype(np.float32)
    t = TinyImages()
    # floats pass through unrounded, as a stack or as a list of (24, 32) or (768,) images
    assert np.array_equal(t.transform(T), T.reshape(3, 768))
    assert np.array_equal(t.transform(list(T)), T.reshape(3, 768))
    assert np.array_equal(t.transform(list(T.reshape(3, 768))), T.reshape(3, 768))
    assert np.array_equal(t.transform(T.tolist()), T.reshape(3, 768))  # nested lists
    U = (T * 255).round().astype(np.uint8)
    assert np.array_equal(t.transform(U), U.reshape(3, 768) / np.float32(255))
    # a 32x24 colour or channel-axis stack is frames: the same levels, reduced (identity)
    assert np.array_equal(t.transform(U[..., None]), t.transform(U))
    assert np.array_equal(t.transform(np.repeat(U[..., None], 3, -1)), t.transform(U))


@pytest.mark.parametrize("X, match", [
    (np.zeros((480, 640), np.uint8), r"shape \(480, 640\)\. One \(H, W\) gray frame"),
    (np.zeros((480, 640, 3), np.uint8), r"\(480, 640, 3\) would be 480 gray frames"),
    (np.zeros((2, 480, 640, 2), np.uint8), r"\(480, 640, 2\).*C = 1 \(gray\), 3"),
    ([np.zeros((480, 640, 5), np.uint8)], r"frame 0 of the list \(shape \(480, 640, 5\)"),
    ([np.zeros((48, 64)), np.zeros((2, 48, 64, 3))], r"frame 1 .*\(2, 48, 64, 3\).*must be"),
    (np.zeros((1, 2, 48, 64, 3)), r"shape \(1, 2, 48, 64, 3\)"),
    ([np.full((48, 64), np.nan)], r"\(48, 64\), dtype float64\): .*NaN"),
    ([np.full((48, 64, 3), 1.5, np.float32)], r"must lie in \[0, 1\]; got values in \[1.5"),
    ([np.full((48, 64), -0.1)], r"\[-0.1, -0.1\]"),
    ([np.zeros((0, 64), np.uint8)], r"\(0, 64\).*empty"),
    (np.zeros((2, 48, 64), np.uint16), r"dtype uint16\): frames must be uint8"),
    ([np.zeros((48, 64), bool)], r"dtype bool\): frames must be uint8"),
    (np.zeros((2, 48, 64), bool), "numeric; got dtype bool"),
])
def test_bad_frames_raise_naming_the_problem(X, match):
    for on_error in ("raise", "skip"):  # on_error is for files, not for bad arrays
        with pytest.raises(ValueError, match=match):
            TinyImages(on_error=on_error).transform(X)


def test_paths_and_arrays_do_not_mix(tmp_path):
    paths = _frames(tmp_path, 2)
    frame = np.zeros((48, 64), np.uint8)
    with pytest.raises(ValueError, match=r"not both: item 0 is a path and item 1 an array"):
        TinyImages().transform([paths[0], frame, paths[1]])
    with pytest.raises(ValueError, match=r"not both: item 1 is a path and item 0 an array"):
        TinyImages().transform([frame, (str(paths[0]), "")])
    # what the message advises
    both = np.concatenate([TinyImages().transform(paths), TinyImages().transform([frame])])
    assert both.shape == (3, 768)


def test_empty_inputs_and_skipped_reset(tmp_path):
    t = TinyImages(on_error="skip")
    assert t.transform([]).shape == (0, 768)
    assert t.transform(np.zeros((0, 480, 640), np.uint8)).shape == (0, 768)
    with pytest.warns(FrameSkippedWarning):
        t.transform([tmp_path / "missing.png"])
    assert len(t.skipped_) == 1
    t.transform([np.zeros((48, 64), np.uint8)])
    assert t.skipped_ == []  # the array call left nothing out


def test_decode_errors_name_no_memory_address(tmp_path):
    from tinyplaces.preprocessing.tiny import tiny_chunk

    f = tmp_path / "x.jpg"
    f.write_bytes(b"garbage")
    ((pos, reason),) = tiny_chunk([(str(f), "")])[1]
    assert pos == 0 and reason.startswith("cannot decode: UnidentifiedImageError")
    assert "0x" not in reason and "BytesIO" not in reason


def test_ambiguous_arrays_are_refused_with_both_readings():
    t = TinyImages()
    rng = np.random.default_rng(9)
    # a 768x576 camera frame, gray uint8: 576 tiny images or one frame -> refused
    frame = rng.integers(0, 256, (576, 768)).astype(np.uint8)
    for X in (frame, np.zeros((576, 768), np.uint8), np.zeros((2, 768), np.uint8)):
        with pytest.raises(ValueError, match=r"ambiguous: \d+ flat tiny images, or one gray "
                                             r"frame 768 pixels wide.*reshape.*\[frame\]"):
            t.transform(X)
    # each advised form gives its reading
    one = t.transform([frame])
    assert one.shape == (1, 768)
    assert np.array_equal(t.transform(frame[None]), one)
    tiny = frame[:3]  # three flat uint8 tiny images
    assert np.array_equal(t.transform(tiny.reshape(-1, 24, 32)), tiny / np.float32(255))
    assert np.allclose(t.transform(tiny / 255), tiny / np.float32(255))
    # channels-first colour frame (3, H, W): 3 gray frames or one RGB frame -> refused
    rgb = rng.integers(0, 256, (48, 64, 3)).astype(np.uint8)
    chw = np.ascontiguousarray(rgb.transpose(2, 0, 1))
    for X in (chw, np.concatenate([chw, chw[:1]])):  # (3, H, W), (4, H, W)
        with pytest.raises(ValueError, match=r"ambiguous: [34] gray frames, or one "
                                             r"channels-first.*transpose\(1, 2, 0\)"):
            t.transform(X)
    assert np.array_equal(t.transform([chw.transpose(1, 2, 0)]), t.transform([rgb]))
    assert t.transform(list(chw)).shape == (3, 768)
    assert np.array_equal(t.transform(chw[..., None]), t.transform(list(chw)))
    # channels-first stacks and list items say which transpose makes them frames
    with pytest.raises(ValueError, match=r"channels-first \(n, C, H, W\).*transpose\(0, 2, 3"):
        t.transform(np.stack([chw] * 2))
    with pytest.raises(ValueError, match=r"channels-first \(C, H, W\).*transpose\(1, 2, 0\)"):
        t.transform([chw])
    # unambiguous shapes are unchanged: float (n, 768) and (n, 24, 32) are tiny images,
    # one gray frame batched (1, H, W), 2 or 5+ gray frames (n, H, W)
    assert t.transform(np.zeros((576, 768), np.float32)).shape == (576, 768)
    assert t.transform(np.zeros((3, 24, 32), np.uint8)).shape == (3, 768)
    assert t.transform(np.zeros((2, 48, 64), np.uint8)).shape == (2, 768)
    assert t.transform(np.zeros((5, 48, 64), np.uint8)).shape == (5, 768)


def test_sparse_input_is_refused_by_name_and_array_likes_are_arrays():
    from scipy import sparse

    T = np.random.default_rng(0).random((3, 768)).astype(np.float32)
    with pytest.raises(ValueError, match="sparse input is not supported"):
        TinyImages().transform(sparse.csr_matrix(T))

    class ArrayLike:   # only __array__, as scikit-learn's _NotAnArray
        def __array__(self, dtype=None, copy=None):
            return T

    np.testing.assert_array_equal(TinyImages().transform(ArrayLike()), T)


def test_one_frame_shortcuts_are_the_general_routes(tmp_path):
    """TinyImages.transform of uint8 tiny images and of one file, which skip its dispatch
    (a robot's frame): the same as the general routes (a list of the arrays; the file
    among others, averaged in a batch), errors and skips as those make them, the
    parameters checked, and arrays of other classes left to the general route."""
    rng = np.random.default_rng(0)
    u8 = rng.integers(0, 256, (5, 24, 32), dtype=np.uint8)
    step = TinyImages()
    np.testing.assert_array_equal(step.transform(u8), step.transform(list(u8)))
    frame = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    for name in ("frame.jpeg", "frame.png"):
        Image.fromarray(frame).save(tmp_path / name)
        for path in (str(tmp_path / name), tmp_path / name):
            np.testing.assert_array_equal(step.transform([path]),
                                          step.transform([path, path])[:1])
    (tmp_path / "bad.jpeg").write_bytes(b"\xff\xd8 not a JPEG")
    with pytest.raises(ValueError, match="bad.jpeg"):
        step.transform([str(tmp_path / "bad.jpeg")])
    with pytest.raises(ValueError, match="missing.jpeg"):
        step.transform([str(tmp_path / "missing.jpeg")])
    step.on_error = "skip"
    with pytest.warns(UserWarning, match="bad.jpeg"):
        assert step.transform([str(tmp_path / "bad.jpeg")]).shape == (0, 768)
    assert [r["source"] for r in step.skipped_] == [str(tmp_path / "bad.jpeg")]
    step.transform([str(tmp_path / "frame.jpeg")])
    assert step.skipped_ == []
    with pytest.warns(UserWarning, match="bad.jpeg"):
        step.transform([str(tmp_path / "bad.jpeg")])
    step.transform(u8)
    assert step.skipped_ == []
    # a masked array takes the general route, which reads its data as a plain array
    # (the shortcut would keep the mask, and a recognizer answered wrongly: review)
    masked = np.ma.masked_array(u8[:1], mask=u8[:1] > 128)
    got = step.transform(masked)
    assert type(got) is np.ndarray
    np.testing.assert_array_equal(got, step.transform(np.asarray(masked)))
    step.on_error = "bogus"                            # the parameters are checked
    with pytest.raises(ValueError, match="on_error"):
        step.transform(u8)
    with pytest.raises(ValueError, match="on_error"):
        step.transform([str(tmp_path / "frame.jpeg")])
