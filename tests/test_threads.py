"""few_frames: one BLAS thread for the products of a few frames, restored after."""

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from tinyplaces import PlaceRecognizer
from tinyplaces._threads import FEW_FRAMES, few_frames


def blas_threads():
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


@pytest.fixture
def two_threads():
    if not blas_threads():
        pytest.skip("no BLAS library that threadpoolctl can see")
    with threadpool_limits(2, user_api="blas"):
        yield


def test_few_frames_run_on_one_thread_and_the_setting_comes_back(two_threads):
    before = blas_threads()
    assert max(before) == 2
    with few_frames(1):
        assert blas_threads() == [1] * len(before)
    assert blas_threads() == before
    with few_frames(FEW_FRAMES + 1):                    # a batch keeps its threads
        assert blas_threads() == before
    with pytest.raises(RuntimeError), few_frames(FEW_FRAMES):
        raise RuntimeError("restored on errors too")
    assert blas_threads() == before


def test_nested_uses_restore_only_when_the_outermost_leaves(two_threads):
    before = blas_threads()
    with few_frames(1):
        with few_frames(2):
            pass
        assert blas_threads() == [1] * len(before)   # the inner exit kept one thread
        with few_frames(FEW_FRAMES + 1):             # nor does a batch inside give it back
            assert blas_threads() == [1] * len(before)
    assert blas_threads() == before


def test_one_frame_prediction_runs_its_products_on_one_thread(two_threads):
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
    assert {t for n, t in seen if n > FEW_FRAMES} == {2}
    assert max(blas_threads()) == 2
