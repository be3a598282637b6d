"""What the commands read: a DATA path (labelled data set) or INPUT paths (frames to
predict), discovered into a :class:`~tinyplaces.datasets.FrameIndex`.

    load_data(path)       DATA: a COLD tree or tar, an image folder with one sub-folder
                          per room, a CSV manifest, a ROS bag or a folder of bags
                          -> (FrameIndex, kind)
    load_inputs(paths)    INPUT...: image files, image folders, COLD sequences (folders or
                          tars), tars of images, ROS bags; no labels needed -> FrameIndex

A tiny-image store made by ``tinyplaces tinyfy`` is DATA too; it is opened by
:func:`tinyplaces.preprocessing.cache.load_tiny`, which calls :func:`load_data` for
everything else.
"""

import math
import os
import re
import tarfile
import warnings
from pathlib import Path

from tinyplaces.datasets._index import FrameIndex, concat_indexes
from tinyplaces.datasets._names import parse_frame_name, parse_sequence_name
from tinyplaces.datasets._sources import (
    dangling_link,
    read_frame_bytes,
    scan_tar,
    warn_skipped,
)
from tinyplaces.datasets.cold import NoColdSequencesError, load_cold, read_places_lst
from tinyplaces.datasets.folders import (
    IMAGE_EXTENSIONS,
    hidden,
    load_image_folder,
    load_manifest,
    walk,
)
from tinyplaces.datasets.rosbag import LABEL_TOPIC, find_bags, is_bag, load_rosbag, open_bag
from tinyplaces.exceptions import InputError, InputNotFoundError

__all__ = ["NOT_READ", "load_data", "load_inputs", "refuse_selections"]

# The end of the reason of a skipped record that stands for a whole input file (a tar
# that cannot be read, a link to nothing), not for one of its frames: predict gives it
# a row of its own
NOT_READ = ": not read"
# why a file named .tar is not read: it names the three ways it happens
_UNREADABLE_TAR = "not a readable tar (empty, cut off inside its first header, or not a tar)"


def refuse_selections(path, what, hint, *selections):
    """COLD run selections make no sense for a manifest or a store: say so."""
    if any(v is not None for v in selections):
        raise InputError(f"{path} is {what}: --lab, --part, --sequence and --condition "
                         f"select COLD runs; {hint}.")


def _labelled_bags(path, bags, topic, labels):
    """The frames of ``bags`` (DATA: their labels are needed), one sequence per bag."""
    indexes = [load_rosbag(b, topic=topic, labels=labels) for b in bags]
    how = ("give the rooms as a CSV of start,end,label intervals or a std_msgs/String "
           "topic (--labels).")
    unlabelled = [b for b, ix in zip(bags, indexes, strict=True)
                  if len(ix) and not (ix["label"] != "").any()]
    if len(unlabelled) == sum(len(ix) > 0 for ix in indexes):
        raise InputError(f"{path} holds no labelled frame: "
                         + (f"its bags have no {LABEL_TOPIC} topic (std_msgs/String); "
                            if labels is None else "") + how)
    if unlabelled:   # its frames would be a room named "" beside the others' rooms
        more = f" (and {len(unlabelled) - 1} more)" if len(unlabelled) > 1 else ""
        raise InputError(f"{unlabelled[0]}{more} holds no labelled frame where the other "
                         f"bags of {path} do"
                         + (f": it has no {LABEL_TOPIC} topic (std_msgs/String)"
                            if labels is None else "")
                         + f"; leave it out, or {how}")
    return concat_indexes(indexes)


