"""few_frames: one BLAS thread for the products of a few frames, restored after, whatever
the threads that call it."""

import contextlib
import os
import threading

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from tinyplaces import PlaceRecognizer
from tinyplaces._threads import FEW_FRAMES, few_frames

# the process's own BLAS setting, not the one tests/conftest.py gives xdist workers
pytestmark = pytest.mark.blas_threads


def blas_threads():
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


@pytest.fixture
def several_threads():
    """The BLAS libraries' setting before the test, which must use more than one thread
    (set here it would make this thread threadpoolctl's controlling one and hide what
    the tests look for)."""
    np.ones((4, 4)) @ np.ones((4, 4))            # NumPy's BLAS loaded
    before = blas_threads()
    if not before or max(before) < 2:
        pytest.skip("needs a BLAS library that runs on more than one thread")
    yield before
    assert blas_threads() == before              # every test leaves the setting as found


def one_frame():
    """The BLAS threads within few_frames(1)."""
    with few_frames(1):
        return blas_threads()


@contextlib.contextmanager
def another_thread(inside):
    """Another thread that has used few_frames(1) (``inside`` False) or is within it
    (True), and stays so until the block ends."""
    ready, done = threading.Event(), threading.Event()

    def run():
        with few_frames(1) if inside else contextlib.nullcontext():
            if not inside:
                one_frame()
            ready.set()
            done.wait(30)

    t = threading.Thread(target=run)
    t.start()
    try:
        ready.wait(30)
        yield
    finally:
        done.set()
        t.join(30)


def in_thread(fn):
    """Run ``fn`` in a new thread; its result."""
    out = {}
    t = threading.Thread(target=lambda: out.setdefault("r", fn()))
    t.start()
    t.join(30)
    return out["r"]


def test_few_frames_run_on_one_thread_and_the_setting_comes_back(several_threads):
    one = [1] * len(several_threads)
    with few_frames(1):
        assert blas_threads() == one
    assert blas_threads() == several_threads
    with few_frames(FEW_FRAMES + 1):                    # a batch keeps its threads
        assert blas_threads() == several_threads
    with pytest.raises(RuntimeError), few_frames(FEW_FRAMES):
        raise RuntimeError("restored on errors too")
    assert blas_threads() == several_threads


def test_nested_uses_restore_only_when_the_outermost_leaves(several_threads):
    one = [1] * len(several_threads)
    with few_frames(1):
        with few_frames(2):
            pass
        assert blas_threads() == one                    # the inner exit kept one thread
        with few_frames(FEW_FRAMES + 1):                # nor does a batch inside give it back
            assert blas_threads() == one
    assert blas_threads() == several_threads


def test_every_thread_gets_one_thread_in_turn(several_threads):
    one = [1] * len(several_threads)
    assert one_frame() == one                           # this thread first
    assert in_thread(one_frame) == one                  # then another (a ROS callback)
    assert one_frame() == one                           # and this one again
    assert blas_threads() == several_threads
    # a thread that used it and lives on leaves this one free to set its own limits
    with another_thread(inside=False):
        with threadpool_limits(1):
            assert blas_threads() == one
        assert one_frame() == one
    assert blas_threads() == several_threads


def test_overlapping_callers_never_leave_one_thread_behind(several_threads):
    a_in, b_in, a_out = threading.Event(), threading.Event(), threading.Event()
    seen = {}

    def a():
        with few_frames(1):
            seen["a inside"] = blas_threads()
            a_in.set()
            b_in.wait(30)
        a_out.set()

    def b():
        a_in.wait(30)
        with few_frames(1):
            seen["b while a inside"] = blas_threads()
            b_in.set()
            a_out.wait(30)
            seen["b after a left"] = blas_threads()

    threads = [threading.Thread(target=f) for f in (a, b)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    one = [1] * len(several_threads)
    assert seen == {"a inside": one, "b while a inside": one,
                    "b after a left": several_threads}
    assert blas_threads() == several_threads


def send_and_exit(write, report):
    """In a child: send the repr of ``report()`` down the pipe, then leave."""
    try:
        os.write(write, repr(report()).encode())
    finally:
        os._exit(0)


def received(read, write, pid):
    """In the parent: what the child ``pid`` sent."""
    os.close(write)
    with os.fdopen(read) as f:
        text = f.read()
    os.waitpid(pid, 0)
    return eval(text)                                   # noqa: S307 (our own child's repr)


def child_report():
    """In a child: its threads, those of few_frames there in a new thread (first: this
    one would free threadpoolctl's control as it leaves) and in this one, and its
    threads after."""
    return blas_threads(), in_thread(one_frame), one_frame(), blas_threads()


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_a_child_forked_while_another_thread_is_inside_has_its_threads_back(
        several_threads):
    with another_thread(inside=True):
        read, write = os.pipe()
        pid = os.fork()
        if pid == 0:
            send_and_exit(write, child_report)
        report = received(read, write, pid)
    one = [1] * len(several_threads)
    assert report == (several_threads, one, one, several_threads)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_a_caller_that_forks_goes_on_in_the_child_and_restores_there(several_threads):
    read, write = os.pipe()
    with few_frames(1):
        pid = os.fork()
        if pid == 0:                                    # the child, still inside
            inside = (blas_threads(), in_thread(blas_threads))
    if pid == 0:
        send_and_exit(write, lambda: (*inside, blas_threads()))
    one = [1] * len(several_threads)
    assert received(read, write, pid) == (one, one, several_threads)


def test_one_frame_prediction_runs_its_products_on_one_thread(several_threads):
    rng = np.random.default_rng(0)
    X = rng.random((24, 768), dtype=np.float32)
    y = np.repeat(["A", "B"], 12)
    rec = PlaceRecognizer(hidden_layer_sizes=(16, 8), n_iter=2, augment="none",
                          random_state=0).fit(X, y)
    seen = []
    whiten = rec._whiten

    def spy(T):
        seen.append((len(T), max(blas_threads())))
        return whiten(T)

    rec._whiten = spy
    rec.predict(X[:1], novelty=True)
    rec.predict_proba(X[:1])
    rec.predict(X[:FEW_FRAMES + 1], novelty=True)
    assert [t for n, t in seen if n <= FEW_FRAMES] == [1, 1, 1]   # frame, rotated, proba
    assert {t for n, t in seen if n > FEW_FRAMES} == {max(several_threads)}
