"""``TinyImages``: the scikit-learn step from frames (files, tar members, a frame index,
decoded frames as arrays, or tiny arrays) to flat (n, 768) float32 tiny images in [0, 1].

Arrays are told apart by shape, so that ``(n, 24, 32)`` always means tiny images:

    (n, 24, 32), float (n, 768), or a list of (24, 32) / (768,)  ->  tiny images, as they are
    (n, H, W), (n, H, W, C), or a list of (H, W) / (H, W, C)     ->  full frames, reduced

Shapes that two readings share are refused with a message giving both unambiguous
forms, never guessed:

- uint8 ``(n, 768)``: n flat tiny images, or one gray frame 768 pixels wide (768x576 is
  a standard camera size). Floats ``(n, 768)`` stay tiny images: the scikit-learn form,
  what :class:`TinyImages` and ``TinyStore.X`` return, so pipelines compose (a float
  gray frame of width 768 must come in a list or with a batch axis).
- ``(3, H, W)`` and ``(4, H, W)``: 3 or 4 gray frames, or one channels-first colour
  frame (PyTorch's layout).
- ``(n, H, W)`` narrower than 5 pixels: gray frames, or one colour frame ``(H, W, C)``.

Channels-first stacks ``(n, C, H, W)`` are refused naming the transpose that makes them
``(n, H, W, C)``. A list holds paths or arrays, never both.
"""

import os

import numpy as np
from scipy import sparse
from sklearn.base import BaseEstimator, TransformerMixin, _fit_context

from tinyplaces._validation import Integral, StrOptions
from tinyplaces.datasets import FrameIndex
from tinyplaces.datasets._sources import warn_skipped
from tinyplaces.exceptions import InputError
from tinyplaces.preprocessing.tiny import HEIGHT, WIDTH, _tiny_images, tiny_chunk, tiny_frame

__all__ = ["TinyImages", "as_locations"]

N_PIXELS = HEIGHT * WIDTH
_ACCEPTED = ("a FrameIndex, a sequence of image paths or of (tar path, member) pairs, "
             f"tiny images (n, {HEIGHT}, {WIDTH}) or (n, {N_PIXELS}), or frames (a list of "
             "(H, W) or (H, W, C) arrays, or one (n, H, W) or (n, H, W, C) array)")


def as_locations(X):
    """``(source, member)`` pairs from a FrameIndex, or a list of paths / pairs; None
    when ``X`` holds arrays (tiny images or frames). A list that mixes paths and arrays
    raises ``ValueError``: the two fail differently (``on_error="skip"`` leaves out
    unreadable files, a bad array always raises), so their rows would not line up."""
    if isinstance(X, FrameIndex):
        return X.locations()
    if isinstance(X, (str, bytes, os.PathLike)):
        raise InputError("TinyImages takes a sequence of image paths, not one path: "
                         f"wrap it in a list ([{X!r}]).")
    if isinstance(X, np.ndarray) and X.dtype.kind in "biuf":
        return None
    try:
        items = list(X)
    except TypeError:
        raise InputError(f"TinyImages takes {_ACCEPTED}; got {type(X).__name__}.") from None
    out = []
    first = {}  # "path" / "array" -> position of the first such item
    for i, item in enumerate(items):
        if isinstance(item, (str, os.PathLike)):
            out.append((os.fspath(item), ""))
            first.setdefault("path", i)
        elif isinstance(item, tuple) and len(item) == 2:
            out.append((os.fspath(item[0]), str(item[1])))
            first.setdefault("path", i)
        elif isinstance(item, (np.ndarray, list, int, float, np.number)):
            first.setdefault("array", i)  # numbers: an array given as nested lists
        else:
            raise InputError(f"TinyImages cannot read {item!r}: expected a path, a "
                             "(tar path, member) pair or an array.")
    if "array" not in first:
        return out
    if "path" in first:
        raise InputError(f"TinyImages takes a list of image paths or a list of arrays, not "
                         f"both: item {first['path']} is a path and item {first['array']} "
                         "an array. Transform them separately and join the rows with "
                         "np.concatenate.")
    return None


