"""The COLD database (Ullah, Pronobis, Caputo, Luo, Jensfelt, 2007), read as downloaded.

References
----------
M. M. Ullah, A. Pronobis, B. Caputo, J. Luo, P. Jensfelt, H. I. Christensen, "Towards
robust place recognition for robot localization", ICRA 2008 (the COLD database).
"""

import os
import re
from pathlib import Path

import numpy as np

from tinyplaces.datasets._index import FrameIndex, concat_indexes
from tinyplaces.datasets._names import (
    canonical_lab,
    parse_frame_name,
    parse_sequence_name,
    room_category,
)
from tinyplaces.datasets._sources import (
    dangling_link,
    read_frame_bytes,
    scan_tar,
    warn_skipped,
)
from tinyplaces.exceptions import InputError, InputNotFoundError

__all__ = ["load_cold", "read_places_lst"]

IMAGE_EXTENSIONS = (".jpeg", ".jpg", ".png")
_LABEL = re.compile(r"^[A-Za-z0-9]+(?:-[A-Za-z0-9]+)?$")
_LAYOUT = ("<root>/<lab>/seqN_<condition><k>/{std_cam/*.jpeg, localization/places.lst} "
           "or <root>/<lab>/seqN_<condition><k>.tar, with lab folders named like "
           "freiburg, cold-freiburg, Ljubljana, Saarbrucken, saarbruecken or sim-freiburg")
_MAX_DEPTH = 4


def _part_of_path(path):
    # seq1 = Part A path 1, seq2 = Part A path 2, seq3 = Part B path 3, seq4 = Part B path 4
    return {1: "A", 2: "A", 3: "B", 4: "B"}.get(path, "")


_REQUIRED = object()


class NoColdSequencesError(InputError):
    """No COLD sequence folder or tar under the path: the data is of another kind (an
    image folder, bags), not a COLD tree with a mistake in it."""


def _lab_of(parts, seq_where, default=_REQUIRED):
    for name in reversed(parts):
        lab = canonical_lab(name)
        if lab is not None:
            return lab
    if default is not _REQUIRED:
        return default
    raise InputError(f"Cannot tell which COLD lab {seq_where} belongs to: no folder above it "
                     f"names a lab. Expected {_LAYOUT}.")


def _find_sequences(root):
    """``[(lab, sequence_name, kind, path)]`` for every sequence folder or tar under
    ``root`` (sorted walk, so the order never depends on the file system)."""
    root = Path(root)
    found = []
    top = [root.parent.name, root.name] if root.parent != root else [root.name]

    def walk(folder, names, depth):
        try:
            entries = sorted(os.scandir(folder), key=lambda e: e.name)
        except OSError as exc:
            raise InputNotFoundError(f"Cannot read the folder {folder}: {exc}") from exc
        for entry in entries:
            path = Path(entry.path)
            stem = entry.name[:-4] if entry.name.lower().endswith(".tar") else entry.name
            if parse_sequence_name(stem) and dangling_link(entry.path):
                found.append((_lab_of(names, path, ""), stem, "dangling", path))
            elif entry.is_file() and entry.name.lower().endswith(".tar"):
                stem = entry.name[:-4]
                if parse_sequence_name(stem):
                    found.append((_lab_of(names, path), stem, "tar", path))
            elif entry.is_dir():
                seq = parse_sequence_name(entry.name)
                if seq and ((path / "localization").is_dir() or (path / "std_cam").is_dir()):
                    found.append((_lab_of(names, path), entry.name, "dir", path))
                elif depth < _MAX_DEPTH:
                    walk(path, [*names, entry.name], depth + 1)

    if root.is_file() and parse_sequence_name(root.name[:-4] if root.name.lower()
                                              .endswith(".tar") else ""):
        return [(_lab_of(top[:-1], root), root.name[:-4], "tar", root)]
    seq = parse_sequence_name(root.name)
    if root.is_dir() and seq and ((root / "localization").is_dir()
                                  or (root / "std_cam").is_dir()):
        return [(_lab_of(top[:-1], root), root.name, "dir", root)]
    walk(root, top, 0)
    return found


def read_places_lst(text, where):
    """Parse a ``places.lst``: one ``<image file name> <room label>`` a line, split on
    the last space. Returns ``(entries, skipped)``: ``entries`` a list of
    ``(line_number, name, label)``, ``skipped`` records of malformed or repeated lines
    (``where`` names the file in them)."""
    entries, skipped, seen = [], [], set()
    src, member = where
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        fields = line.rsplit(None, 1)
        bad = None
        if len(fields) != 2:
            bad = "has no room label"
        else:
            name, label = fields
            if not name.lower().endswith(IMAGE_EXTENSIONS) or " " in name:
                bad = "does not start with an image file name"
            elif not _LABEL.match(label):
                bad = f"has an unreadable room label {label!r}"
            elif name in seen:
                bad = f"lists {name} a second time"
        if bad:
            skipped.append({"source": src, "member": member, "line": number,
                            "reason": f"malformed places.lst line {number} {bad}: "
                                      f"{line[:120]!r}"})
            continue
        seen.add(name)
        entries.append((number, name, label))
    return entries, skipped


