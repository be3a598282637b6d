"""The one-frame path (tinyplaces.recognition._frame): the general path's probabilities,
statistics and novelty scores to the bit, for every kind of DBN recognizer and frame,
and made again when a part changes."""

import copy

import numpy as np
import pytest
from scipy.special import expit

import tinyplaces.recognition.recognizer as recognizer_module
from tinyplaces import PlaceRecognizer
from tinyplaces.recognition._frame import _statistics, frame_plan
from tinyplaces.recognition.novelty import layer_codes, rotated_frames

SMALL = {"hidden_layer_sizes": (24, 12), "n_iter": 3, "random_state": 0,
         "whitening_params": {"epsilon": 0.1}, "augment": "none"}


def room_frames(n_per=40, seed=0, rooms=("CR", "KT", "PA")):
    """Frames of 'rooms' (a bright band each) and their labels."""
    rng = np.random.default_rng(seed)
    X, y = [], []
    for k, room in enumerate(rooms):
        base = np.full((24, 32), 0.3)
        base[:, 10 * k:10 * k + 10] = 0.8
        X.append(np.clip(base + 0.15 * rng.standard_normal((n_per, 24, 32)), 0, 1))
        y += [room] * n_per
    return np.concatenate(X).astype(np.float32), np.array(y)


def probe_frames(X):
    """Normal frames and the camera's faults: black, white, gray, noise, upside down,
    half covered, over-exposed."""
    rng = np.random.default_rng(1)
    half = X[1].copy()
    half[:, :16] = 0
    # a bright wall with a level of sensor noise: its variance is the difference of two
    # close sums, where sums added in another order differ (1e-10, found in review)
    wall = (230 + rng.integers(-1, 2, (24, 32))) / 255
    faults = [np.zeros((24, 32)), np.ones((24, 32)), np.full((24, 32), 0.45),
              rng.random((24, 32)), X[2][::-1, ::-1], half, np.clip(3 * X[3], 0, 1), wall]
    return np.concatenate([X[::17], np.stack(faults)]).astype(np.float32)


def general(rec, frame, novelty):
    """What ``_proba_and_novelty`` gives one frame without the plan."""
    saved = recognizer_module.frame_plan
    recognizer_module.frame_plan = lambda rec: None
    try:
        return rec._proba_and_scores(frame) if novelty else rec._proba_and_novelty(
            frame, False)
    finally:
        recognizer_module.frame_plan = saved


def assert_same_as_general(rec, frames):
    """Each frame's probabilities, statistics and score by the plan equal the general
    path's to the bit; the batch's to float32 rounding (other BLAS kernels)."""
    assert frame_plan(rec) is not None
    P_all, s_all = rec._proba_and_scores(frames)
    for k, frame in enumerate(frames):
        one = frame[None].reshape(1, 768)
        P, s = rec._proba_and_scores(one)
        P0, s0 = general(rec, one, True)
        np.testing.assert_array_equal(P, P0)
        np.testing.assert_array_equal(s, s0)
        np.testing.assert_array_equal(rec._proba_and_novelty(one, False)[0],
                                      general(rec, one, False)[0])
        np.testing.assert_array_equal(rec.predict_proba(one), general(rec, one, False)[0])
        np.testing.assert_allclose(P[0], P_all[k], rtol=0, atol=5e-5)
        np.testing.assert_allclose(s[0], s_all[k], rtol=1e-4, atol=1e-6)
        # every statistic, not only the one that decides the score
        np.testing.assert_array_equal(plan_statistics(rec, one), general_statistics(rec, one))


def general_statistics(rec, one):
    W2 = np.concatenate([rec._novelty_whiten(one), rec._novelty_whiten(rotated_frames(one))])
    return rec._novelty_statistics(one, W2)[0]