_CHANNELS = (1, 3, 4)  # gray, RGB, RGBA


def _is_tiny_shape(shape):
    return shape in ((HEIGHT, WIDTH), (N_PIXELS,))


def _from_arrays(X):
    """Arrays (see the module notes) -> (n, 768) float32 in [0, 1]."""
    if not (isinstance(X, np.ndarray) and X.dtype.kind in "biuf"):  # a list of arrays
        items = [np.asarray(x) for x in X]
        # frames, unless every item is tiny (then their stack is tiny images) or all are
        # rows of numbers (nested lists: one array, checked below)
        if any(a.ndim >= 2 for a in items) and not all(_is_tiny_shape(a.shape)
                                                       for a in items):
            return _from_frames(items, "frame {} of the list")
    arr = np.asarray(X)
    if arr.dtype.kind not in "biuf" or arr.dtype.kind == "b":
        raise InputError(f"Tiny images and frames must be numeric; got dtype {arr.dtype}.")
    if arr.ndim == 3 and arr.shape[1:] == (HEIGHT, WIDTH):
        return _from_tiny(arr.reshape(len(arr), N_PIXELS))
    if arr.ndim == 2 and arr.shape[1] == N_PIXELS:
        if arr.dtype != np.uint8:  # floats: tiny images; other integers: refused there
            return _from_tiny(arr)
        raise InputError(
            f"A uint8 array of shape {arr.shape} is ambiguous: {arr.shape[0]} flat tiny "
            f"images, or one gray frame {N_PIXELS} pixels wide and {arr.shape[0]} high. "
            f"Pass tiny images as (n, {HEIGHT}, {WIDTH}) (X.reshape(-1, {HEIGHT}, {WIDTH})) "
            "or as floats in [0, 1] (X / 255); pass a frame in a list ([frame]) or with the "
            "batch axis (frame[None]).")
    if arr.ndim == 3 and arr.shape[2] <= 4:
        raise InputError(f"An array of shape {arr.shape} would be {arr.shape[0]} gray frames "
                         f"{arr.shape[2]} pixels wide; if it is one (H, W, C) frame, "
                         "wrap it in a list ([frame]) or add the batch axis (frame[None]).")
    if arr.ndim == 3 and arr.shape[0] in (3, 4):
        raise InputError(
            f"An array of shape {arr.shape} is ambiguous: {arr.shape[0]} gray frames, or "
            "one channels-first (C, H, W) colour frame. Pass gray frames as a list "
            "(list(X)) or with a channel axis (X[..., None]); pass a channels-first frame "
            "as [X.transpose(1, 2, 0)].")
    if arr.ndim == 4 and arr.shape[1] in _CHANNELS and arr.shape[3] not in _CHANNELS:
        raise InputError(
            f"An array of shape {arr.shape} looks channels-first (n, C, H, W); frames are "
            "(n, H, W, C) (C = 1, 3 or 4): pass X.transpose(0, 2, 3, 1).")
    if arr.ndim in (3, 4):
        return _from_frames(arr, f"frame {{}} of the array of shape {arr.shape}")
    hint = (" One (H, W) gray frame? Wrap it in a list ([frame]) or add the batch axis "
            "(frame[None])." if arr.ndim == 2 else "")
    raise InputError(f"TinyImages takes {_ACCEPTED}; got an array of shape {arr.shape}.{hint}")


def _from_frames(frames, name):
    """Full frames -> (n, 768) float32: each reduced by :func:`tiny_frame`, its errors
    naming it by ``name.format(position)``."""
    out = np.zeros((len(frames), HEIGHT, WIDTH), dtype=np.uint8)  # (n, 24, 32)
    for i, frame in enumerate(frames):
        out[i] = tiny_frame(frame, name=name.format(i))
    return _from_tiny(out.reshape(len(frames), N_PIXELS))