def load_data(path, *, labs=None, parts=None, sequences=None, conditions=None, topic=None,
              labels=None):
    """A FrameIndex for a data path: a COLD tree or tar (real or simulated), an image
    folder with one sub-folder per room, a CSV manifest, a ROS bag, or a folder holding
    ROS bags (and no images: a simulated world with its bags is read as COLD).

    ``topic`` and ``labels`` apply to bags (see
    :func:`tinyplaces.datasets.load_rosbag`: the camera topic, and a CSV of time
    intervals or a String topic of rooms; by default the bag's ``/place``)."""
    path = Path(path).expanduser()
    if not path.exists():
        raise InputNotFoundError(f"No data at {path}: the path does not exist.")
    if path.is_file() and path.suffix.lower() == ".csv":
        refuse_selections(path, "a manifest", "list the frames you want in it instead",
                           labs, parts, sequences, conditions)
        return load_manifest(path), "manifest"
    if is_bag(path):
        refuse_selections(path, "a ROS bag", "give the bags of the runs you want",
                          labs, parts, sequences, conditions)
        return _labelled_bags(path, [path], topic, labels), "rosbag"
    # (a sequence's .tar that is no readable tar: load_cold names what is wrong with it)
    sequence_tar = path.suffix.lower() == ".tar" and parse_sequence_name(path.stem)
    if path.is_file() and not sequence_tar and not tarfile.is_tarfile(path):
        raise InputError(f"{path} is not a data set: expected a COLD tree or tar, an image "
                         "folder with one sub-folder per room, a CSV manifest or a ROS "
                         "bag.")
    try:
        return load_cold(path, labs=labs, parts=parts, sequences=sequences,
                         conditions=conditions), "cold"
    except NoColdSequencesError as cold_error:
        # only where there is no COLD sequence at all: a COLD tree with a mistake in it
        # (a lab folder not recognised, no labelled frame) says so, rather than being
        # read as an image folder whose "rooms" are its runs
        if any(v is not None for v in (labs, parts, sequences, conditions)) or \
                path.is_file():
            raise
        try:
            return load_image_folder(path), "folder"
        except (ValueError, FileNotFoundError) as folder_error:
            bags = find_bags(path, warn=False)   # load_image_folder walked it, warned
            if bags:
                return _labelled_bags(path, bags, topic, labels), "rosbag"
            raise InputError(f"{path} is neither a COLD tree ({cold_error}), an image "
                             f"folder ({folder_error}), nor a folder of ROS bags.") from None


def _time_key(name):
    """Sort key of a frame name: the COLD/IDOL timestamp when the name has one, else the
    name with its digit runs compared as numbers (frame_2 before frame_10)."""
    parsed = parse_frame_name(name)
    if parsed is not None:
        return (0, parsed["timestamp"], ())
    return (1, 0.0, tuple((0, int(t), "") if t.isdigit() else (1, 0, t)
                          for t in re.split(r"(\d+)", name)))


def _name_stamps(names):
    """The COLD/IDOL timestamp (s) in each frame name (a path or a tar member), NaN where
    the name holds none: the frames' ``timestamp`` (a bag's are its header stamps)."""
    out = []
    for name in names:
        parsed = parse_frame_name(os.path.basename(name))
        out.append(parsed["timestamp"] if parsed is not None else math.nan)
    return out


def _sequences_of(names):
    """Group frame names (file paths or tar members) by their folder, each group in time
    order: a COLD ``std_cam/`` folder is one run. Where a folder has a ``std_cam/``
    sub-folder (a COLD sequence), only the perspective camera's frames are taken: the
    omnidirectional ``omni_cam/`` images beside them are another camera, not frames of
    the run. Returns [(folder, [names...]), ...]."""
    groups = {}
    for name in names:
        groups.setdefault(os.path.dirname(name), []).append(name)
    runs = {os.path.dirname(f) for f in groups if os.path.basename(f) == "std_cam"}
    return [(folder, sorted(group, key=_time_key)) for folder, group in sorted(groups.items())
            if os.path.basename(folder) == "std_cam" or os.path.dirname(folder) not in runs]


def _listed_members(p, tar):
    """The members that the tar's ``places.lst`` files name (COLD's
    ``<seq>/localization/places.lst`` names frames of ``<seq>/std_cam/``), or None when
    the tar holds no readable listing."""
    named = None
    for lst in sorted(m for m in tar.members if os.path.basename(m) == "places.lst"):
        folder = os.path.dirname(lst)
        if os.path.basename(folder) == "localization":
            folder = os.path.join(os.path.dirname(folder), "std_cam")
        text = read_frame_bytes(str(p), lst).decode("utf-8", errors="replace")
        entries, _ = read_places_lst(text, (str(p), lst))
        named = (named or []) + [os.path.join(folder, name) for _, name, _ in entries]
    return named