def plan_statistics(rec, one):
    """The plan's row of statistics of the frame ``one`` (1, 768), from the first layer's
    free energies and codes as the plan computes them."""
    W2 = np.concatenate([rec._novelty_whiten(one), rec._novelty_whiten(rotated_frames(one))])
    dbn = rec._novelty_dbn()
    first = dbn.layers_[0]
    X = first._hidden_input(W2)
    F = first._free_energy(W2, hidden_input=X)
    H = expit(X)
    top = layer_codes(dbn, H[:1])[-1][0]
    return _statistics(one[0], F, H, top, getattr(rec, "novelty_orientation_", None),
                       getattr(rec, "novelty_neighbours_", None))


@pytest.fixture(scope="module")
def frames():
    return room_frames()


def fine_tuned(**params):
    """A recognizer whose fine-tuning moves its DBN away from the generative one (noisy
    frames in shuffled order, three runs), and its frames."""
    X, y = room_frames(n_per=60)
    rng = np.random.default_rng(0)
    order = rng.permutation(len(y))
    X = np.clip(X[order] + 0.25 * rng.standard_normal(X.shape), 0, 1).astype(np.float32)
    rec = PlaceRecognizer(**SMALL, fine_tune=True, **params,
                          fine_tune_params={"max_epochs": 4, "learning_rate": 1e-3})
    rec.fit(X, y[order], lengths=[60] * 3)
    tuned, generative = rec.pipeline_.named_steps["dbn"], rec.novelty_dbn_
    assert all(np.abs(a.components_ - b.components_).max() > 1e-4
               for a, b in zip(tuned.layers_, generative.layers_, strict=True))
    return rec, X


@pytest.mark.parametrize("params", [{}, {"dbn_params": {"output": "all"}}],
                         ids=["top", "all-layers"])
def test_a_fine_tuned_recognizer_is_the_general_path_to_the_bit(params):
    rec, X = fine_tuned(**params)
    assert not rec._novelty_shares_dbn()
    assert_same_as_general(rec, probe_frames(X))


@pytest.mark.parametrize("params", [
    {"fine_tune": False},                                  # the novelty model's DBN shared
    {"fine_tune": False, "calibration": "temperature"},
    {"fine_tune": False, "dbn_params": {"output": "all"}},
    {"fine_tune": False, "novelty_ranking": "max"},
    {"fine_tune": False, "dbn_params": {"layer_params": [{"learn_sigma": True}, {}]}},
    {"fine_tune": False, "novelty_ranking": "all"},
], ids=["shared", "temperature", "all-layers", "max-rank", "sigma", "all-rank"])
def test_one_frame_is_the_general_path_to_the_bit(frames, params):
    X, y = frames
    rec = PlaceRecognizer(**SMALL, **params).fit(X, y)
    assert_same_as_general(rec, probe_frames(X))


def test_two_rooms_and_the_parts_of_older_models(frames):
    X, y = frames
    two = y != "PA"
    rec = PlaceRecognizer(**SMALL, fine_tune=False).fit(X[two], y[two])
    assert_same_as_general(rec, probe_frames(X))
    rec = PlaceRecognizer(**SMALL, fine_tune=False).fit(X, y)
    # models saved before the orientation network (a linear read-out of the first
    # layer's codes), before the code bank, and with a detector of 9 statistics
    old = copy.deepcopy(rec)
    old.novelty_orientation_ = np.linspace(-1, 1, 24)
    del old.novelty_neighbours_
    det = old.novelty_
    det.center_, det.scale_high_, det.scale_low_ = (
        det.center_[:9], det.scale_high_[:9], det.scale_low_[:9])
    det.below_cut_ = "max"
    assert_same_as_general(old, probe_frames(X))
    del det.below_cut_                          # a detector saved before it: the max
    assert_same_as_general(old, probe_frames(X))
    none = copy.deepcopy(rec)
    del none.novelty_orientation_
    assert_same_as_general(none, probe_frames(X))
    none.novelty_threshold_ = np.inf            # nothing to squash under: the max
    assert_same_as_general(none, probe_frames(X))


