"""Reading frames where they lie: plain files, members of an uncompressed tar, messages of
a ROS bag (:mod:`tinyplaces.datasets.rosbag`).

A tar is read without unpacking it: its headers are scanned once (cached per file,
keyed by path, size and modification time) into ``member -> (offset, size)``, and a
member's bytes are then one ``pread``. What a scan finds besides whole members is kept
so that loaders can skip it with a record instead of handing a broken frame on, or
losing frames silently:

- a member whose data runs past the end of the file (a download cut off mid-member):
  ``truncated``;
- links (hard or symbolic) are not followed: ``links``, and reading one raises;
- a tar that ends early: cut off inside a member, at a member boundary or inside a
  header, or damaged there, so that the two zero blocks that end a tar are not where
  the last member ends: ``ends_early`` says how (Python's ``tarfile`` reads such a tar
  as a shorter, complete one).

Bags are read by :func:`read_frames` many frames at a time (a pass over their time
range), not a frame per call.
"""

import functools
import os
import tarfile
import warnings

from tinyplaces.exceptions import InputError, InputNotFoundError

__all__ = ["FrameSkippedWarning", "TarMap", "dangling_link", "is_bag_source", "read_frame",
           "read_frame_bytes", "read_frames", "scan_tar", "warn_skipped"]

# How many per-frame warnings one call emits before it summarises the rest.
MAX_WARNINGS = 10


class FrameSkippedWarning(UserWarning):
    """A frame was left out (unreadable, missing, unlabelled...); see ``idx.skipped``."""


def warn_skipped(records, *, stacklevel=3):
    """Warn once per skipped record (naming the file), summarising past MAX_WARNINGS."""
    for rec in records[:MAX_WARNINGS]:
        where = rec["source"] + (f"::{rec['member']}" if rec.get("member") else "")
        warnings.warn(f"skipped {where}: {rec['reason']}", FrameSkippedWarning,
                      stacklevel=stacklevel)
    if len(records) > MAX_WARNINGS:
        warnings.warn(f"... and {len(records) - MAX_WARNINGS} more frames skipped; "
                      "the index's 'skipped' record lists them all.", FrameSkippedWarning,
                      stacklevel=stacklevel)


class TarMap:
    """Members of one tar: ``members`` name -> (offset, size) of the whole regular
    files; ``truncated`` names whose data run past the end of the file; ``links`` name
    -> what it links to (``"a symbolic link to x.jpeg"``); ``error`` a message when a
    header could not be parsed; ``ends_early`` a message when the tar does not end where
    its last member does (cut off or damaged: members may be missing), else ``""``."""

    def __init__(self, path, members, truncated, error, links=None, ends_early=""):
        self.path = path
        self.members = members
        self.truncated = truncated
        self.error = error
        self.links = links or {}
        self.ends_early = ends_early


_BLOCK = tarfile.BLOCKSIZE  # 512


