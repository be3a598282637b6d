"""Names in the COLD and KTH-IDOL2 databases: frame file names, labs, sequences, rooms.

Frame names (Ullah et al. 2007; Luo et al. 2006), the number format differing by lab
(Freiburg ``%0.6f``, Ljubljana ``%g``, Saarbruecken ``%0.7f``)::

    t1152886489.631946_x0.200554_y0.000158_a0.000639.jpeg     COLD, with pose
    t1152886489.631946.jpeg                                   COLD, without pose
    t1138915470.423443_rPA_x6.20243_y8.58076_a-1.67569.png    IDOL2, room in the name
"""

import re

import numpy as np

__all__ = ["ROOM_NAMES", "canonical_lab", "parse_frame_name", "parse_sequence_name",
           "room_category"]

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?(?:nan|inf)"
FRAME_NAME = re.compile(
    rf"^t(?P<t>{_NUM})(?:_r(?P<room>[A-Za-z0-9-]+?))?"
    rf"(?:_x(?P<x>{_NUM})_y(?P<y>{_NUM})_a(?P<a>{_NUM}))?"
    r"\.(?P<ext>jpe?g|png|ppm|pgm|bmp)$",
    re.IGNORECASE,
)
SEQUENCE_NAME = re.compile(r"^seq(?P<path>\d+)_(?P<condition>cloudy|night|sunny)"
                           r"(?P<index>\d+)$", re.IGNORECASE)
CONDITION_NAME = re.compile(r"^(?P<condition>cloudy|night|sunny)(?P<index>\d+)$",
                            re.IGNORECASE)

# lower-case alias (after dropping a "cold" prefix and non-letters) -> canonical lab
_LAB_ALIASES = {
    "freiburg": "freiburg",
    "ljubljana": "ljubljana",
    "saarbruecken": "saarbruecken",
    "saarbrucken": "saarbruecken",
    "saarbrcken": "saarbruecken",
    "saarbrücken": "saarbruecken",
}
# What the COLD room categories are (Ullah et al. 2007), for figure legends and reports.
ROOM_NAMES = {
    "CR": "corridor", "PA": "printer area", "1PO": "one-person office",
    "2PO": "two-person office", "LO": "large office", "KT": "kitchen",
    "TL": "toilet (bathroom)", "ST": "stairs area", "LAB": "lab", "TR": "terminal room",
    "RL": "robot lab", "CNR": "conference room",
}
_SIM_PREFIX = re.compile(r"^sim[-_ ]?", re.IGNORECASE)


def canonical_lab(name):
    """The canonical lab of a folder name, or ``None`` when it names no COLD lab.

    ``cold-freiburg``, ``Freiburg``, ``COLD_Freiburg`` -> ``freiburg``;
    ``Saarbrucken``, ``saarbruecken``, ``Saarbrücken`` -> ``saarbruecken``. A simulated
    lab keeps its ``sim-`` prefix and is never mapped to a real one:
    ``sim-Saarbrucken`` -> ``sim-saarbruecken``.
    """
    name = str(name).strip()
    sim = _SIM_PREFIX.match(name)
    rest = name[sim.end():] if sim else name
    key = rest.lower()
    key = re.sub(r"^cold", "", key)
    key = re.sub(r"[^a-zü]", "", key)
    lab = _LAB_ALIASES.get(key)
    if lab is None:
        return None
    return f"sim-{lab}" if sim else lab


def room_category(label):
    """The room category of a COLD label: the label without its ``-A``/``-B`` part
    suffix and without trailing digits.

    ``2PO1-A`` -> ``2PO``, ``CR-B`` -> ``CR``, ``PA`` -> ``PA``, ``LAB`` -> ``LAB``.
    Accepts a string (returns a string) or an array of strings (returns an array).
    """
    if isinstance(label, str):
        return re.sub(r"\d+$", "", re.sub(r"-[AaBb]$", "", label.strip()))
    labels = np.asarray(label)
    return np.array([room_category(str(v)) for v in labels.ravel()],
                    dtype=np.str_).reshape(labels.shape)


_COLD_LIKE = re.compile(r"^[0-9A-Z]+(?:-[AB])?$")   # 2PO1-A, CR, LAB: upper case


def warn_merged_labels(labels, categories, where):
    """Warn, naming them, where :func:`room_category` read distinct labels as one room
    and they do not look like COLD's (upper case, e.g. ``2PO1-A`` and ``2PO2-A`` are both
    the room ``2PO`` by design); a user's ``office1`` and ``office2`` became ``office``."""
    groups = {}
    for label, category in set(zip(labels, categories, strict=True)):
        groups.setdefault(category, set()).add(label)
    merged = sorted((c, sorted(ls)) for c, ls in groups.items()
                    if len(ls) > 1 and not all(_COLD_LIKE.match(v) for v in ls))
    if merged:
        import warnings

        shown = "; ".join(f"{', '.join(map(repr, ls))} -> {c!r}" for c, ls in merged[:3])
        more = f" (and {len(merged) - 3} more)" if len(merged) > 3 else ""
        warnings.warn(f"{where}: distinct labels read as one room by COLD's rule (the "
                      f"-A/-B part and trailing digits dropped): {shown}{more}. Give a "
                      "'category' column to name the rooms yourself.", UserWarning,
                      stacklevel=3)


def parse_frame_name(name):
    """Parse a COLD or IDOL2 frame file name.

    Returns a dict with ``timestamp``, ``x``, ``y``, ``heading`` (floats, NaN when
    absent) and ``room`` (``""`` when absent), or ``None`` when the name follows none of
    the formats.
    """
    m = FRAME_NAME.match(name.rsplit("/", 1)[-1])
    if m is None:
        return None
    nan = float("nan")
    return {
        "timestamp": float(m["t"]),
        "room": m["room"] or "",
        "x": float(m["x"]) if m["x"] is not None else nan,
        "y": float(m["y"]) if m["y"] is not None else nan,
        "heading": float(m["a"]) if m["a"] is not None else nan,
    }


def parse_sequence_name(name):
    """``seq3_night2`` -> ``{"path": 3, "condition": "night", "condition_index": 2}``,
    or ``None`` for any other name."""
    m = SEQUENCE_NAME.match(name)
    if m is None:
        return None
    return {"path": int(m["path"]), "condition": m["condition"].lower(),
            "condition_index": int(m["index"])}
