"""One BLAS thread for the products of a few frames.

A robot classifies one frame at a time: the whitening (1 x 768 by 768 x 768), the
DBN's layers and the novelty model's products are matrix-vector products, which
OpenBLAS splits over every core above a size these pass. Split, each product waits for
a second thread; where the other core is busy (another ROS node, a second process) that
wait is a time slice of the scheduler, not microseconds: measured on this 2-core
machine with a second process running, ``predict([jpeg], novelty=True)`` took a median
6.8-14.4 ms with OpenBLAS's two threads against 1.6-2.3 ms with one (DEVELOPERS.md).
For ``n <= FEW_FRAMES`` frames, :func:`few_frames` runs the products on one BLAS
thread and restores the library's setting afterwards; larger batches keep every thread.

OpenBLAS's threads are one pool for the whole process, so the setting is the process's:
one caller at a time owns it. The first to enter (in any thread) sets one thread and
restores the setting when it leaves, through threadpoolctl's context manager (which,
from threadpoolctl 3.8, also gives back its "controlling thread" to the others). Whoever
enters while it is inside (a nested call, another thread) changes nothing: it runs with
one thread while the owner is inside and with the restored setting after, so no
interleaving of callers leaves the library at one thread. (Where another thread of the
program holds threadpoolctl's control of OpenBLAS, e.g. inside its own
``threadpool_limits``, threadpoolctl 3.8 ignores the change: nothing changes, as for a
batch.) A process forked while a
caller is inside restores the setting in the child, where that caller does not exist
(unless it forked itself: then it goes on in the child and restores as it leaves).
With an OpenBLAS built on OpenMP, whose setting is per thread, only the owner's thread
runs on one thread.
The BLAS libraries are those loaded at the first call (NumPy's, which these products
use, is loaded by then; one loaded later, e.g. by torch, is not limited).

>>> with few_frames(1):
...     pass
"""

import contextlib
import os
import threading

__all__ = ["FEW_FRAMES", "few_frames"]

# Frames up to which the products of one call run on one BLAS thread. At one frame one
# thread costs 0-10 us a product on a quiet machine (30 against 40 us for the
# whitening); chosen small so that batches keep the threads they gain from.
FEW_FRAMES = 8

_lock = threading.Lock()
# the controller (found once: scanning the libraries costs about 0.3 ms, setting their
# threads about 8 us), the owner's thread id and the threads it found, or None
_state = {"controller": None, "owner": None, "before": None}


def _controller():
    if _state["controller"] is None:
        from threadpoolctl import ThreadpoolController

        _state["controller"] = ThreadpoolController().select(user_api="blas")
    return _state["controller"]


@contextlib.contextmanager
def few_frames(n):
    """Within it, one BLAS thread if ``n <= FEW_FRAMES`` (and no other caller owns the
    setting: see the module docstring); otherwise nothing changes. Leave it in the
    thread that entered it (a ``with`` block does)."""
    if n > FEW_FRAMES:
        yield
        return
    me = threading.get_ident()
    with _lock:
        own = _state["owner"] is None
        if own:
            controller = _controller()
            before = [lib.num_threads for lib in controller.lib_controllers]
            _state["owner"], _state["before"] = me, before
    try:
        if not own:
            yield
            return
        with controller.limit(limits=1):
            yield
    finally:
        if own:
            with _lock:
                if _state["owner"] == me:   # not freed meanwhile (a fork, in a child)
                    _state["owner"] = _state["before"] = None


def _after_fork_in_child():
    """In a child forked while a caller was inside. Forked by that caller itself, which
    goes on in the child and restores on leaving, nothing changes; by another thread,
    the caller is not in the child: the child restores the threads it found, frees the
    ownership, and gives back threadpoolctl's control of OpenBLAS (3.8), which the
    restore takes."""
    global _lock
    _lock = threading.Lock()   # a lock held by a thread of the parent stays held here
    owner, before = _state["owner"], _state["before"]
    if owner is None or owner == threading.get_ident():
        return
    _state["owner"] = _state["before"] = None
    libs = _state["controller"].lib_controllers
    if [lib.num_threads for lib in libs] == before:   # the owner's limit changed nothing
        return
    for lib, k in zip(libs, before, strict=False):
        lib.set_num_threads(k)
    try:
        from threadpoolctl import OpenBLASController
    except ImportError:
        return
    release = getattr(OpenBLASController, "clear_controlling_thread", None)
    if release is not None:
        release()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)