def _sequence_files(kind, path):
    """``(places, images, unreadable, problems)`` of one sequence: ``places`` =
    ``(text, (source, member))`` or None; ``images`` basename -> (source, member);
    ``unreadable`` basename -> (source, member, reason) of image files that cannot be
    read (cut off in the tar, a link); ``problems`` records about the sequence."""
    images, unreadable, problems, places = {}, {}, [], None
    if kind == "dir":
        lst = path / "localization" / "places.lst"
        if lst.is_file():
            places = (lst.read_text(encoding="utf-8", errors="replace"), (str(lst), ""))
        cam = path / "std_cam"
        if cam.is_dir():
            for entry in sorted(os.scandir(cam), key=lambda e: e.name):
                if not entry.name.lower().endswith(IMAGE_EXTENSIONS):
                    continue
                link = dangling_link(entry.path)
                if link:
                    unreadable[entry.name] = (entry.path, "", link)
                elif entry.is_file():
                    images[entry.name] = (str(Path(entry.path).resolve()), "")
        return places, images, unreadable, problems
    tmap = scan_tar(path)
    source = str(Path(path).resolve())
    lst_member = None
    for name in sorted(tmap.members):
        parent, _, base = name.rpartition("/")
        if name.endswith("localization/places.lst"):
            lst_member = lst_member or name
        elif parent.rsplit("/", 1)[-1] == "std_cam" and base.lower().endswith(
                IMAGE_EXTENSIONS):
            images[base] = (source, name)
    for name in sorted(tmap.truncated):
        if name.endswith("localization/places.lst"):
            problems.append({"source": source, "member": name,
                             "reason": "places.lst is cut off in the tar"})
        else:
            unreadable[name.rpartition("/")[2]] = (source, name, "cut off in the tar")
    for name, what in sorted(tmap.links.items()):
        if name.lower().endswith(IMAGE_EXTENSIONS):
            unreadable[name.rpartition("/")[2]] = (
                source, name, f"{what} in the tar: links are not followed")
    if lst_member is not None:
        text = read_frame_bytes(source, lst_member).decode("utf-8", errors="replace")
        places = (text, (source, lst_member))
    elif tmap.ends_early:  # no listing to name what is missing: say the tar is cut
        problems.append({"source": source, "member": "",
                         "reason": f"the tar ends early ({tmap.ends_early}); frames after "
                                   "that are missing"})
    elif tmap.error:
        problems.append({"source": source, "member": "", "reason": tmap.error})
    return places, images, unreadable, problems


def _load_sequence(lab, seq_name, kind, path, unread=""):
    if kind == "dangling":
        return FrameIndex(skipped=[{"source": str(path), "member": "",
                                    "reason": f"{dangling_link(path)}: the sequence "
                                              f"{seq_name} is not read"}])
    if kind == "unreadable":
        return FrameIndex(skipped=[{"source": str(path), "member": "",
                                    "reason": f"{unread}: the sequence {seq_name} is not "
                                              "read"}])
    seq = parse_sequence_name(seq_name)
    places, images, unreadable, skipped = _sequence_files(kind, path)
    where = str(path)
    if places is None:
        skipped += [{"source": s, "member": m,
                     "reason": f"no localization/places.lst in {where}: no label"}
                    for s, m in images.values()]
        skipped += [{"source": s, "member": m, "reason": f"{reason}, no label"}
                    for s, m, reason in unreadable.values()]
        return FrameIndex(skipped=skipped)
    entries, bad_lines = read_places_lst(*places)
    skipped += bad_lines
    ends_early = scan_tar(path).ends_early if kind == "tar" else ""
    rows, listed = [], set()
    for number, name, label in entries:
        listed.add(name)
        if name in images:
            rows.append((name, label))
        elif name in unreadable:
            s, m, reason = unreadable[name]
            skipped.append({"source": s, "member": m, "line": number, "reason": reason})
        else:
            lst_member = places[1][1]  # <seq>/localization/places.lst in a tar
            s, m = ((str(Path(path).resolve() / "std_cam" / name), "") if kind == "dir"
                    else (str(Path(path).resolve()), lst_member.removesuffix(
                        "localization/places.lst") + f"std_cam/{name}"))
            why = f" (the tar ends early: {ends_early})" if ends_early else ""
            skipped.append({"source": s, "member": m, "line": number,
                            "reason": f"named in places.lst line {number} but missing "
                                      f"from std_cam{why}"})
    for name, (s, m) in images.items():
        if name not in listed:
            skipped.append({"source": s, "member": m,
                            "reason": "not in places.lst: no label"})
    for name, (s, m, reason) in unreadable.items():
        if name not in listed:
            skipped.append({"source": s, "member": m, "reason": reason})
    n = len(rows)
    parsed = [parse_frame_name(name) or {} for name, _ in rows]
    labels = [label for _, label in rows]
    parts = []
    for label in labels:
        suffix = label.rsplit("-", 1)[1].upper() if "-" in label else ""
        parts.append(suffix if suffix in ("A", "B") else _part_of_path(seq["path"]))
    nan = float("nan")
    cols = {
        "source": [images[name][0] for name, _ in rows],
        "member": [images[name][1] for name, _ in rows],
        "label": labels,
        "category": room_category(np.array(labels, dtype=np.str_)) if n else [],
        "lab": [lab] * n,
        "part": parts,
        "path": [seq["path"]] * n,
        "sequence": [seq_name] * n,
        "sequence_id": [f"{lab}/{seq_name}"] * n,
        "condition": [seq["condition"]] * n,
        "condition_index": [seq["condition_index"]] * n,
        "timestamp": [p.get("timestamp", nan) for p in parsed],
        "x": [p.get("x", nan) for p in parsed],
        "y": [p.get("y", nan) for p in parsed],
        "heading": [p.get("heading", nan) for p in parsed],
    }
    idx = FrameIndex(cols, skipped=skipped)
    ts = idx["timestamp"]
    if n and np.isfinite(ts).all() and (np.diff(ts) < 0).any():
        idx = idx[np.argsort(ts, kind="stable")]
    return idx


