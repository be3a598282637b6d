"""Writing files and folders so that readers see the old version or the new one, never
half of one, and nothing is left behind whatever stops the write.

- The new version is written beside the target under a temporary name
  (:func:`temporary_sibling`: ``.<name>.tmp-<host>-<pid>-<random>``) and renamed onto
  it; a folder is swapped in by :func:`replace_folder`, which tolerates another process
  swapping in its own version at the same moment (the last rename wins; both are
  complete).
- While that happens Ctrl-C is held back (:func:`interrupts_held`): it is acted on at
  the next check point, after the temporary files are removed, so an interrupt cannot
  land inside a library's write call or inside the cleaning up.
- What a killed process (SIGKILL, power loss) could not remove is removed by the next
  write to the same target (:func:`remove_leftovers`): temporary siblings named by a
  process of this host that no longer runs.
"""

import contextlib
import errno
import os
import secrets
import shutil
import signal
import socket
import threading
from pathlib import Path

__all__ = ["check_output", "interrupts_held", "remove_leftovers", "replace_folder",
           "temporary_sibling", "write_bytes"]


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


def remove_leftovers(path):
    """Remove the temporary siblings of ``path`` that processes of this host, now gone,
    left behind. Returns the paths removed."""
    path = Path(path)
    removed = []
    try:
        entries = list(os.scandir(path.parent))
    except OSError:
        return removed
    for entry in entries:
        for kind in _KINDS:
            prefix = f".{path.name}.{kind}-{_HOST}-"
            if not entry.name.startswith(prefix):
                continue
            pid = entry.name[len(prefix):].split("-", 1)[0]
            if pid.isdigit() and not _alive(int(pid)):
                _remove(Path(entry.path))
                removed.append(Path(entry.path))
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


def replace_folder(new, target, aside, is_replaceable, refuse):
    """Rename the folder ``new`` onto ``target``, atomically for readers.

    An existing ``target`` is first renamed aside (appended to the list ``aside``, for
    the caller to remove, also when this raises), which needs ``is_replaceable(folder)``
    to be true of it (a folder this code wrote); if it is not, it is put back and the
    exception ``refuse(target)`` is raised. Another process replacing ``target`` at the
    same time is no error: whichever rename comes last stays.
    """
    new, target = Path(new), Path(target)
    for _ in range(1000):
        try:
            os.rename(new, target)  # onto a missing or empty folder: atomic
            return
        except OSError as exc:
            if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                raise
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
