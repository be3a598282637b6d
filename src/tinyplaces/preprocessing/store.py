"""The tiny-image store: uint8 tiny images + their frame index + provenance, on disk.

A store is a folder::

    out/
        images.npy                 (n, 24, 32) uint8, plain .npy (no pickle)
        index.csv                  the FrameIndex, one row per image, same order
        index.csv.skipped.json     every frame left out and why
        provenance.json            format, source, layout, settings, versions, the
                                   input fingerprint, timings, the SHA-256 digest of
                                   each file above

:func:`tinyfy` rebuilds it only when the fingerprint of its inputs changes: the frame
index, the size and modification time of every file it reads, and the settings; or
when the store is damaged (a file does not match its digest: :func:`open_store` checks
them).

A store is written into a hidden sibling folder and swapped into place, so a reader
sees the old store or the new one, whole, at every moment (where the system cannot
exchange two folders atomically, none for an instant during the swap); two processes
writing the same store at once both succeed (the last swap stays); Ctrl-C during the
write leaves the old store or the new one and no temporary folder; SIGKILL leaves the
old store or the new one and a temporary folder that the next write removes (see
:mod:`tinyplaces._atomic`).
"""

import hashlib
import json
import os
import shutil
import time
import warnings
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from tinyplaces._atomic import (
    interrupts_held,
    remove_leftovers,
    replace_folder,
    restore_aside,
    temporary_sibling,
)
from tinyplaces._validation import Integral, Interval, validate_parameter_constraints
from tinyplaces.datasets import (
    FrameIndex,
    load_cold,
    load_idol,
    load_image_folder,
    load_manifest,
    load_rosbag,
)
from tinyplaces.datasets._names import FRAME_NAME
from tinyplaces.datasets._sources import warn_skipped
from tinyplaces.datasets.cold import _find_sequences
from tinyplaces.datasets.rosbag import is_bag
from tinyplaces.exceptions import InputError, InputNotFoundError
from tinyplaces.preprocessing._provenance import fingerprint, versions
from tinyplaces.preprocessing.tiny import (
    HEIGHT,
    WIDTH,
    effective_n_jobs,
    tiny_chunk,
    tiny_images,
)

__all__ = ["STORE_FORMAT", "TinyStore", "open_store", "resolve_data", "tinyfy"]

STORE_FORMAT = "tinyplaces-tiny-store/1"
# Bump when the tiny-image computation changes, so existing stores are rebuilt.
# 2: 16-bit and float images scaled, not clipped; 3: EXIF Orientation applied
ALGORITHM = "gray601-crop4:3-area-round/4"  # 4: frames under 32 x 24 skipped
LAYOUTS = ("auto", "cold", "idol", "folder", "manifest", "rosbag")
_EXPECTED = ("a COLD root (<lab>/seqN_<condition><k>/ folders or .tar files), a KTH-IDOL2 "
             "tree (t<time>_r<ROOM>_... file names), an image folder (<root>/<class>/*.jpg) "
             "a manifest CSV (path,label[,sequence,timestamp]) or a ROS bag (.bag, .db3, "
             ".mcap or a ROS 2 bag folder)")


class TinyStore:
    """Tiny images with their frame index and provenance (what :func:`tinyfy` and
    :func:`open_store` return).

    Attributes
    ----------
    images : ndarray of shape (n, 24, 32), uint8
    index : FrameIndex
        One row per image, same order; ``index.skipped`` lists every frame left out.
    provenance : dict
        ``format``, ``source``, ``layout``, ``settings``, ``versions``,
        ``fingerprint``, ``created``, ``seconds``, ``n_frames``, ``n_skipped``, and
        once saved ``sha256`` (file name -> digest of the data files).
    path : Path or None
    built : bool
        True when this call computed the images, False when an up-to-date store was
        reused (not saved).

    Examples
    --------
    >>> import numpy as np
    >>> from tinyplaces.datasets import FrameIndex
    >>> store = TinyStore(np.zeros((1, 24, 32), np.uint8), FrameIndex({"label": ["CR"]}), {})
    >>> store.X.shape
    (1, 768)
    """

    def __init__(self, images, index, provenance, path=None, built=False):
        images = np.asarray(images)
        if images.dtype != np.uint8 or images.ndim != 3 or images.shape[1:] != (HEIGHT,
                                                                                 WIDTH):
            raise InputError(f"A TinyStore holds uint8 images of shape (n, {HEIGHT}, "
                             f"{WIDTH}); got {images.dtype} {images.shape}.")
        if len(images) != len(index):
            raise InputError(f"A TinyStore needs one index row per image; got "
                             f"{len(images)} images and {len(index)} rows.")
        self.images = images
        self.index = index
        self.provenance = provenance
        self.path = Path(path) if path is not None else None
        self.built = built

    def __len__(self):
        return len(self.images)

    @property
    def X(self):
        """The images flat, (n, 768) float32 in [0, 1]."""
        return self.images.reshape(len(self), HEIGHT * WIDTH).astype(np.float32) / 255.0

    def __repr__(self):
        where = f" at {self.path}" if self.path else ""
        return f"TinyStore({len(self)} tiny images, {len(self.index.skipped)} skipped{where})"

    def save(self, path):
        """Write the store to the folder ``path`` (replacing a store there, or an empty
        folder; any other folder is refused). ``provenance`` gains ``sha256``, the
        digests of the data files that :func:`open_store` checks."""
        self.provenance = _write_store(self, Path(path))
        self.path = Path(path)
        return self.path


