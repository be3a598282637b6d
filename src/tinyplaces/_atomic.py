"""Writing files and folders so that readers see the old version or the new one, never
half of one, and nothing is left behind whatever stops the write.

- The new version is written beside the target under a temporary name
  (:func:`temporary_sibling`: ``.<name>.tmp-<host>-<pid>-<random>``) and renamed onto
  it; a folder is swapped in by :func:`replace_folder`, which tolerates another process
  swapping in its own version at the same moment (the last rename wins; both are
  complete). Where the system can exchange two names atomically (Linux's
  ``renameat2(RENAME_EXCHANGE)``, macOS's ``renamex_np(RENAME_SWAP)``) the target
  exists at every moment; elsewhere the old folder is renamed aside first, and one that
  a killed writer left aside is put back by the next write or read
  (:func:`restore_aside`).
- While that happens Ctrl-C is held back (:func:`interrupts_held`): it is acted on at
  the next check point, after the temporary files are removed, so an interrupt cannot
  land inside a library's write call or inside the cleaning up.
- What a killed process (SIGKILL, power loss) could not remove is removed by the next
  write to the same target (:func:`remove_leftovers`): temporary siblings named by a
  process of this host that no longer runs.
"""

import contextlib
import ctypes
import errno
import os
import secrets
import shutil
import signal
import socket
import sys
import threading
from pathlib import Path

__all__ = ["check_output", "interrupts_held", "remove_leftovers", "replace_folder",
           "restore_aside", "temporary_sibling", "write_bytes"]


def check_output(path, option, *, folder, needs="it needs"):
    """Fail at once, in one line, where an output cannot be written (not after the work
    that makes it): a folder output (made if missing) that is a file ("<option> <path> is
    a file; <needs> a folder.") or lies under one; a file output that is a folder or
    whose folder does not exist."""
    from tinyplaces.exceptions import InputError, InputNotFoundError

    p = Path(path).expanduser()
    if folder and p.exists() and not p.is_dir():
        raise InputError(f"{option} {path} is a file; {needs} a folder.")
    if not folder and p.is_dir():
        raise InputError(f"{option} {path} is a folder; give a file name.")
    if not folder and not p.parent.is_dir():
        raise InputNotFoundError(f"{option} {path}: the folder {p.parent} does not exist.")
    above = p.parent
    while not above.exists() and above != above.parent:
        above = above.parent
    if not above.is_dir():
        raise InputError(f"{option} {path}: {above} is a file, not a folder.")

_KINDS = ("tmp", "old")
_HOST = socket.gethostname().replace("/", "_") or "host"


def temporary_sibling(path, kind="tmp"):
    """A fresh name beside ``path`` for its new (``"tmp"``) or outgoing (``"old"``)
    version: hidden, unique to this process and call, recognisable by
    :func:`remove_leftovers`."""
    path = Path(path)
    return path.with_name(f".{path.name}.{kind}-{_HOST}-{os.getpid()}-"
                          f"{secrets.token_hex(4)}")


def _alive(pid):
    if os.name == "nt":  # os.kill(pid, 0) would end the process there: assume it runs
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _dead_siblings(path, kinds=_KINDS):
    """The temporary siblings of ``path`` (of the given kinds) that processes of this
    host, now gone, left behind."""
    try:
        entries = list(os.scandir(path.parent))
    except OSError:
        return []
    found = []
    for entry in entries:
        for kind in kinds:
            prefix = f".{path.name}.{kind}-{_HOST}-"
            if not entry.name.startswith(prefix):
                continue
            pid = entry.name[len(prefix):].split("-", 1)[0]
            if pid.isdigit() and not _alive(int(pid)):
                found.append(Path(entry.path))
    return found


def _pid_of(sibling, path, kind):
    return sibling.name[len(f".{path.name}.{kind}-{_HOST}-"):].split("-", 1)[0]


def restore_aside(path):
    """Where ``path`` is missing because a writer, now gone, had renamed the old version
    aside and was killed before renaming the new one in, rename the old version back.
    Returns True if it did. (Only where :func:`replace_folder` cannot exchange names.)

    Such a writer leaves both its new version (``tmp``) and the old one (``old``); one
    killed after its swap leaves only the old one, which is then not put back (the
    target was removed since, by someone else)."""
    path = Path(path)
    if os.path.lexists(path):
        return False
    interrupted = {_pid_of(t, path, "tmp") for t in _dead_siblings(path, ("tmp",))}
    def age(p):
        try:
            return -p.stat().st_mtime_ns   # the newest first (where one pid left several)
        except OSError:
            return 0

    for old in sorted(_dead_siblings(path, ("old",)), key=age):
        if _pid_of(old, path, "old") not in interrupted:
            continue
        try:
            os.rename(old, path)
            return True
        except OSError:  # put back by another process meanwhile, or gone
            if os.path.lexists(path):
                return False
    return False


def remove_leftovers(path):
    """Remove the temporary siblings of ``path`` that processes of this host, now gone,
    left behind (first putting back, with :func:`restore_aside`, an old version that a
    killed writer left aside with ``path`` missing). Returns the paths removed."""
    path = Path(path)
    restore_aside(path)
    removed = []
    for left in _dead_siblings(path):
        _remove(left)
        removed.append(left)
    return removed


