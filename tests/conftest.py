"""Shared by every test: Ctrl-C as an interactive process takes it, and no more BLAS
threads than the cores give each pytest-xdist worker.

A test suite started in the background by a shell without job control (``cmd &`` in a
script, ``nohup``) inherits SIGINT ignored, and so would every child and subprocess the
tests start: the tests of interrupted writes then wait for a child that never stops
(seen here). Python takes SIGINT as ``KeyboardInterrupt`` unless it starts ignored, so
the suite restores that; its subprocesses then start with the default disposition.
"""

import os
import signal

import numpy  # noqa: F401  (its OpenBLAS reads its thread setting as it loads)
import pytest
import scipy.linalg  # noqa: F401  (SciPy's own OpenBLAS, likewise)

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def _threads_per_worker():
    """Threads for each pytest-xdist worker: the cores shared among the workers
    (scikit-learn's conftest does the same); None outside xdist."""
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)
    return max(cores // workers, 1) if workers > 1 else None


# Two workers on two cores, each with two BLAS (and torch) threads: the small products of
# the tests waited on threads the other worker held (one test took 84 s in the suite
# against 8 s alone, 9 s alone with one thread beside a busy core; the suite 10 min 38 s
# against 4 min 16 s with a thread a worker). The share holds for the whole worker, its
# module fixtures included: a fit at another thread count rounds otherwise, and the tests
# of "same seed, same model" compare fits of fixtures and tests.
THREADS_PER_WORKER = _threads_per_worker()
if THREADS_PER_WORKER is not None:
    # for the OpenMP runtimes loaded from here on (torch's) and the tests' subprocesses;
    # NumPy's and SciPy's OpenBLAS, loaded above, have read their own settings (this is
    # their fallback)
    os.environ.setdefault("OMP_NUM_THREADS", str(THREADS_PER_WORKER))
_LIMITS = []   # the worker's threadpoolctl limit (None: nothing was over), while it holds


def _limit():
    """Each BLAS library above the worker's share down to it (none raised: a user's
    OPENBLAS_NUM_THREADS=1 stays, but for a library that shares its threadpoolctl prefix
    with one above, as NumPy's and SciPy's OpenBLAS do), and no thread left holding
    threadpoolctl's control of
    OpenBLAS (from threadpoolctl 3.8 only that thread may change it; the setting is the
    process's and stays), so that ``few_frames`` in any thread still sets it."""
    from threadpoolctl import OpenBLASController, threadpool_info, threadpool_limits

    over = {lib["prefix"]: THREADS_PER_WORKER for lib in threadpool_info()
            if lib["user_api"] == "blas" and (lib["num_threads"] or 0) > THREADS_PER_WORKER}
    _LIMITS.append(threadpool_limits(limits=over) if over else None)
    OpenBLASController.clear_controlling_thread(force=True)


def _unlimit():
    """The process's own BLAS settings back, and again no thread holding threadpoolctl's
    control of OpenBLAS."""
    from threadpoolctl import OpenBLASController

    limits = _LIMITS.pop()
    if limits is not None:
        OpenBLASController.clear_controlling_thread(force=True)
        limits.restore_original_limits()
        OpenBLASController.clear_controlling_thread(force=True)


@pytest.fixture(scope="session", autouse=True)
def _threads_of_the_worker():
    if THREADS_PER_WORKER is None:
        yield
        return
    _limit()
    yield
    if _LIMITS:
        _unlimit()


@pytest.fixture(autouse=True)
def _blas_threads(request):
    """Tests marked ``blas_threads`` (of the library's own thread setting,
    tests/test_threads.py) run with the process's setting, the worker's share after."""
    if not _LIMITS or not request.node.get_closest_marker("blas_threads"):
        yield
        return
    _unlimit()
    try:
        yield
    finally:
        _limit()