@functools.lru_cache(maxsize=64)
def _scan_tar_cached(path, size, mtime_ns):
    members, truncated, links, error = {}, set(), {}, ""
    end, last, n = 0, None, 0  # where the last header's data end (padded), its name
    try:
        tf = tarfile.open(path, mode="r:")
    except (tarfile.TarError, OSError) as exc:
        raise InputError(f"{path} is not a readable uncompressed tar file: {exc}") from exc
    with tf:
        while True:
            try:
                info = tf.next()
            except (tarfile.TarError, OSError, EOFError) as exc:
                error = f"tar headers unreadable after {len(members)} members: {exc}"
                break
            if info is None:
                break
            n += 1
            last = info.name
            end = info.offset_data + -(-info.size // _BLOCK) * _BLOCK
            if info.islnk() or info.issym():
                kind = "hard" if info.islnk() else "symbolic"
                links[info.name] = f"a {kind} link to {info.linkname}"
            elif not info.isfile():
                continue
            elif info.offset_data + info.size > size:
                truncated.add(info.name)
            else:
                members[info.name] = (info.offset_data, info.size)
    after = f"after {n} members" + (f" (the last {last})" if last else "")
    if last in truncated:
        ends_early = f"it is cut off inside its last member, {last}"
    elif error:
        ends_early = error
    elif _read_at(path, end, 2 * _BLOCK) != bytes(2 * _BLOCK):
        ends_early = (f"the two zero blocks that end a tar are missing {after}: the "
                      "file is cut off there (at a member boundary or inside a header) "
                      "or damaged")
    else:
        ends_early = ""
    return TarMap(path, members, frozenset(truncated), error, links, ends_early)


def _read_at(path, offset, size):
    fd = os.open(path, os.O_RDONLY)
    try:
        return os.pread(fd, size, offset)
    finally:
        os.close(fd)


def dangling_link(path):
    """``"a symbolic link to T, which does not exist"`` when ``path`` is one, else
    ``""``."""
    try:
        if os.path.islink(path) and not os.path.exists(path):
            return f"a symbolic link to {os.readlink(path)}, which does not exist"
    except OSError:
        pass
    return ""


def scan_tar(path):
    """Scan (or fetch from the cache) the member map of the tar at ``path``."""
    path = os.fspath(path)
    st = os.stat(path)
    return _scan_tar_cached(path, st.st_size, st.st_mtime_ns)


def is_bag_source(source):
    """Whether frames of ``source`` are messages of a ROS bag (by its name, or a folder:
    a file or tar is never one), without opening it."""
    from tinyplaces.datasets.rosbag import BAG_SUFFIXES

    return os.path.splitext(source)[1].lower() in BAG_SUFFIXES or os.path.isdir(source)


def _read_file(path):
    """The whole file's bytes by system calls: its size, then one read of one byte more
    (``open(path, "rb").read()`` goes through a buffered reader: 28 us against 16 us for
    a 42 KB frame here, on every frame). A short read, or a file grown since its size was
    taken, is read on to its end."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_BINARY", 0))
    try:
        size = os.fstat(fd).st_size
        data = os.read(fd, size + 1)
        if len(data) == size:
            return data
        parts, got = [data], len(data)
        while chunk := os.read(fd, max(size + 1 - got, 1 << 16)):   # what is left, at least
            parts.append(chunk)
            got += len(chunk)
        return b"".join(parts)
    except OSError as exc:   # a folder, an I/O error: named, as open() names it
        if exc.filename is None:
            raise type(exc)(exc.errno, exc.strerror, path) from None
        raise
    finally:
        os.close(fd)


def read_frame_bytes(source, member=""):
    """The bytes of a frame: the file ``source``, the member ``member`` of the tar
    ``source``, or the compressed image ``member`` of the bag ``source``. Raises
    ``OSError`` (missing, truncated) or ``ValueError`` (not a tar; a raw image message,
    which has no encoded bytes: see :func:`read_frame`)."""
    source = os.fspath(source)
    if member and is_bag_source(source):
        data = read_frame(source, member)
        if not isinstance(data, (bytes, bytearray)):
            raise InputError(f"{source}::{member} is a raw sensor_msgs/Image, not encoded "
                             "image bytes; read_frame gives its decoded image.")
        return data
    if not member:
        try:
            return _read_file(source)
        except FileNotFoundError:
            link = dangling_link(source)
            if link:
                raise InputNotFoundError(f"{source} is {link}") from None
            raise
    tmap = scan_tar(source)
    if member in tmap.truncated:
        raise OSError(f"member {member} is cut off in {source}")
    if member in tmap.links:
        raise OSError(f"member {member} of {source} is {tmap.links[member]}: links in a "
                      "tar are not followed")
    try:
        offset, size = tmap.members[member]
    except KeyError:
        early = f" ({source} ends early: {tmap.ends_early})" if tmap.ends_early else ""
        raise InputNotFoundError(f"no member {member} in {source}{early}") from None
    data = _read_at(source, offset, size)
    if len(data) != size:
        raise OSError(f"member {member} is cut off in {source}")
    return data


def read_frame(source, member=""):
    """One frame as the tiny-image decoder reads it: encoded bytes (a file, a tar member,
    a compressed image message), or a decoded PIL image (a raw image message of a bag).
    Raises ``OSError`` when it cannot be read, ``ValueError`` when it cannot be decoded."""
    source = os.fspath(source)
    if not (member and is_bag_source(source)):
        return read_frame_bytes(source, member)
    from tinyplaces.datasets.rosbag import read_bag_frames

    ((_, data, error),) = read_bag_frames(source, [member])
    if error is not None:
        kind = OSError if error.startswith("cannot read") else InputError
        raise kind(f"{source}::{member}: {error}")
    return data


def read_frames(items):
    """Read many frames: ``(position, data, error)`` for each ``(source, member)`` of
    ``items``, where ``data`` is as for :func:`read_frame` (None on failure) and
    ``error`` None or a reason (``cannot read: ...``). Consecutive frames of one bag are
    read together, in one pass over the bag (their positions then come out of order);
    files and tar members one by one, in order."""
    items = list(items)
    i = 0
    while i < len(items):
        source, member = os.fspath(items[i][0]), items[i][1]
        if member and is_bag_source(source):
            j = i
            while j < len(items) and os.fspath(items[j][0]) == source and items[j][1]:
                j += 1
            from tinyplaces.datasets.rosbag import read_bag_frames

            for k, data, error in read_bag_frames(source, [m for _, m in items[i:j]]):
                yield i + k, data, error
            i = j
            continue
        try:
            yield i, read_frame_bytes(source, member), None
        except (OSError, ValueError) as exc:
            yield i, None, f"cannot read: {type(exc).__name__}: {exc}"
        i += 1
