"""Loaders for KTH-IDOL2, plain image folders (one folder per class) and CSV manifests.

References
----------
J. Luo, A. Pronobis, B. Caputo, P. Jensfelt, "The KTH-IDOL2 database", KTH technical
report CVAP304, 2006.
"""

import csv
import math
import os
import warnings
from pathlib import Path

import numpy as np

from tinyplaces._validation import control_characters
from tinyplaces.datasets._index import COLUMNS, FrameIndex
from tinyplaces.datasets._names import (
    CONDITION_NAME,
    label_category,
    parse_frame_name,
    room_category,
)
from tinyplaces.datasets._sources import dangling_link, warn_skipped
from tinyplaces.exceptions import InputError, InputNotFoundError

__all__ = ["EVAL_SPLITS", "IMAGE_EXTENSIONS", "SPLIT_NAMES", "load_idol",
           "load_image_folder", "load_manifest", "split_folders"]

IMAGE_EXTENSIONS = (".jpeg", ".jpg", ".jpe", ".jfif", ".png", ".bmp", ".ppm", ".pgm",
                    ".tif", ".tiff", ".webp", ".gif")
_IDOL_ROBOTS = ("dumbo", "minnie")
# A data set's split folders: train/ beside one of the evaluation splits (in the order
# an evaluation takes the first that is there)
EVAL_SPLITS = ("eval", "test", "val", "validation")
SPLIT_NAMES = ("train", *EVAL_SPLITS)


def split_folders(root):
    """``(root/train, root/<evaluation split>)`` where ``root`` holds ``train/`` and one
    of :data:`EVAL_SPLITS` (``eval/``, ``test/``, ``val/``, ``validation/``: the first
    there), else None."""
    root = Path(root).expanduser()
    if not (root / "train").is_dir():
        return None
    held = next((root / e for e in EVAL_SPLITS if (root / e).is_dir()), None)
    return None if held is None else (root / "train", held)


def hidden(name):
    """Whether a file or folder name is one that tools leave beside the data, not data:
    hidden (``.ipynb_checkpoints``, ``.DS_Store``, macOS's ``._`` copies) or macOS's
    archive folder ``__MACOSX``."""
    return name.startswith(".") or name == "__MACOSX"


def walk(root, warn=True):
    """``os.walk(root)`` in sorted (OS-independent) order, hidden files and folders
    (:func:`hidden`) left out, following links to folders (a folder of images may be a
    link to where they lie). Each real folder is walked once, under its own name where
    it has one in the tree: a link to a folder of the tree (a loop, a second name for a
    room), or a second link to one outside it, is left out with a warning naming both
    (``warn=False``: silently, for a second walk of a tree whose first walk warned), so
    that no frame is read twice, or under another room's name."""
    own = None    # the folders of the tree that are no links (they keep their names):
                  # listed at the first link to a folder, most trees have none
    first = {os.path.realpath(root): str(root)}
    for folder, dirs, files in os.walk(root, followlinks=True):
        keep = []
        for d in sorted(d for d in dirs if not hidden(d)):
            path = os.path.join(folder, d)
            real = os.path.realpath(path)
            link = os.path.islink(path)
            if link and own is None:
                own = set()
                for here, subs, _ in os.walk(root):
                    subs[:] = [x for x in subs if not hidden(x)]
                    own.add(os.path.realpath(here))
            if real in first or (link and real in own):
                if warn:
                    what = (f"the folder {first[real]} again (a link)" if real in first
                            else f"a link to {real}, a folder of the tree read under its "
                                 "own name")
                    warnings.warn(f"{path} is {what}: not read twice.", UserWarning,
                                  stacklevel=3)
                continue
            first[real] = path
            keep.append(d)
        dirs[:] = keep
        yield folder, dirs, sorted(f for f in files if not hidden(f))


def _walk_files(root):
    """All files under ``root`` (:func:`walk`), as paths relative to it."""
    out = []
    for folder, _, files in walk(root):
        rel = Path(folder).relative_to(root)
        out += [rel / f for f in files]
    return out


def _from_rows(rows, skipped):
    cols = {name: [r[name] for r in rows] for name in COLUMNS if rows and name in rows[0]}
    return FrameIndex(cols, skipped=skipped)


def _check_root(root, what, layout):
    root = Path(root).expanduser()
    if not root.exists():
        raise InputNotFoundError(f"No {what} at {root}: the path does not exist.")
    if not root.is_dir():
        raise InputError(f"{what} must be a folder; {root} is a file. Expected "
                                 f"{layout}.")
    return root