def _tar_frames(p, is_image, kinds):
    """The FrameIndex parts of one tar of images: one sequence per member folder.

    Besides its whole image members, the frames of a tar include those that cannot be
    read, so that they come out as skipped, in their place in the sequence: members cut
    off, links (not followed), and images that a ``places.lst`` in the tar names but the
    tar lacks (a tar that ends early). A tar that ends early and holds no listing to say
    what is missing warns and records that."""
    tar = scan_tar(p)  # raises ValueError naming the file when it cannot be read at all
    def is_frame(m):    # as in a folder: __MACOSX/ and ._ copies (macOS's tar) are none
        return is_image(m) and not any(hidden(part) for part in m.split("/"))

    members = [m for m in tar.members if is_frame(m)]
    members += [m for m in sorted(tar.truncated) if is_frame(m)]
    members += [m for m in sorted(tar.links) if is_frame(m)]
    listed = _listed_members(p, tar)
    present = set(members)
    missing = [m for m in dict.fromkeys(listed or []) if is_frame(m) and m not in present]
    members += missing
    skipped = []
    if tar.ends_early:
        lost = (f"{len(missing)} frames that its places.lst names are missing and come "
                "out as skipped" if listed is not None else
                "frames after that are missing (it holds no places.lst to name them)")
        skipped.append({"source": str(p), "member": "",
                        "reason": f"the tar ends early ({tar.ends_early}); {lost}"})
        warn_skipped(skipped, stacklevel=4)
    if not members:
        raise InputError(f"{p} holds no image files ({kinds})"
                         + (f": it ends early ({tar.ends_early})." if tar.ends_early
                            else "."))
    parts = [FrameIndex({"source": [str(p)] * len(group), "member": group,
                         "sequence_id": [f"{p}::{folder}"] * len(group),
                         "timestamp": _name_stamps(group)})
             for folder, group in _sequences_of(members)]
    if skipped:
        parts[-1] = FrameIndex(parts[-1].to_dict(), skipped=skipped)
    return parts


def _folder_bags(bags, topic):
    """The frames of a folder's bags. One that cannot be opened (cut off, not a bag) or
    has no camera topic (a bag of labels, of poses) is a warning and a record, not the
    end of the others (as an unreadable tar of a folder is); one without the ``topic``
    asked for is a record where another bag has it, else that is an error (a typo)."""
    from tinyplaces.datasets.rosbag import IMAGE_TYPES

    parts, unread, lacking = [], [], []

    def record(b, why):
        unread.append({"source": str(b), "member": "",
                       "reason": f"{' '.join(why.split()).rstrip('.')}{NOT_READ}"})

    for b in bags:
        try:
            bag = open_bag(b)
        except InputError as exc:
            record(b, str(exc))
            continue
        cameras = [t for t, kind in bag.topics.items() if kind in IMAGE_TYPES]
        if not cameras:
            record(b, f"{b} has no camera topic (its topics are {sorted(bag.topics)})")
        elif topic is not None and topic not in cameras:
            lacking.append(b)
        elif topic is None and len(cameras) > 1:   # raises: the user chooses the camera
            parts.append(load_rosbag(b, topic=topic, labels=False))
        else:
            try:
                parts.append(load_rosbag(b, topic=topic, labels=False))
            except InputError as exc:   # the bag's own (a topic of depth images only)
                record(b, str(exc))
    if lacking and not parts:
        load_rosbag(lacking[0], topic=topic, labels=False)   # raises: no such topic
    for b in lacking:
        record(b, f"{b} has no camera topic {topic!r}")
    warn_skipped(unread, stacklevel=4)
    return parts + ([FrameIndex(skipped=unread)] if unread else [])