def test_the_plan_is_made_again_when_a_part_is_replaced(frames):
    X, y = frames
    rec = PlaceRecognizer(**SMALL, fine_tune=False).fit(X, y)
    one = X[:1].reshape(1, 768)
    plan = frame_plan(rec)
    assert frame_plan(rec) is plan                        # kept between frames
    before = rec._proba_and_scores(one)
    layer = rec.pipeline_.named_steps["dbn"].layers_[0]
    layer.intercept_hidden_ = layer.intercept_hidden_ + 1.0   # replaced, not edited
    assert frame_plan(rec) is not plan
    after = rec._proba_and_scores(one)
    assert not np.allclose(after[0], before[0], rtol=1e-6)
    np.testing.assert_array_equal(after[0], general(rec, one, True)[0])
    rec.fit(X[::-1], y[::-1])                             # a refit: new layers
    np.testing.assert_array_equal(rec._proba_and_scores(one)[0], general(rec, one, True)[0])
    # a Gaussian layer's sigma, replaced and then edited in place (its 1 / sigma kept)
    layer = rec.pipeline_.named_steps["dbn"].layers_[0]
    layer.sigma_ = np.full_like(layer.sigma_, 1.5)
    np.testing.assert_array_equal(rec._proba_and_scores(one)[1], general(rec, one, True)[1])
    layer.sigma_[:] = 0.7
    np.testing.assert_array_equal(rec._proba_and_scores(one)[1], general(rec, one, True)[1])
    # what is read on every frame: the cut and the temperature
    rec.novelty_threshold_ = -1.0
    assert rec.proba_and_novelty(one)[1].tolist() == [True]
    rec.temperature_ = 3.0
    np.testing.assert_array_equal(rec._proba_and_scores(one)[0], general(rec, one, True)[0])


def test_a_replaced_generative_dbn_is_read():
    rec, X = fine_tuned()
    one = probe_frames(X)[-5:-4].reshape(1, 768)            # noise: above the cut
    before = rec._proba_and_scores(one)[1]
    rec.novelty_dbn_ = copy.deepcopy(rec.novelty_dbn_)
    rec.novelty_dbn_.layers_[0].intercept_hidden_ += 2.0    # the copy's own array
    after = rec._proba_and_scores(one)[1]
    np.testing.assert_array_equal(after, general(rec, one, True)[1])
    assert after != before


def test_novelty_parts_of_other_classes_and_unfitted_parts(frames):
    """A subclass's own methods are called (the general path); an unfitted part is the
    general path's NotFittedError."""
    from sklearn.exceptions import NotFittedError

    from tinyplaces.recognition.novelty import NoveltyDetector

    X, y = frames
    rec = PlaceRecognizer(**SMALL, fine_tune=False).fit(X, y)

    class Doubled(NoveltyDetector):
        def score_samples(self, S):
            return 2 * super().score_samples(S)

    one = probe_frames(X)[-5:-4].reshape(1, 768)            # noise: above the cut
    want = 2 * rec._proba_and_scores(one)[1]
    doubled = Doubled()
    doubled.__dict__.update(rec.novelty_.__dict__)
    rec.novelty_ = doubled
    assert frame_plan(rec) is None
    np.testing.assert_array_equal(rec._proba_and_scores(one)[1], want)
    rec.novelty_ = NoveltyDetector()
    for path in (rec._proba_and_scores, lambda x: general(rec, x, True)):
        with pytest.raises(NotFittedError):
            path(one)


def test_no_plan_where_the_general_path_serves(frames):
    X, y = frames
    pixels = PlaceRecognizer(**SMALL, features="pixels").fit(X, y)
    svm = PlaceRecognizer(**SMALL, head="svm", fine_tune=False).fit(X, y)
    assert frame_plan(pixels) is None and frame_plan(svm) is None
    rec = PlaceRecognizer(**SMALL, fine_tune=False).fit(X, y)
    layer = rec.pipeline_.named_steps["dbn"].layers_[1]
    layer.components_ = layer.components_.astype(np.float64)
    assert frame_plan(rec) is None
    P, novel = rec.proba_and_novelty(X[:1])               # the general path, in float64
    assert P.shape == (1, 3) and novel.shape == (1,)