def load_idol(root):
    """Load KTH-IDOL2 (or any tree of frames whose room is in the file name).

    Expected layout (robot and illumination folders optional, any depth)::

        root/
            minnie/cloudy1/t1138915470.423443_rPA_x6.20243_y8.58076_a-1.67569.png
            dumbo/night2/...

    Parameters
    ----------
    root : str or Path

    Returns
    -------
    FrameIndex
        ``label`` and ``category`` = the room code of the name (``PA``), ``lab`` = the
        robot folder (``minnie``/``dumbo``, ``""`` when none), ``sequence`` = the
        illumination folder (``cloudy1``, else the image's folder name),
        ``condition``/``condition_index`` from it, pose and timestamp from the name;
        frames sorted by time within each sequence. Image files without a room in
        their name, and symbolic links to nothing, are skipped with a warning and
        recorded.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> (root / "minnie" / "cloudy1").mkdir(parents=True)
    >>> _ = (root / "minnie" / "cloudy1" / "t2.5_rKT_x1_y2_a0.3.png").write_bytes(b"")
    >>> _ = (root / "minnie" / "cloudy1" / "t1.5_rCR_x1_y2_a0.3.png").write_bytes(b"")
    >>> load_idol(root)["label"].tolist()
    ['CR', 'KT']
    """
    layout = "<root>/[<robot>/][<condition><k>/]t<time>_r<ROOM>_x<x>_y<y>_a<heading>.png"
    root = _check_root(root, "KTH-IDOL2 data", layout)
    rows, skipped = [], []
    for rel in _walk_files(root):
        if rel.suffix.lower() not in IMAGE_EXTENSIONS:
            continue
        source = str((root / rel).resolve())
        link = dangling_link(root / rel)
        if link:
            skipped.append({"source": str(root / rel), "member": "", "reason": link})
            continue
        parsed = parse_frame_name(rel.name)
        if parsed is None or not parsed["room"]:
            skipped.append({"source": source, "member": "",
                            "reason": "no room in the file name (expected "
                                      "t<time>_r<ROOM>_x.._y.._a...)"})
            continue
        folders = [p for p in rel.parts[:-1]]
        lab = next((f.lower() for f in folders if f.lower() in _IDOL_ROBOTS), "")
        cond = next((f for f in reversed(folders) if CONDITION_NAME.match(f)), None)
        sequence = cond or (folders[-1] if folders else "")
        m = CONDITION_NAME.match(cond) if cond else None
        rows.append({
            "source": source, "member": "", "label": parsed["room"],
            "category": room_category(parsed["room"]), "lab": lab,
            "sequence": sequence,
            "sequence_id": f"{lab}/{sequence}" if lab else "/".join(folders),
            "condition": m["condition"].lower() if m else "",
            "condition_index": int(m["index"]) if m else 0,
            "timestamp": parsed["timestamp"], "x": parsed["x"], "y": parsed["y"],
            "heading": parsed["heading"],
        })
    if not rows:
        raise InputError(f"No KTH-IDOL2 frames found under {root} ({len(skipped)} image "
                         f"files without a room in the name). Expected {layout}.")
    rows.sort(key=lambda r: (r["sequence_id"], r["timestamp"]))
    warn_skipped(skipped)
    return _from_rows(rows, skipped)


