"""ROS bags as data, without ROS: :func:`load_rosbag` (ROS 1 ``.bag``, ROS 2 sqlite3 ``.db3``
and ``.mcap``), read with the pure-Python `rosbags` library (``pip install 'tinyplaces[ros]'``).

A bag's frame is a :class:`~tinyplaces.datasets.FrameIndex` row whose ``source`` is the bag
(a ROS 1 ``.bag`` file, a ROS 2 bag folder holding ``metadata.yaml``, or a ROS 2 storage
file ``.db3`` / ``.mcap``, as given) and whose ``member`` is ``<topic>@<t>``, ``t`` being
the time the bag recorded the message (nanoseconds), the key by which the bag indexes it
(``<topic>@<t>#<k>`` for the k-th further message of the topic at the same time). Frames
are re-read by :func:`read_bag_frames` in one pass over the time range of the frames
asked for, with each bag kept open per thread, so making tiny images of a bag reads it
once more, not once per frame. The camera messages become frames by
:func:`tinyplaces.datasets.rosimage.message_frame`: a ``CompressedImage``'s bytes go
through the same decoder as a file's.

What a bag holds, for the loader::

    /camera/image_raw/compressed   sensor_msgs/CompressedImage  (or sensor_msgs/Image)
    /place                         std_msgs/String   the room, from that time on (optional)
    /pose                          geometry_msgs/PoseStamped    x, y, heading (optional)

(the topic names are those of ``tinyplaces simulate --bag``; any image topic is read,
labels may also come from a CSV of time intervals).
"""

import csv
import math
import os
import threading
from collections import OrderedDict
from pathlib import Path

import numpy as np

from tinyplaces.datasets._index import FrameIndex
from tinyplaces.datasets._names import label_category
from tinyplaces.datasets._sources import warn_skipped
from tinyplaces.datasets.rosimage import (
    COMPRESSED_TYPE,
    IMAGE_TYPE,
    image_message_problem,
    message_frame,
)
from tinyplaces.exceptions import InputError, InputNotFoundError

__all__ = ["BAG_SUFFIXES", "LABEL_TOPIC", "find_bags", "is_bag", "load_rosbag",
           "read_bag_frames"]

BAG_SUFFIXES = (".bag", ".db3", ".mcap")
LABEL_TOPIC = "/place"
STRING_TYPE = "std_msgs/msg/String"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
IMAGE_TYPES = (IMAGE_TYPE, COMPRESSED_TYPE)
_OPEN_PER_THREAD = 4  # bags kept open by each thread


def is_bag(path):
    """Whether ``path`` is a ROS bag: a ``.bag``, ``.db3`` or ``.mcap`` file, or a folder
    holding ``metadata.yaml`` (a ROS 2 bag)."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    return p.suffix.lower() in BAG_SUFFIXES and p.is_file()


def find_bags(folder, warn=True):
    """The bags under ``folder``, in sorted order: ``.bag``, ``.db3`` and ``.mcap`` files,
    and ROS 2 bag folders (whose storage files are theirs, not bags of their own).
    ``warn``: of links to folders walked already (:func:`~tinyplaces.datasets.folders.
    walk`)."""
    from tinyplaces.datasets.folders import walk

    out = []
    for here, dirs, files in walk(folder, warn=warn):
        if "metadata.yaml" in files:
            out.append(Path(here))
            dirs[:] = []
            continue
        out += [Path(here) / f for f in sorted(files)
                if os.path.splitext(f)[1].lower() in BAG_SUFFIXES]
    return out


def _rosbags():
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise InputError("Reading ROS bags needs the rosbags library: pip install "
                         "'tinyplaces[ros]'.") from None
    return AnyReader, get_typestore(Stores.ROS2_HUMBLE)


def _signature(path):
    """(name, size, mtime) of the bag's files: a bag changed on disk is opened anew."""
    p = Path(path)
    files = sorted(f for f in p.iterdir() if f.is_file()) if p.is_dir() else [p]
    return tuple((f.name, st.st_size, st.st_mtime_ns) for f in files for st in [f.stat()])


