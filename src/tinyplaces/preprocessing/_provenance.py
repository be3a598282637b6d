"""Where results and stores come from: the one fingerprint of a frame index, and the
versions of what computed them."""

import hashlib
import json
import os
import platform
from importlib import metadata

import numpy as np

__all__ = ["fingerprint", "versions"]


def _common_root(sources):
    """The folder the frames' files share (one file, or one tar: its folder)."""
    if not sources:
        return ""
    root = os.path.commonpath(sources)
    return os.path.dirname(root) if root in sources else root


def fingerprint(index, settings=None, *, portable=False):
    """SHA-256 (hex) of a frame index: the data it names and how it is read.

    It covers ``settings`` (any JSON-able value), every column of the index, its
    ``skipped`` record and each file's size. Two modes:

    - ``portable=False`` (the tiny-image store's up-to-date check): file paths as they
      are and each file's modification time as well, so that a file rewritten in place,
      or the same data at another place, gives another fingerprint;
    - ``portable=True`` (``results.json``, the cache's key): file paths relative to the
      data's common folder and no times, so that the same data set gives the same
      fingerprint wherever it lies.

    Parameters
    ----------
    index : tinyplaces.datasets.FrameIndex
    settings : JSON-able, default=None
    portable : bool, default=False

    Returns
    -------
    str
        64 hexadecimal digits.
    """
    h = hashlib.sha256()
    h.update(json.dumps(settings, sort_keys=True).encode())
    sources = index["source"].tolist()
    distinct = list(dict.fromkeys(sources))
    root = _common_root(distinct) if portable else ""

    def name(src):
        return os.path.relpath(src, root) if portable and src else src

    for column in index.keys():
        values = index[column]
        if column == "source":
            values = np.asarray([name(s) for s in sources], dtype=str)
        h.update(column.encode() + b"\0")
        h.update(np.ascontiguousarray(values).tobytes())
    skipped = [{**rec, "source": name(str(rec.get("source", "")))} for rec in index.skipped]
    h.update(json.dumps(skipped, sort_keys=True, default=str).encode())
    for src in sorted(distinct):
        try:
            size, mtime = _size_and_time(src)
            stamp = f"{size}" if portable else f"{size}\0{mtime}"
        except OSError:
            stamp = "missing"
        h.update(f"{name(src)}\0{stamp}\n".encode())
    return h.hexdigest()


def _size_and_time(src):
    """Size and modification time (ns) of a file; of a folder (a ROS 2 bag), the total
    size and latest time of the files in it, so that a storage file rewritten in place
    counts as a change."""
    st = os.stat(src)
    if not os.path.isdir(src):
        return st.st_size, st.st_mtime_ns
    stats = [os.stat(e.path) for e in os.scandir(src) if e.is_file()]
    return sum(s.st_size for s in stats), max([st.st_mtime_ns, *(s.st_mtime_ns for s in stats)])


def versions():
    """Versions of Python, tinyplaces and the libraries that shape its numbers
    (installed ones only; nothing is imported to find them)."""
    from PIL import features

    out = {"python": platform.python_version()}
    for dist in ("tinyplaces", "numpy", "scipy", "scikit-learn", "Pillow", "simplejpeg",
                 "torch"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    out["libjpeg_turbo"] = features.version("libjpeg_turbo") or ""
    return out