def load_image_folder(root, extensions=IMAGE_EXTENSIONS):
    """Load images sorted into one folder per class (torchvision's ``ImageFolder``).

    Expected layout (images may sit deeper inside a class folder)::

        root/
            bathroom/00000001.jpg
            kitchen/00000001.jpg
            kitchen/more/00000002.jpg

    Parameters
    ----------
    root : str or Path
    extensions : tuple of str
        File endings taken as images (case-insensitive); other files are ignored.

    Returns
    -------
    FrameIndex
        Classes sorted by name, files sorted within each, so the order never depends
        on the operating system. ``label`` = ``category`` = the class folder name. The
        photos have no time order: each frame is its own sequence (``sequence_id`` =
        its path relative to ``root``), so ``lengths()`` is all ones. Images directly
        in ``root``, and symbolic links to nothing, are skipped with a warning and
        recorded. Hidden files and folders (``.ipynb_checkpoints/``, macOS's ``._``
        copies) and ``__MACOSX/`` are not data and are left out. A root of split
        folders (``train/``, ``test/``, ... each holding room folders) is refused: its
        rooms would be the splits.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> for c in ("kitchen", "bathroom"):
    ...     (root / c).mkdir()
    ...     _ = (root / c / "1.jpg").write_bytes(b"")
    >>> load_image_folder(root)["label"].tolist()
    ['bathroom', 'kitchen']
    """
    layout = "<root>/<class>/<image>.jpg (one folder per class)"
    root = _check_root(root, "image folder", layout)
    exts = tuple(e.lower() for e in extensions)
    rows, skipped = [], []
    for rel in _walk_files(root):
        if not rel.name.lower().endswith(exts):
            continue
        source = str((root / rel).resolve())
        link = dangling_link(root / rel)
        if link:
            skipped.append({"source": str(root / rel), "member": "", "reason": link})
            continue
        if len(rel.parts) < 2:
            skipped.append({"source": source, "member": "",
                            "reason": "not inside a class folder: no label"})
            continue
        cls = rel.parts[0]
        rows.append({"source": source, "member": "", "label": cls, "category": cls,
                     "sequence_id": rel.as_posix()})
    if not rows:
        raise InputError(f"No images found in class folders under {root}. Expected "
                         f"{layout}.")
    splits = sorted({r["label"] for r in rows})
    if set(splits) <= set(SPLIT_NAMES) and any(
            len(Path(r["sequence_id"]).parts) > 2 for r in rows):
        # root/train/<room>/..., root/test/<room>/...: the "rooms" would be the splits
        raise InputError(f"{root} holds the split folders {', '.join(splits)}, each with "
                         f"folders inside, not one folder per room: give one split (e.g. "
                         f"{root / splits[-1]}). tinyplaces train and evaluate read a "
                         "folder with train/ and eval/, test/ or val/ themselves.")
    warn_skipped(skipped)
    return _from_rows(rows, skipped)


_MANIFEST_FLOATS = ("timestamp", "x", "y", "heading")
# manifest column -> index column ("path" in a manifest is the image file)
_MANIFEST_INTS = {"path_number": "path", "condition_index": "condition_index"}