class _Bag:
    """One open bag: its topics (name -> message type) and messages by topic and time."""

    def __init__(self, path):
        AnyReader, typestore = _rosbags()
        self.path = path
        self.signature = _signature(path)
        self.reader = None
        try:
            self.reader = AnyReader([Path(path)], default_typestore=typestore)
            self.reader.open()
        except Exception as exc:  # noqa: BLE001 (rosbags raises many kinds on a bad file)
            self.close()   # what it opened before it failed
            mend = ("rosbag reindex" if str(path).lower().endswith(".bag")
                    else "ros2 bag reindex")
            raise InputError(f"{path} is not a readable ROS bag: {type(exc).__name__}: "
                             f"{exc} (a bag cut off while it was recorded can often be "
                             f"mended with `{mend}`)") from None
        self.topics = {name: info.msgtype for name, info in self.reader.topics.items()}

    def messages(self, topic, start=None, stop=None):
        """``(t, raw bytes, message type)`` of ``topic`` in ``[start, stop)`` (ns), in time
        order."""
        conns = [c for c in self.reader.connections if c.topic == topic]
        for conn, t, raw in self.reader.messages(conns, start=start, stop=stop):
            yield t, raw, conn.msgtype

    def deserialize(self, raw, msgtype):
        return self.reader.deserialize(raw, msgtype)

    def close(self):
        try:
            if self.reader is not None:
                self.reader.close()
        except Exception:  # noqa: BLE001, S110 (closing a reader that failed half-way)
            pass


_local = threading.local()


def open_bag(path):
    """The bag at ``path``, open, from this thread's cache (reopened when the files
    changed; a forked process opens its own, never sharing a file position)."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputNotFoundError(f"No ROS bag at {path}: the path does not exist.")
    if getattr(_local, "pid", None) != os.getpid():
        _local.pid, _local.bags = os.getpid(), OrderedDict()
    bags = _local.bags
    bag = bags.get(path)
    if bag is not None and bag.signature == _signature(path):
        bags.move_to_end(path)
        return bag
    if bag is not None:
        bags.pop(path).close()
    bag = bags[path] = _Bag(path)
    while len(bags) > _OPEN_PER_THREAD:
        bags.popitem(last=False)[1].close()
    return bag


def member_name(topic, t, k=0):
    """The FrameIndex ``member`` of the ``k``-th message of ``topic`` recorded at ``t`` ns."""
    return f"{topic}@{t}" + (f"#{k}" if k else "")


def parse_member(member):
    """``"/camera@1152000974612429000#1"`` -> ``("/camera", 1152000974612429000, 1)``."""
    topic, sep, rest = str(member).rpartition("@")
    t, _, k = rest.partition("#")
    if not sep or not topic or not t.isdigit() or (k and not k.isdigit()):
        raise InputError(f"{member!r} names no message of a bag: expected <topic>@<time ns> "
                         "(as load_rosbag writes it).")
    return topic, int(t), int(k or 0)


def read_bag_frames(source, members):
    """Frames of the bag ``source``: ``(position, frame, error)`` for each of ``members``.

    ``frame`` is what :func:`~tinyplaces.datasets.rosimage.message_frame` gives (the
    bytes of a compressed image, or the decoded image of a raw one), or None with
    ``error`` a reason starting ``cannot read:`` (no such message, the bag is damaged)
    or ``cannot decode:`` (the message does not deserialize, its pixels are malformed).
    Each topic's messages are read in one pass over the time range asked for, in the
    bag's order, so positions come out of order.
    """
    try:
        bag = open_bag(source)
    except (InputError, OSError) as exc:
        for i in range(len(members)):
            yield i, None, f"cannot read: {type(exc).__name__}: {exc}"
        return
    wanted, times = {}, {}
    for i, member in enumerate(members):
        try:
            topic, t, k = parse_member(member)
        except InputError as exc:
            yield i, None, f"cannot read: {exc}"
            continue
        wanted.setdefault((topic, t, k), []).append(i)
        times.setdefault(topic, []).append(t)
    failure = {}
    for topic, ts in times.items():
        if topic not in bag.topics:
            failure[topic] = f"cannot read: {source} has no topic {topic}"
            continue
        seen = {}
        try:
            for t, raw, msgtype in bag.messages(topic, min(ts), max(ts) + 1):
                k = seen[t] = seen.get(t, -1) + 1
                positions = wanted.pop((topic, t, k), None)
                if positions is None:
                    continue
                try:
                    frame, error = message_frame(bag.deserialize(raw, msgtype)), None
                except Exception as exc:  # noqa: BLE001 (untrusted bytes: anything)
                    frame, error = None, f"cannot decode: {type(exc).__name__}: {exc}"
                for i in positions:
                    yield i, frame, error
        except Exception as exc:  # noqa: BLE001 (a damaged chunk stops the reader)
            failure[topic] = f"cannot read: {type(exc).__name__}: {exc}"
    for (topic, t, k), positions in wanted.items():
        reason = failure.get(topic) or (f"cannot read: no message "
                                        f"{member_name(topic, t, k)} in {source}")
        for i in positions:
            yield i, None, reason


# -- the loader --------------------------------------------------------------------------

def _stamp_ns(msg, t):
    """The header stamp in ns, or the bag's time ``t`` when the camera left it at zero."""
    stamp = msg.header.stamp
    ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    return ns if ns > 0 else t