_DATA_FILES = ("images.npy", "index.csv", "index.csv.skipped.json")


class _DamagedStore(InputError):
    """A store whose files are damaged; ``what`` says which and how."""

    def __init__(self, path, what):
        self.what = what
        super().__init__(f"The tiny-image store at {path} is damaged: {what}; rebuild it "
                         f"with `tinyplaces tinyfy DATA {path}`.")


def _one_line(exc):
    return " ".join(str(exc).split())


def open_store(path):
    """Open a tiny-image store written by :func:`tinyfy`.

    The SHA-256 digest of each data file, recorded in ``provenance.json`` when the store
    was written, is checked (about 0.25 s per 100,000 images on a 2-core machine);
    stores written before digests were recorded are read unchecked. A store that
    another process replaces while it is read is read again.

    Raises ``FileNotFoundError`` when ``path`` holds no store and ``ValueError`` when
    its files are damaged (a digest mismatch names the file) or disagree (format,
    shape, number of rows).
    """
    path = Path(path).expanduser()
    restore_aside(path)  # a killed writer's old store, where it could not exchange
    for attempt in range(3):
        try:
            before = os.stat(path).st_ino
        except OSError:
            before = None
        try:
            return _read_store(path)
        except (InputError, OSError):
            try:
                replaced = os.stat(path).st_ino != before
            except OSError:
                replaced = True
            if not replaced or attempt == 2:
                raise