def load_inputs(inputs, *, topic=None):
    """A FrameIndex over image files, image folders, COLD sequences (folders or tars) and
    ROS bags.

    Labels are not needed to predict, so every image is a frame: nothing listed in, or
    missing from, a ``places.lst`` is dropped. Each folder that holds images (a COLD
    ``std_cam/`` folder, say) and each folder inside a tar is one sequence for the
    temporal filter, its frames in time order (the COLD/IDOL timestamp in the name, else
    the name, numbers compared as numbers); tars inside a folder (COLD as downloaded) are
    read like tars given directly; a run of image files given one by one is one sequence
    in the order given. In a COLD sequence only ``std_cam/`` frames are taken. A ROS bag
    is one sequence, its camera topic's frames (``topic``, needed when it has several) in
    header-stamp order; a folder holding bags and no images is read as
    its bags (in one that holds both, the bags are left out with a warning: a simulated
    world's bags are copies of its images). In a folder, a ``.tar`` (or a bag) that
    cannot be read as one is skipped with a warning and recorded; hidden files and
    folders and ``__MACOSX/`` are not frames and are left out.
    """
    def is_image(name):
        return Path(name).suffix.lower() in IMAGE_EXTENSIONS

    kinds = ", ".join(IMAGE_EXTENSIONS)
    parts = []
    run = 0          # consecutive image files given one by one: one sequence, in order
    for raw in inputs:
        p = Path(raw).expanduser()
        if not p.exists():
            link = dangling_link(p)
            raise InputNotFoundError(f"No input at {p}: "
                                     + (f"it is {link}." if link else "the path does not "
                                        "exist."))
        if p.is_file() and is_image(p.name):
            parts.append(FrameIndex({"source": [str(p)],
                                     "sequence_id": [f"<image files {run}>"],
                                     "timestamp": _name_stamps([p.name])}))
            continue
        run += 1
        if is_bag(p):
            parts.append(load_rosbag(p, topic=topic, labels=False))
            continue
        if p.is_dir():
            files, tars, unread = [], [], []
            # hidden ones left out (.ipynb_checkpoints/, ._x.jpg, __MACOSX/), links to
            # folders followed (Path.rglob does not, before Python 3.13)
            for f in (Path(folder) / name for folder, _, names in walk(p) for name in names):
                if is_image(f.name) and (f.is_file() or dangling_link(f)):
                    files.append(f.as_posix())  # a link to nothing: a skipped frame
                elif f.is_file() and f.suffix.lower() == ".tar" and tarfile.is_tarfile(f):
                    tars.append(f)
                elif f.suffix.lower() == ".tar" and dangling_link(f):
                    unread.append({"source": str(f), "member": "",
                                   "reason": f"{dangling_link(f)}{NOT_READ}"})
                elif f.is_file() and f.suffix.lower() == ".tar":   # empty, cut, not a tar
                    unread.append({"source": str(f), "member": "",
                                   "reason": f"{_UNREADABLE_TAR}{NOT_READ}"})
            warn_skipped(unread, stacklevel=3)
            if unread:
                parts.append(FrameIndex(skipped=unread))
            bags = find_bags(p, warn=False)   # walked above, warnings said
            if not files and not tars and bags:
                parts += _folder_bags(bags, topic)
                continue
            if bags:
                warnings.warn(f"{p} holds image files and {len(bags)} ROS bags: the bags "
                              "are left out (give them by name to read them).", UserWarning,
                              stacklevel=2)
            if not files and not tars and unread:
                continue            # only unreadable tars: their records are the answer
            if not files and not tars:
                raise InputError(f"{p} holds no image files ({kinds}), no tars of them and "
                                 "no ROS bags.")
            for folder, group in _sequences_of(files):
                parts.append(FrameIndex({"source": group,
                                         "sequence_id": [folder] * len(group),
                                         "timestamp": _name_stamps(group)}))
            for t in sorted(tars):
                parts += _tar_frames(t, is_image, kinds)
            continue
        if not tarfile.is_tarfile(p):
            if p.suffix.lower() == ".tar":
                raise InputError(f"{p} is {_UNREADABLE_TAR}.")
            raise InputError(f"{p} is neither an image file ({kinds}), a folder, a tar of "
                             "images, nor a ROS bag.")
        parts += _tar_frames(p, is_image, kinds)
    return concat_indexes(parts)

