"""One BLAS thread for the products of a few frames.

A robot classifies one frame at a time: the whitening (1 x 768 by 768 x 768), the
DBN's layers and the novelty model's products are matrix-vector products, which
OpenBLAS splits over every core above a size these pass. Split, each product waits for
a second thread; where the other core is busy (another ROS node, a second process) that
wait is a time slice of the scheduler, not microseconds: measured on this 2-core
machine with a second process running, ``predict([jpeg], novelty=True)`` took a median
6.8-14.4 ms with OpenBLAS's two threads against 1.9-2.3 ms with one (DEVELOPERS.md).
For ``n <= FEW_FRAMES`` frames, :func:`few_frames` runs the products on one BLAS
thread and restores the library's setting afterwards; larger batches keep every thread.

Nested uses in one thread set the threads once, on entering the outermost, and restore
them on leaving it. OpenBLAS's threads are one pool for the whole process; threadpoolctl
lets one Python thread at a time change them, so a second thread calling this while the
first is inside runs with the first one's setting (one thread), and each setting is
restored by the thread that made it.

>>> with few_frames(1):
...     pass
"""

import contextlib
import threading

__all__ = ["FEW_FRAMES", "few_frames"]

# Frames up to which the products of one call run on one BLAS thread. At one frame one
# thread costs 0-10 us a product on a quiet machine (30 against 40 us for the
# whitening); chosen small so that batches keep the threads they gain from.
FEW_FRAMES = 8

_local = threading.local()      # depth: this thread's nesting of few_frames
_shared = {"controller": None}


def _controller():
    """The BLAS libraries loaded now (threadpoolctl), found once: scanning them costs
    about 0.3 ms, setting their threads about 8 us. NumPy's, the one these products
    use, is loaded whenever a frame is an array."""
    if _shared["controller"] is None:
        from threadpoolctl import ThreadpoolController

        _shared["controller"] = ThreadpoolController().select(user_api="blas")
    return _shared["controller"]


@contextlib.contextmanager
def few_frames(n):
    """Within it, one BLAS thread if ``n <= FEW_FRAMES``; otherwise nothing changes."""
    depth = getattr(_local, "depth", 0)
    if n > FEW_FRAMES or depth:
        yield
        return
    limiter = _controller().limit(limits=1)
    _local.depth = 1
    try:
        yield
    finally:
        _local.depth = 0
        limiter.restore_original_limits()