def _remove(path):
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


class _Held:
    """What :func:`interrupts_held` yields: ``check()`` raises the held interrupt."""

    def __init__(self):
        self.signals = []

    def check(self):
        """Raise ``KeyboardInterrupt`` now if Ctrl-C came since the block began."""
        if self.signals:
            self.signals.clear()
            raise KeyboardInterrupt


@contextlib.contextmanager
def interrupts_held():
    """Hold SIGINT back for the block: it is raised as ``KeyboardInterrupt`` at the
    block's ``check()`` calls, or delivered again when the block ends normally.
    Elsewhere than in the main thread (where Python cannot set signal handlers), or
    where SIGINT's handler is not Python's to change, the block runs as it is."""
    held = _Held()
    previous = signal.getsignal(signal.SIGINT)
    installed = False
    if previous is not None and threading.current_thread() is threading.main_thread():
        try:
            signal.signal(signal.SIGINT, lambda signum, frame: held.signals.append(signum))
            installed = True
        except ValueError:  # not the main interpreter
            pass
    try:
        yield held
    finally:
        if installed:
            signal.signal(signal.SIGINT, previous)
    if held.signals:  # came after the last check: deliver it to the usual handler now
        signal.raise_signal(signal.SIGINT)


def _exchanger():
    """The C function that exchanges two names atomically, as ``f(a, b) -> 0 or -1``
    (with ``errno``), or None where the system has none."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
    except OSError:  # pragma: no cover (no C library to load: Windows)
        return None
    if sys.platform.startswith("linux") and hasattr(libc, "renameat2"):
        at_fdcwd, rename_exchange = -100, 2
        fn = libc.renameat2
        fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                       ctypes.c_uint]
        return lambda a, b: fn(at_fdcwd, a, at_fdcwd, b, rename_exchange)
    if sys.platform == "darwin" and hasattr(libc, "renamex_np"):  # pragma: no cover
        rename_swap = 2
        fn = libc.renamex_np
        fn.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_uint]
        return lambda a, b: fn(a, b, rename_swap)
    return None  # pragma: no cover


_EXCHANGER = _exchanger()
# what a file system or kernel without the exchange answers
_NO_EXCHANGE = {errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV}


def _exchange(a, b):
    """Exchange the names ``a`` and ``b`` (both existing) atomically. Returns False where
    the system or the file system cannot; raises ``OSError`` for any other failure (a
    name missing: ``FileNotFoundError``)."""
    if _EXCHANGER is None:
        return False  # pragma: no cover
    if _EXCHANGER(os.fsencode(a), os.fsencode(b)) == 0:
        return True
    err = ctypes.get_errno()
    if err in _NO_EXCHANGE:
        return False
    raise OSError(err, os.strerror(err), str(a), None, str(b))


def replace_folder(new, target, aside, is_replaceable, refuse):
    """Rename the folder ``new`` onto ``target``, atomically for readers.

    An existing ``target`` needs ``is_replaceable(folder)`` to be true of it (a folder
    this code wrote); if it is not, it is put back and the exception ``refuse(target)``
    is raised. It is exchanged with ``new`` in one step where the system can (``new``
    then holds the old version, for the caller to remove); elsewhere it is first renamed
    aside (appended to the list ``aside``, for the caller to remove, also when this
    raises), which leaves ``target`` missing for a moment (and, if the process is killed
    then, until :func:`restore_aside`). Another process replacing ``target`` at the same
    time is no error: whichever rename comes last stays.
    """
    new, target = Path(new), Path(target)
    for _ in range(1000):
        try:
            os.rename(new, target)  # onto a missing or empty folder: atomic
            return
        except OSError as exc:
            if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                raise
        try:
            exchanged = _exchange(new, target)
        except FileNotFoundError:  # another writer moved it aside first: try again
            continue
        if exchanged:
            if not is_replaceable(new):  # appeared since the caller checked: put it back
                if not _exchange(new, target):  # pragma: no cover (it just could)
                    raise OSError(errno.EBUSY, "could not put the folder back", str(new))
                raise refuse(target)
            return
        old = temporary_sibling(target, "old")
        try:
            os.rename(target, old)
        except FileNotFoundError:  # another writer moved it aside first: try again
            continue
        if not is_replaceable(old):  # appeared since the caller checked: keep it
            try:
                os.rename(old, target)
            except OSError:  # taken meanwhile: keep it under a visible name
                kept = target.with_name(f"{target.name}.kept-{secrets.token_hex(4)}")
                os.rename(old, kept)
                target = kept
            raise refuse(target)
        aside.append(old)
    raise OSError(errno.EBUSY, "another process keeps replacing the folder", str(target))


def write_bytes(path, data):
    """Write ``data`` to the file ``path`` as described above: a reader sees the old file
    or the new one; the temporary file is removed whatever stops the write, and what a
    killed writer left by the next write. Returns ``path``."""
    path = Path(path)
    remove_leftovers(path)
    with interrupts_held():
        tmp = temporary_sibling(path)
        try:
            with open(tmp, "wb") as fh:
                fh.write(data)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
    return path