def _image_topic(bag, topic):
    images = {name: kind for name, kind in bag.topics.items() if kind in IMAGE_TYPES}
    listing = ", ".join(f"{n} ({k.rsplit('/', 1)[-1]})" for n, k in sorted(images.items()))
    if topic is None:
        if len(images) == 1:
            return next(iter(images))
        if not images:
            raise InputError(f"{bag.path} has no camera topic (sensor_msgs/Image or "
                             f"sensor_msgs/CompressedImage); its topics are "
                             f"{sorted(bag.topics)}.")
        raise InputError(f"{bag.path} has {len(images)} camera topics: {listing}; choose "
                         "one (topic=..., --topic on the command line).")
    if topic not in images:
        what = (f"its topic {topic!r} is a {bag.topics[topic]} topic, not a camera topic"
                if topic in bag.topics else f"it has no topic {topic!r}")
        raise InputError(f"{bag.path}: {what}; its camera topics are {listing or 'none'}.")
    return topic


def _read_intervals(path):
    """``[(start, end, label)]`` from a CSV ``start,end,label`` (seconds; header optional)."""
    out = []
    with open(path, newline="", encoding="utf-8") as fh:
        for number, row in enumerate(csv.reader(fh), 1):
            if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
                continue
            if number == 1 and [c.strip().lower() for c in row[:3]] == ["start", "end",
                                                                       "label"]:
                continue
            try:
                start, end, label = float(row[0]), float(row[1]), row[2].strip()
            except (ValueError, IndexError):
                raise InputError(f"{path} line {number}: expected start,end,label (times in "
                                 f"seconds, a room label); got {row}.") from None
            if not (math.isfinite(start) and math.isfinite(end) and end > start and label):
                raise InputError(f"{path} line {number}: an interval needs finite times with "
                                 f"end > start and a label; got {row}.")
            out.append((start, end, label, number))
    if not out:
        raise InputError(f"{path} holds no label interval (start,end,label).")
    out.sort()
    for a, b in zip(out, out[1:], strict=False):
        if b[0] < a[1]:
            raise InputError(f"{path}: the intervals of lines {a[3]} and {b[3]} overlap "
                             f"([{a[0]}, {a[1]}) and [{b[0]}, {b[1]})).")
    return out


def _labels_from_intervals(path, stamps_s):
    """Label of each frame: the interval holding its header stamp, '' outside them."""
    intervals = _read_intervals(path)
    starts = np.array([iv[0] for iv in intervals])
    ends = np.array([iv[1] for iv in intervals])
    names = np.array([iv[2] for iv in intervals], dtype=np.str_)
    k = np.searchsorted(starts, stamps_s, side="right") - 1
    inside = (k >= 0) & (stamps_s < ends[np.clip(k, 0, None)])
    labels = np.where(inside, names[np.clip(k, 0, None)], "")
    if len(stamps_s) and not inside.any():
        raise InputError(f"No frame falls in an interval of {path}: the frames' stamps run "
                         f"from {stamps_s.min():.3f} to {stamps_s.max():.3f} s, the intervals "
                         f"from {starts.min():.3f} to {ends.max():.3f} s (times are header "
                         "stamps, in seconds, on the bag's clock).")
    return labels, f"outside every interval of {path}"


