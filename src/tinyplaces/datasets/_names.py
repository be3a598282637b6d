"""Names in the COLD and KTH-IDOL2 databases: frame file names, labs, sequences, rooms.

Frame names (Ullah et al. 2007; Luo et al. 2006), the number format differing by lab
(Freiburg ``%0.6f``, Ljubljana ``%g``, Saarbruecken ``%0.7f``)::

    t1152886489.631946_x0.200554_y0.000158_a0.000639.jpeg     COLD, with pose
    t1152886489.631946.jpeg                                   COLD, without pose
    t1138915470.423443_rPA_x6.20243_y8.58076_a-1.67569.png    IDOL2, room in the name
"""

import re

import numpy as np

__all__ = ["ROOM_NAMES", "canonical_lab", "label_category", "parse_frame_name",
           "parse_sequence_name", "room_category"]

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


def label_category(label):
    """The room of a label a user wrote (a manifest's, a bag's): its COLD room category
    where it is a COLD label of one of COLD's rooms (:data:`ROOM_NAMES`), e.g. ``2PO1-A``
    -> ``2PO``, ``CR-B`` -> ``CR``; otherwise the label itself (stripped), so that
    ``office1`` and ``office2``, ``Room 101`` and ``Room 102``, ``R1`` and ``R2`` stay
    distinct rooms. Accepts a string (returns a string) or an array of strings (returns
    an array).

    >>> label_category("1PO2-B"), label_category("Room 101"), label_category("hall-b")
    ('1PO', 'Room 101', 'hall-b')
    """
    if isinstance(label, str):
        label = label.strip()
        room = room_category(label)
        return room if _COLD_LIKE.match(label) and room in ROOM_NAMES else label
    labels = np.asarray(label)
    return np.array([label_category(str(v)) for v in labels.ravel()],
                    dtype=np.str_).reshape(labels.shape)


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