def _sha256(file):
    with open(file, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def _read_store(path):
    prov_path = path / "provenance.json"
    if not prov_path.is_file():
        raise InputNotFoundError(f"No tiny-image store at {path}: {prov_path.name} is "
                                 "missing (make one with `tinyplaces tinyfy DATA OUT`).")
    try:
        provenance = json.loads(prov_path.read_text(encoding="utf-8"))
    except ValueError as exc:  # bad JSON or bad UTF-8
        raise _DamagedStore(path, f"{prov_path.name} is not JSON ({exc})") from None
    if not isinstance(provenance, dict) or provenance.get("format") != STORE_FORMAT:
        got = provenance.get("format") if isinstance(provenance, dict) else provenance
        raise InputError(f"{path} is not a {STORE_FORMAT} store (format {got!r}).")
    digests = provenance.get("sha256") or {}
    for name in _DATA_FILES:
        if name in digests:
            if not (path / name).is_file():
                raise _DamagedStore(path, f"{name} is missing")
            if _sha256(path / name) != digests[name]:
                raise _DamagedStore(path, f"{path / name} does not match the SHA-256 digest "
                                           "recorded in provenance.json")
    try:
        images = np.load(path / "images.npy", allow_pickle=False)
        index = FrameIndex.read_csv(path / "index.csv")
        return TinyStore(images, index, provenance, path=path)
    except FileNotFoundError as exc:
        raise _DamagedStore(path, f"{Path(exc.filename or '?').name} is missing") from exc
    except ValueError as exc:
        raise _DamagedStore(path, _one_line(exc)) from exc


def _is_store_or_empty(folder):
    """True for a store, an empty folder, or a folder holding nothing but a store's files
    (one being removed); read in one listing, because another process may be swapping its
    store in at this moment (checking the files one by one raced with it)."""
    try:
        names = set(os.listdir(folder))
    except FileNotFoundError:   # moved aside by another writer: nothing foreign here
        return True
    except NotADirectoryError:
        return False
    return "provenance.json" in names or names <= {"provenance.json", *_DATA_FILES}


def _writable_store_folder(out):
    """``out`` resolved, unless it is a folder of other files (never overwritten)."""
    out = Path(out).expanduser().resolve()
    if out.exists() and not _is_store_or_empty(out):
        raise _not_a_store(out)
    return out


def _not_a_store(out):
    return InputError(f"{out} exists and is not a tiny-image store; not overwriting it. "
                      "Choose a new or empty folder.")


def _write_store(store, out):
    """Write into a hidden sibling folder, then swap it in (atomic for readers; another
    process writing the same store at the same time is no error, the last one stays).
    Ctrl-C is acted on between files, after the temporary folder is removed; what a
    killed writer left is removed by the next write. Returns the provenance written
    (the store's, with the data files' SHA-256 digests)."""
    out = _writable_store_folder(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    remove_leftovers(out)
    with interrupts_held() as held:
        tmp = temporary_sibling(out)
        aside = []
        try:
            tmp.mkdir()
            np.save(tmp / "images.npy", np.ascontiguousarray(store.images),
                    allow_pickle=False)
            held.check()
            store.index.to_csv(tmp / "index.csv")
            digests = {name: _sha256(tmp / name) for name in _DATA_FILES}
            provenance = {**store.provenance, "sha256": digests}
            (tmp / "provenance.json").write_text(json.dumps(provenance, indent=1),
                                                 encoding="utf-8")
            held.check()
            replace_folder(tmp, out, aside, _is_store_or_empty, _not_a_store)
        finally:
            for folder in (tmp, *aside):
                shutil.rmtree(folder, ignore_errors=True)
    return provenance


def _has_idol_names(root, limit=2000):
    from tinyplaces.datasets.folders import walk

    seen = 0
    # as the loaders walk it (links to folders followed); the loader's walk warns
    for _, _, files in walk(root, warn=False):
        for f in files:
            m = FRAME_NAME.match(f)
            if m and m["room"]:
                return True
            seen += 1
            if seen > limit:
                return False
    return False


def resolve_data(data, layout="auto"):
    """``(index, source, layout)`` for ``data``: a FrameIndex, a ROS bag, a COLD root,
    an IDOL2 tree, an image folder or a manifest CSV (``layout="auto"`` guesses in that
    order; a bag's labels are its ``/place`` topic, see
    :func:`tinyplaces.datasets.load_rosbag`)."""
    if layout not in LAYOUTS:
        raise InputError(f"layout must be one of {LAYOUTS}; got {layout!r}.")
    if isinstance(data, FrameIndex):
        return data, f"FrameIndex ({len(data)} frames)", "index"
    path = Path(data).expanduser()
    if not path.exists():
        raise InputNotFoundError(f"No data at {path}: the path does not exist. Expected "
                                f"{_EXPECTED}.")
    source = str(path.resolve())
    if layout == "auto":
        if is_bag(path):
            layout = "rosbag"
        elif path.is_file():
            layout = "manifest" if path.suffix.lower() == ".csv" else "cold"
        elif _find_sequences(path):
            layout = "cold"
        elif _has_idol_names(path):
            layout = "idol"
        else:
            layout = "folder"
    loader = {"cold": load_cold, "idol": load_idol, "folder": load_image_folder,
              "manifest": load_manifest, "rosbag": load_rosbag}[layout]
    try:
        return loader(path), source, layout
    except ValueError as exc:
        raise InputError(f"{exc} (read {path} as layout {layout!r}; tinyfy accepts "
                         f"{_EXPECTED})") from exc


def _tiny_dask(items, fast, scheduler, chunk_size, n_jobs):
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as exc:
        raise InputError("scheduler= needs Dask distributed: pip install "
                         "'tinyplaces[dask]'.") from exc
    cluster = None
    if isinstance(scheduler, Client):
        client, own = scheduler, False
    elif scheduler == "local":
        cluster = LocalCluster(n_workers=1, threads_per_worker=effective_n_jobs(n_jobs),
                               processes=False, dashboard_address=None)
        client, own = Client(cluster), True
    else:
        client, own = Client(scheduler), True
    try:
        spans = [(a, min(a + chunk_size, len(items))) for a in range(0, len(items),
                                                                     chunk_size)]
        futures = client.map(tiny_chunk, [items[a:b] for a, b in spans],
                             fast=[fast] * len(spans), pure=False)
        images = np.zeros((len(items), HEIGHT, WIDTH), dtype=np.uint8)
        errors = []
        for (a, b), (imgs, errs) in zip(spans, client.gather(futures), strict=True):
            images[a:b] = imgs
            errors += [(a + i, r) for i, r in errs]
        return images, errors
    finally:
        if own:
            client.close()
        if cluster is not None:
            cluster.close()


def tinyfy(data, out, *, layout="auto", fast=True, n_jobs=-1, scheduler=None,
           chunk_size=512, force=False, verbose=0):
    """Turn a collection of frames into a tiny-image store (or reuse an up-to-date one).

    Parameters
    ----------
    data : str, Path or FrameIndex
        A COLD root (folders or tars), a KTH-IDOL2 tree, an image folder, a manifest
        CSV, or a frame index.
    out : str or Path
        The store's folder. An existing store there is replaced; any other non-empty
        folder is refused.
    layout : {"auto", "cold", "idol", "folder", "manifest", "rosbag"}, default="auto"
    fast : bool, default=True
        JPEG reduced-scale decode (see :mod:`tinyplaces.preprocessing.tiny`).
    n_jobs : int, default=-1
        Decoding threads on this machine (``-1``: all cores).
    scheduler : None, "local", str or dask.distributed.Client, default=None
        None decodes here with threads. Otherwise the frame index is cut into chunks
        of ``chunk_size`` frames that run on Dask distributed: ``"local"`` starts a
        local cluster, a string is a scheduler address (``tcp://host:8786``), or pass a
        ``Client``. Workers must see the image paths (a shared file system).
    chunk_size : int, default=512
    force : bool, default=False
        Rebuild even when the store is up to date.
    verbose : int, default=0
        Above 0, a progress bar (local decoding).

    Returns
    -------
    TinyStore
        ``built`` tells whether it was computed now. Frames that cannot be decoded are
        left out with a :class:`~tinyplaces.datasets.FrameSkippedWarning` and added to
        ``store.index.skipped``; rows stay aligned with their labels.

    Raises
    ------
    FileNotFoundError, ValueError
        ``data`` is missing or not one of the layouts (the message names the path and
        the layouts expected); ``out`` is a non-store folder.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from PIL import Image
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> (root / "photos" / "kitchen").mkdir(parents=True)
    >>> Image.new("RGB", (64, 48), (90, 90, 90)).save(root / "photos" / "kitchen" / "1.jpg")
    >>> store = tinyfy(root / "photos", root / "store", n_jobs=1)
    >>> store.images.shape, store.index["label"].tolist(), store.built
    ((1, 24, 32), ['kitchen'], True)
    >>> tinyfy(root / "photos", root / "store").built  # inputs unchanged: reused
    False
    """
    validate_parameter_constraints(
        {"n_jobs": [Integral, None], "chunk_size": [Interval(Integral, 1, None,
                                                             closed="left")]},
        {"n_jobs": n_jobs, "chunk_size": chunk_size}, caller_name="tinyfy")
    t0 = time.perf_counter()
    index, source, layout = resolve_data(data, layout)
    settings = {"algorithm": ALGORITHM, "fast": bool(fast), "height": HEIGHT,
                "width": WIDTH}
    fp = fingerprint(index, settings)  # paths and file times: a rewritten file counts
    out = Path(out).expanduser()
    if not force and (out / "provenance.json").is_file():
        try:
            old = open_store(out)
        except (ValueError, OSError) as exc:
            what = exc.what if isinstance(exc, _DamagedStore) else _one_line(exc)
            warnings.warn(f"rebuilding the tiny-image store at {out}: {what}", stacklevel=2)
            old = None
        # a store from before digests were recorded is rebuilt once, to record them
        if (old is not None and old.provenance.get("fingerprint") == fp
                and old.provenance.get("sha256")):
            return old
    _writable_store_folder(out)   # before the decoding (and again as it is written)
    items = index.locations()
    if scheduler is None:
        images, errors = tiny_images(items, fast=fast, n_jobs=n_jobs, chunk_size=chunk_size,
                                     verbose=verbose)
    else:
        images, errors = _tiny_dask(items, fast, scheduler, chunk_size, n_jobs)
    keep = np.ones(len(items), dtype=bool)
    failed = []
    for pos, reason in errors:
        keep[pos] = False
        s, m = items[pos]
        failed.append({"source": s, "member": m, "reason": reason})
    warn_skipped(failed)
    kept = index[keep]
    kept = FrameIndex(kept.to_dict(), skipped=index.skipped + failed)
    seconds = time.perf_counter() - t0
    provenance = {
        "format": STORE_FORMAT, "source": source, "layout": layout,
        "settings": {**settings, "grayscale": "ITU-R 601-2 luma",
                     "crop": "centred 4:3", "reduction": "area average, rounded to uint8",
                     "n_jobs": effective_n_jobs(n_jobs),
                     "scheduler": None if scheduler is None else str(scheduler)},
        "versions": versions(), "fingerprint": fp,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "seconds": round(seconds, 3), "n_frames": int(keep.sum()),
        "n_skipped": len(kept.skipped),
    }
    store = TinyStore(images[keep], kept, provenance, built=True)
    store.save(out)
    return store