def _labels_from_topic(bag, topic, times_ns):
    """Label of each frame: the last String on ``topic`` recorded at or before it."""
    kind = bag.topics.get(topic)
    if kind != STRING_TYPE:
        raise InputError(f"{bag.path}: the label topic {topic!r} "
                         + (f"is a {kind} topic, not std_msgs/String." if kind else
                            f"does not exist; its topics are {sorted(bag.topics)}."))
    at, names = [], []
    for t, raw, msgtype in bag.messages(topic):
        try:
            names.append(str(bag.deserialize(raw, msgtype).data).strip())
            at.append(t)
        except Exception:  # noqa: BLE001, S112 (a corrupt label: the previous one holds)
            continue
    if not at:
        raise InputError(f"{bag.path}: the label topic {topic} holds no readable message.")
    k = np.searchsorted(np.asarray(at, dtype=np.int64), times_ns, side="right") - 1
    labels = np.where(k >= 0, np.asarray(names, dtype=np.str_)[np.clip(k, 0, None)], "")
    return labels, f"no label on {topic} yet"


def _poses(bag, stamps_ns):
    """x, y, heading of each frame from the bag's one PoseStamped topic (the last pose
    stamped at or before the frame), NaN without one."""
    nan = np.full(len(stamps_ns), np.nan)
    topics = [n for n, k in bag.topics.items() if k == POSE_TYPE]
    if len(topics) != 1 or not len(stamps_ns):
        return nan, nan.copy(), nan.copy()
    rows = []
    for t, raw, msgtype in bag.messages(topics[0]):
        try:
            msg = bag.deserialize(raw, msgtype)
        except Exception:  # noqa: BLE001, S112 (a corrupt pose: that pose is missing)
            continue
        p, q = msg.pose.position, msg.pose.orientation
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        rows.append((_stamp_ns(msg, t), p.x, p.y, yaw))
    if not rows:
        return nan, nan.copy(), nan.copy()
    rows.sort()
    at = np.array([r[0] for r in rows], dtype=np.int64)
    xyz = np.array([r[1:] for r in rows], dtype=np.float64)  # (n_poses, 3)
    k = np.searchsorted(at, stamps_ns, side="right") - 1
    out = np.where((k >= 0)[:, None], xyz[np.clip(k, 0, None)], np.nan)  # (n, 3)
    return out[:, 0], out[:, 1], out[:, 2]


def _bag_name(path):
    p = Path(path)
    return p.name if p.is_dir() else p.stem