def _normalise_filter(values, name, convert):
    if values is None:
        return None
    if isinstance(values, (str, int)):
        values = [values]
    out = set()
    for v in values:
        c = convert(v)
        if c is None:
            raise InputError(f"load_cold got an unknown {name} {v!r}.")
        out.add(c)
    return out


def _lab_filter(v):
    return canonical_lab(v) or None


def _sequence_filter(v):
    if isinstance(v, (int, np.integer)) or str(v).isdigit():
        return int(v)
    return str(v) if parse_sequence_name(str(v)) else None


def _condition_filter(v):
    v = str(v).lower()
    if v in ("cloudy", "night", "sunny"):
        return v
    m = re.match(r"^(cloudy|night|sunny)(\d+)$", v)
    return (m[1], int(m[2])) if m else None


def load_cold(root, labs=None, parts=None, sequences=None, conditions=None):
    """Load the COLD database as downloaded: extracted folders or the sequence tars.

    Expected layout (lab folders named as users have them: ``freiburg``,
    ``cold-freiburg``, ``Freiburg``, ``Saarbrucken``, ``saarbruecken``...; simulated
    labs ``sim-freiburg`` etc. in the same layout keep their ``sim-`` name)::

        root/
            cold-freiburg/
                seq1_cloudy1.tar            # holds seq1_cloudy1/std_cam/*.jpeg and
                seq2_night1.tar             #   seq1_cloudy1/localization/places.lst
            Saarbrucken/
                seq3_sunny2/
                    std_cam/t1152292394.730711_x0.1913420_y0.0028768_a0.0014430.jpeg
                    localization/places.lst

    ``root`` may also be one lab folder, one sequence folder or one sequence tar. Tars
    are read in place (uncompressed ``.tar``; a ``.tar.gz`` must be gunzipped first).

    Parameters
    ----------
    root : str or Path
    labs : str or list of str, optional
        Labs to keep, in any of the spellings above (``"Saarbrucken"``).
    parts : str or list of str, optional
        ``"A"`` and/or ``"B"``.
    sequences : int, str or list, optional
        Path numbers (``1``..``4``) or sequence names (``"seq1_cloudy1"``).
    conditions : str or list of str, optional
        ``"cloudy"``, ``"night"``, ``"sunny"``, or one run such as ``"night2"``.

    Returns
    -------
    FrameIndex
        Sequences sorted by lab, path, condition, condition index; frames in time
        order within each sequence (the order of ``places.lst``). The ``category`` is
        :func:`room_category` of the label; ``part`` comes from the label's
        ``-A``/``-B`` suffix, else from the path (1, 2 -> A; 3, 4 -> B). Pose columns
        are NaN for pose-less names (``t<time>.jpeg``).

    Raises
    ------
    FileNotFoundError
        ``root`` does not exist.
    ValueError
        No COLD sequence is found under ``root`` (or none matches the filters); the
        message names the path and the layout expected.

    Notes
    -----
    Nothing is ever given a guessed label. Each of these frames is skipped with a
    :class:`FrameSkippedWarning` naming the file, and recorded in ``idx.skipped`` with
    its reason: an image that ``places.lst`` names but that is missing (with the reason
    when the tar ends early), an image not in ``places.lst``, a member cut off in a
    truncated tar, a link inside a tar (not followed), a symbolic link to nothing (a
    frame or a whole sequence), a malformed ``places.lst`` line, a sequence without
    ``places.lst`` (and then a tar that ends early is one more record). Images are not
    decoded here: corrupt JPEGs are found (and recorded) when tiny images are made.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> seq = root / "cold-freiburg" / "seq1_cloudy1"
    >>> for sub in ("std_cam", "localization"):
    ...     (seq / sub).mkdir(parents=True)
    >>> name = "t1152886489.631946_x0.200554_y0.000158_a0.000639.jpeg"
    >>> _ = (seq / "std_cam" / name).write_bytes(b"not decoded here")
    >>> _ = (seq / "localization" / "places.lst").write_text(name + " 2PO1-A\\n")
    >>> idx = load_cold(root)
    >>> idx[0]["lab"], idx[0]["category"], idx[0]["part"], idx[0]["x"]
    ('freiburg', '2PO', 'A', 0.200554)
    """
    root = Path(root).expanduser()
    if not root.exists():
        raise InputNotFoundError(f"No COLD data at {root}: the path does not exist.")
    found = _find_sequences(root)
    if not found:
        raise NoColdSequencesError(f"No COLD sequences found under {root}. Expected "
                                   f"{_LAYOUT}.")
    lab_set = _normalise_filter(labs, "lab", _lab_filter)
    part_set = _normalise_filter(parts, "part", lambda v: str(v).upper()
                                 if str(v).upper() in ("A", "B") else None)
    seq_set = _normalise_filter(sequences, "sequence", _sequence_filter)
    cond_set = _normalise_filter(conditions, "condition", _condition_filter)

    chosen, seen, candidates = [], {}, []
    for lab, name, kind, path in found:
        info = parse_sequence_name(name)
        if lab_set is not None and lab not in lab_set:
            continue
        if part_set is not None and _part_of_path(info["path"]) not in part_set:
            continue
        if seq_set is not None and info["path"] not in seq_set and name not in seq_set:
            continue
        if cond_set is not None and info["condition"] not in cond_set and (
                info["condition"], info["condition_index"]) not in cond_set:
            continue
        if kind == "dangling":  # recorded, and no stand-in for the real sequence
            chosen.append((lab, name, kind, path, info))
            continue
        candidates.append((lab, name, kind, path, info))
    # a tar that cannot be read at all (cut inside its first header, not a tar): its
    # sequence is a record, not the end of the others
    unread, errors = {}, {}
    for _, _, kind, path, _ in candidates:
        if kind == "tar":
            try:
                scan_tar(path)
            except InputError as exc:
                unread[path] = " ".join(str(exc).split()).rstrip(".")
                errors[path] = exc
    # the same sequence twice (a folder and its tar): keep the first readable one, say so
    for lab, name, kind, path, info in sorted(candidates, key=lambda c: c[3] in unread):
        sid = f"{lab}/{name}"
        if sid in seen:
            warn_skipped([{"source": str(path), "member": "",
                           "reason": f"duplicate of {seen[sid]} ({sid}); not read"}])
            continue
        seen[sid] = str(path)
        chosen.append((lab, name, kind, path, info))
    if not chosen:
        raise InputError(f"No COLD sequence under {root} matches labs={labs}, parts={parts}, "
                         f"sequences={sequences}, conditions={conditions}; found "
                         f"{sorted(seen) or sorted(f'{f[0]}/{f[1]}' for f in found)}.")
    chosen.sort(key=lambda c: (c[0], c[4]["path"], c[4]["condition"],
                               c[4]["condition_index"]))
    cut = [c[3] for c in chosen if c[3] in unread]
    if cut and all(c[2] == "dangling" or c[3] in unread for c in chosen):
        raise errors[cut[0]]          # nothing readable: the tar's own error
    idx = concat_indexes(
        _load_sequence(lab, name, "unreadable" if path in unread else kind, path,
                       unread.get(path, "")) for lab, name, kind, path, _ in chosen)
    if part_set is not None and len(idx):  # a label's -A/-B suffix has the last word
        idx = idx[np.isin(idx["part"], list(part_set))]
    warn_skipped(idx.skipped)
    if len(idx) == 0:
        raise InputError(f"The COLD sequences under {root} hold no labelled frame "
                         f"({len(idx.skipped)} skipped, e.g. {idx.skipped[:1]}). Expected "
                         f"{_LAYOUT}.")
    return idx