def _from_tiny(arr):
    """Tiny images (n, 768) -> float32 in [0, 1]: uint8 scaled by 1/255, floats checked."""
    if arr.dtype == np.uint8:
        return arr.astype(np.float32) / np.float32(255)
    if arr.dtype.kind in "iu":
        raise InputError(f"Integer tiny images must be uint8 (0..255); got {arr.dtype}.")
    if not np.isfinite(arr).all():
        raise InputError("Tiny images contain NaN or infinity.")
    if arr.size and (arr.min() < 0 or arr.max() > 1):
        raise InputError("Float tiny images must lie in [0, 1]; got values in "
                         f"[{arr.min():g}, {arr.max():g}] (uint8 images are scaled by "
                         "1/255).")
    return arr.astype(np.float32, copy=False)


class TinyImages(TransformerMixin, BaseEstimator):
    """Frames -> 32x24 grayscale tiny images, flat, float32 in [0, 1].

    Each frame is decoded, converted to grayscale (ITU-R 601-2 luma; images of 16 bits
    are scaled to 8-bit units, not clipped), centre-cropped to 4:3 when its aspect
    differs (the widest centred 4:3 box; a 640x480 COLD frame is kept whole; a box under
    32 x 24 pixels is no frame: a file is skipped or refused as ``on_error`` says, an
    array refused) and area-averaged to width 32 x height 24, then rounded to 8 bits like
    the tiny-image store, so frames and a store of them give identical arrays. JPEGs are decoded at
    reduced scale by libjpeg (see :mod:`tinyplaces.preprocessing.tiny`). Frames that
    are already decoded (a camera driver's arrays) are reduced exactly as the same
    frame saved as a lossless 8-bit file (PNG) would be.

    Stateless: ``fit`` only checks the parameters.

    Parameters
    ----------
    fast : bool, default=True
        JPEG reduced-scale decode; False decodes every image in full.
    n_jobs : int or None, default=None
        Decoding threads (``-1``: all cores).
    on_error : {"raise", "skip"}, default="raise"
        A frame that cannot be read or decoded: ``"raise"`` raises ``ValueError``
        naming the file (so rows stay aligned with labels); ``"skip"`` leaves it out
        with a :class:`~tinyplaces.datasets.FrameSkippedWarning` and records it in
        ``skipped_`` (then drop the same rows from your labels: ``skipped_`` gives
        their positions).
    verbose : int, default=0
        Above 0, a progress bar on long work.

    Attributes
    ----------
    skipped_ : list of dict
        After a ``transform`` with ``on_error="skip"``: ``position``, ``source``,
        ``member`` and ``reason`` of each frame left out by that call.

    References
    ----------
    A. Torralba, R. Fergus, W. T. Freeman, "80 million tiny images", IEEE PAMI 2008.
    A. Hasasneh, E. Frenoux, P. Tarroux, ICINCO 2012.

    Examples
    --------
    >>> import numpy as np
    >>> from tinyplaces.preprocessing import TinyImages
    >>> tiny = np.full((2, 24, 32), 255, dtype=np.uint8)
    >>> X = TinyImages().fit_transform(tiny)
    >>> X.shape, X.dtype, float(X.max())
    ((2, 768), dtype('float32'), 1.0)
    >>> frames = [np.full((480, 640, 3), 51, dtype=np.uint8)]  # a camera's RGB frame
    >>> X = TinyImages().fit_transform(frames)
    >>> X.shape, round(float(X.max()), 3)
    ((1, 768), 0.2)
    """

    _parameter_constraints = {
        "fast": ["boolean"],
        "n_jobs": [Integral, None],
        "on_error": [StrOptions({"raise", "skip"})],
        "verbose": ["verbose"],
    }

    def __init__(self, *, fast=True, n_jobs=None, on_error="raise", verbose=0):
        self.fast = fast
        self.n_jobs = n_jobs
        self.on_error = on_error
        self.verbose = verbose

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X=None, y=None):
        """Check the parameters; nothing is learned. Returns ``self``."""
        return self

    def transform(self, X):
        """Tiny images of ``X``.

        Parameters
        ----------
        X : FrameIndex, paths or (tar path, member) pairs, TinyStore, tiny images or frames
            Tiny images: an array (n, 24, 32), a float array (n, 768), or a list of
            (24, 32) or (768,) arrays; uint8 is scaled by 1/255, floats must lie in
            [0, 1] and pass through. Frames (decoded, full size): a list of (H, W) gray
            or (H, W, C) arrays (C = 1, 3 RGB or 4 RGBA), or one array (n, H, W) or
            (n, H, W, C) whose (H, W) is not (24, 32); uint8 0..255 or float in [0, 1]
            (rounded to 8 bits first), each reduced like its lossless 8-bit file.
            Ambiguous shapes (uint8 (n, 768), (3, H, W), see the module notes) raise
            ``ValueError`` saying how to pass each reading. A list holds paths or
            arrays, not both. Bad arrays always raise ``ValueError``, whatever
            ``on_error``, which is for frames that cannot be read or decoded.

        Returns
        -------
        ndarray of shape (n, 768), float32
            One row per frame (per readable frame with ``on_error="skip"``).
        """
        self._check_params()
        # one frame as a robot's loop hands it over, without the dispatch below (30 us a
        # frame for tiny images, 50 us for a file): tiny images as OnlineRecognizer.step
        # makes them (what _from_arrays makes of them), one file (what _tiny_images does
        # with one, which a file it cannot read goes on to, to be reported or skipped)
        if type(X) is np.ndarray and X.dtype == np.uint8 and X.shape[1:] == (HEIGHT, WIDTH):
            self.skipped_ = []
            return _from_tiny(X.reshape(len(X), N_PIXELS))
        if type(X) is list and len(X) == 1 and isinstance(X[0], (str, os.PathLike)):
            images, errors = tiny_chunk([(os.fspath(X[0]), "")], self.fast)
            if not errors:
                self.skipped_ = []
                return _from_tiny(images.reshape(1, N_PIXELS))
        if hasattr(X, "images") and hasattr(X, "index"):  # a TinyStore
            X = X.images
        if sparse.issparse(X):
            raise InputError(f"TinyImages takes dense images: sparse input is not supported;"
                             f" got a {type(X).__name__} (X.toarray() makes it dense).")
        if not isinstance(X, (np.ndarray, list, tuple)) and hasattr(X, "__array__"):
            X = np.asarray(X)   # an array-like that is no sequence (a DataFrame, ...)
        items = as_locations(X)
        if items is None:
            self.skipped_ = []
            return _from_arrays(X)
        images, errors = _tiny_images(items, self.fast, self.n_jobs, verbose=self.verbose)
        if errors and self.on_error == "raise":
            pos, reason = errors[0]
            source, member = items[pos]
            where = f"{source}::{member}" if member else source
            more = f" ({len(errors) - 1} more frames failed too)" if len(errors) > 1 else ""
            raise InputError(f"Cannot make a tiny image of {where}: {reason}{more}. Pass "
                             "on_error='skip' to leave such frames out.")
        keep = np.ones(len(items), dtype=bool)
        self.skipped_ = []
        for pos, reason in errors:
            keep[pos] = False
            source, member = items[pos]
            self.skipped_.append({"position": pos, "source": source, "member": member,
                                  "reason": reason})
        warn_skipped(self.skipped_)
        return _from_tiny(images[keep].reshape(-1, N_PIXELS))

    def _check_params(self):
        """``fit``'s check of the parameters, skipped while they are those last checked
        (on a robot's one-frame calls the check cost a tenth of the frame's decode)."""
        # the types too: fast=1 equals True but is not a valid value
        params = tuple((type(v), v) for v in (self.fast, self.n_jobs, self.on_error,
                                              self.verbose))
        if getattr(self, "_checked_params", None) != params:
            self._validate_params()
            self._checked_params = params

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.requires_fit = False
        tags.input_tags.two_d_array = False
        return tags