def load_rosbag(path, topic=None, labels=None, *, max_gap=None):
    """Load the camera frames of a ROS bag as a FrameIndex, without ROS installed.

    Parameters
    ----------
    path : str or Path
        A ROS 1 ``.bag`` file, a ROS 2 bag folder (``metadata.yaml`` beside its storage
        files) or a ROS 2 storage file (sqlite3 ``.db3`` or ``.mcap``).
    topic : str, optional
        The camera topic (``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage``). None
        takes the bag's only one; with several, ``ValueError`` lists them.
    labels : str, Path, None or False, optional
        Where the rooms come from: a CSV file of time intervals ``start,end,label``
        (seconds, on the clock of the header stamps; header line optional; a frame takes
        the label of the interval ``[start, end)`` holding its stamp), or a topic of
        ``std_msgs/String`` carrying the room (a frame takes the last room recorded at or
        before it). None: the ``/place`` topic when the bag has one (as the simulated
        bags do), else no labels. False: no labels. Frames that get no label from a CSV
        or a topic are skipped and recorded; without labels every frame is kept.
    max_gap : float, optional
        Seconds: a gap between consecutive header stamps longer than this starts a new
        sequence (a new run for the temporal filter). None: one sequence per bag.

    Returns
    -------
    FrameIndex
        One row per camera message in header-stamp order (the bag's time when a stamp is
        zero): ``source`` the bag, ``member`` ``<topic>@<bag time ns>``, ``timestamp``
        the header stamp (s), ``label`` the room as labelled, ``category`` its COLD room
        where it is a COLD label (``2PO1-A`` -> ``2PO``; else the label), ``sequence`` the bag's
        name (``<name>/<k>`` after gaps), ``sequence_id`` ``<bag>::<topic>`` (``#<k>``
        after gaps), ``x``, ``y``, ``heading`` from the bag's PoseStamped topic when it
        has exactly one. A message that does not deserialize is skipped and recorded
        with its time, like a corrupt file; one whose pixels are corrupt is skipped when
        its tiny image is made.

    Raises
    ------
    ValueError
        No or several camera topics, an image encoding or format that is not read
        (naming it; see :mod:`tinyplaces.datasets.rosimage`), bad label file or topic,
        or the rosbags library is missing.
    FileNotFoundError
        ``path`` does not exist.

    Examples
    --------
    >>> from tinyplaces.datasets import load_rosbag
    >>> idx = load_rosbag("run.bag")                                    # doctest: +SKIP
    >>> idx = load_rosbag("run_ros2/", topic="/camera/image_raw",
    ...                   labels="rooms.csv", max_gap=2.0)              # doctest: +SKIP
    """
    path = Path(path).expanduser()
    if not path.exists():
        raise InputNotFoundError(f"No ROS bag at {path}: the path does not exist.")
    if not is_bag(path):
        raise InputError(f"{path} is not a ROS bag: expected a .bag file, a .db3 or .mcap "
                         "file, or a ROS 2 bag folder holding metadata.yaml.")
    if max_gap is not None and not (isinstance(max_gap, (int, float)) and max_gap > 0):
        raise InputError(f"max_gap must be a positive number of seconds or None; got "
                         f"{max_gap!r}.")
    source = str(path)
    bag = open_bag(source)
    topic = _image_topic(bag, topic)
    rows, skipped, refused, seen = [], [], [], {}
    for t, raw, msgtype in bag.messages(topic):
        k = seen[t] = seen.get(t, -1) + 1
        member = member_name(topic, t, k)
        try:
            msg = bag.deserialize(raw, msgtype)
            stamp = _stamp_ns(msg, t)
        except Exception as exc:  # noqa: BLE001 (untrusted bytes: anything)
            skipped.append({"source": source, "member": member, "timestamp": t / 1e9,
                            "reason": f"cannot decode: {type(exc).__name__}: {exc}"})
            continue
        problem = image_message_problem(msg)
        if problem is not None:   # one corrupt message is a skipped frame
            refused.append({"source": source, "member": member, "timestamp": stamp / 1e9,
                            "reason": problem})
            continue
        rows.append((stamp, t, member))
    if refused and not rows:   # the topic's encoding: not a frame's fault, the bag's
        raise InputError(f"{source} topic {topic}: {refused[0]['reason']}"
                         + (f" (all {len(refused)} messages)." if len(refused) > 1 else "."))
    skipped += refused
    rows.sort()
    stamps_ns = np.array([r[0] for r in rows], dtype=np.int64)
    times_ns = np.array([r[1] for r in rows], dtype=np.int64)
    stamps = stamps_ns / 1e9
    members = [r[2] for r in rows]

    if labels is None and bag.topics.get(LABEL_TOPIC) == STRING_TYPE:
        labels = LABEL_TOPIC
    if labels is None or labels is False:
        label_of, no_label = np.full(len(rows), "", dtype=np.str_), None
    elif isinstance(labels, str) and labels in bag.topics:
        label_of, no_label = _labels_from_topic(bag, labels, times_ns)
    elif Path(labels).expanduser().is_file():
        label_of, no_label = _labels_from_intervals(Path(labels).expanduser(), stamps)
    else:
        raise InputError(f"labels={labels!r} is neither a CSV file of start,end,label "
                         f"intervals nor a topic of {source} (its topics are "
                         f"{sorted(bag.topics)}).")

    name = _bag_name(path)
    run = np.zeros(len(rows), dtype=np.int64)
    if max_gap is not None and len(rows) > 1:
        run[1:] = np.cumsum(np.diff(stamps) > max_gap)
    split = run.max(initial=0) > 0
    sequence = [f"{name}/{r + 1}" if split else name for r in run]
    sequence_id = [f"{source}::{topic}" + (f"#{r + 1}" if split else "") for r in run]
    x, y, heading = _poses(bag, stamps_ns)
    keep = np.ones(len(rows), dtype=bool)
    if no_label is not None:
        keep = label_of != ""
        skipped += [{"source": source, "member": members[i], "timestamp": float(stamps[i]),
                     "reason": no_label} for i in np.flatnonzero(~keep)]
    keep_i = np.flatnonzero(keep)
    category = label_category(label_of[keep_i]) if len(keep_i) else np.array([], np.str_)
    index = FrameIndex({
        "source": [source] * len(keep_i),
        "member": [members[i] for i in keep_i],
        "label": label_of[keep_i],
        "category": category,
        "sequence": [sequence[i] for i in keep_i],
        "sequence_id": [sequence_id[i] for i in keep_i],
        "timestamp": stamps[keep_i],
        "x": x[keep_i], "y": y[keep_i], "heading": heading[keep_i],
    }, skipped=skipped)
    if skipped:
        warn_skipped(skipped)
    return index