def load_manifest(csv_path):
    """Load a CSV manifest: one row per frame.

    Required columns ``path`` (relative paths are taken from the CSV's folder) and
    ``label``; optional ``sequence`` and ``timestamp``, and any other frame-index column
    (``member`` for a tar member, ``lab``, ``category``, ``part``, ``condition``,
    ``condition_index``, ``x``, ``y``, ``heading``; ``path_number`` for the index's
    ``path``, since ``path`` here is the image file). Other columns are ignored.

    Parameters
    ----------
    csv_path : str or Path

    Returns
    -------
    FrameIndex
        Sequences in the order they first appear, frames sorted by ``timestamp``
        within each (stable; file order without a timestamp). ``sequence_id`` is
        ``<lab>/<sequence>`` (``<sequence>`` without a lab); without a ``sequence``
        column every frame is its own sequence. ``category`` defaults to the label's
        COLD room where it is a COLD label (``2PO1-A`` -> ``2PO``), else the label
        itself (:func:`~tinyplaces.datasets._names.label_category`). Rows with an empty
        label, a missing file, an unreadable number, more fields than the header or a
        label holding a line break (a quote not closed) are skipped with a warning and
        recorded (with their line), and so is a row that lists a frame (path and
        member) listed before with the same label: the first is kept.

    Raises
    ------
    ValueError
        The manifest is not UTF-8 CSV, lacks a column, lists no usable frame, or gives
        one frame two labels (the message names both lines).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / "a.jpg").write_bytes(b"")
    >>> _ = (d / "m.csv").write_text("path,label,sequence,timestamp\\na.jpg,CR-A,run1,2.0\\n")
    >>> load_manifest(d / "m.csv")[0]["category"]
    'CR'
    """
    csv_path = Path(csv_path).expanduser()
    if not csv_path.is_file():
        raise InputNotFoundError(f"No manifest at {csv_path}.")
    try:
        with open(csv_path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.DictReader(fh)
            header = [h.strip() for h in (reader.fieldnames or [])]
            missing = [c for c in ("path", "label") if c not in header]
            if missing:
                raise InputError(f"The manifest {csv_path} lacks the column(s) {missing}; "
                                 f"expected a CSV header with path,label and optionally "
                                 f"sequence,timestamp; got {header}.")
            reader.fieldnames = header
            lines = list(reader)
    except UnicodeDecodeError:
        # the text reader's offset is within its chunk: find the byte in the file
        raw = csv_path.read_bytes()
        try:
            raw.decode("utf-8-sig")
            where = "?"
        except UnicodeDecodeError as exc:
            line_no = raw.count(b"\n", 0, exc.start) + 1
            where = f"byte {exc.start}, line {line_no}: {exc.reason}"
        raise InputError(f"The manifest {csv_path} is not UTF-8 text ({where}); save it "
                         "as UTF-8 CSV.") from None
    except csv.Error as exc:
        raise InputError(f"The manifest {csv_path} is not a CSV file that can be read "
                         f"(line {reader.line_num}: {exc}).") from None
    base = csv_path.parent
    rows, skipped = [], []
    kept = {}  # (source, member) -> (line, label) of the row kept for it
    for number, line in enumerate(lines, start=2):
        raw_path = (line.get("path") or "").strip()
        label = (line.get("label") or "").strip()
        member = (line.get("member") or "").strip()
        source = str((base / raw_path).resolve()) if raw_path else str(csv_path)
        rec = {"source": source, "member": member, "line": number}
        if any((v or "").strip() for v in line.get(None, ())):   # fields beyond the header's
            # (empty ones, a trailing comma or a spreadsheet's padding, hold nothing)
            skipped.append({**rec, "reason": f"manifest line {number} has "
                                             f"{len(header) + len(line[None])} fields, its "
                                             f"header {len(header)} (a comma not quoted?)"})
            continue
        if control_characters(label):
            skipped.append({**rec, "reason": f"manifest line {number}: the label {label!r} "
                                             "holds a line break or control character (a "
                                             "quote not closed?)"})
            continue
        if not raw_path or not label:
            skipped.append({**rec, "reason": f"manifest line {number} has an empty "
                                             f"{'path' if not raw_path else 'label'}"})
            continue
        where = f"{raw_path}::{member}" if member else raw_path
        if (source, member) in kept:
            line0, label0 = kept[(source, member)]
            if label != label0:
                raise InputError(f"The manifest {csv_path} gives {where} two labels: "
                                 f"{label0!r} on line {line0} and {label!r} on line "
                                 f"{number}. A frame has one label: correct one line.")
            skipped.append({**rec, "reason": f"manifest line {number} lists {where} again "
                                             f"(first on line {line0}); the first kept"})
            continue
        link = dangling_link(base / raw_path)
        if link:
            skipped.append({**rec, "reason": f"manifest line {number} names {link}"})
            continue
        if not Path(source).is_file():
            what = "a folder, not an image file" if Path(source).is_dir() else \
                "a missing file"
            skipped.append({**rec, "reason": f"manifest line {number} names {what}"})
            continue
        row = {"source": source, "member": member, "label": label}
        try:
            for name in _MANIFEST_FLOATS:
                v = (line.get(name) or "").strip()
                row[name] = float(v) if v else math.nan
            for name, column in _MANIFEST_INTS.items():
                v = (line.get(name) or "").strip()
                row[column] = int(v) if v else 0
        except ValueError as exc:
            skipped.append({**rec, "reason": f"manifest line {number}: {exc}"})
            continue
        for name in ("lab", "part", "condition", "sequence", "category"):
            row[name] = (line.get(name) or "").strip()
        row["category"] = row["category"] or label_category(label)
        if "sequence" in header:
            row["sequence_id"] = (f"{row['lab']}/{row['sequence']}" if row["lab"]
                                  else row["sequence"])
        else:
            row["sequence_id"] = f"{raw_path}::{member}" if member else raw_path
        rows.append(row)
        kept[(source, member)] = (number, label)
    if not rows:
        warn_skipped(skipped)
        raise InputError(f"The manifest {csv_path} lists no usable frame ({len(skipped)} "
                         f"rows skipped, e.g. {skipped[:1]}).")
    first = {}
    for i, r in enumerate(rows):
        first.setdefault(r["sequence_id"], i)
    ts = np.array([r["timestamp"] for r in rows])
    ts = np.where(np.isnan(ts), np.inf, ts)
    order = sorted(range(len(rows)), key=lambda i: (first[rows[i]["sequence_id"]], ts[i]))
    warn_skipped(skipped)
    return _from_rows([rows[i] for i in order], skipped)
