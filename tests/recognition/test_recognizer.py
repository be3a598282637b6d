"""PlaceRecognizer: shapes, threshold decisions, heads, two-stage fit, persistence, errors."""

import numpy as np
import pytest
from PIL import Image
from sklearn.exceptions import NotFittedError

from tinyplaces import PlaceRecognizer, load, save
from tinyplaces.datasets import FrameIndex
from tinyplaces.preprocessing import TinyImages
from tinyplaces.recognition import decide

SMALL = {"hidden_layer_sizes": (24, 12), "n_iter": 3, "random_state": 0,
         "whitening_params": {"epsilon": 0.1}}  # n < 768: full whitening would overfit


def rooms_data(n_per=40, seed=0):
    """Three 'rooms' = three bright-region layouts, plus noise: tiny images (n, 24, 32)."""
    rng = np.random.default_rng(seed)
    X, y = [], []
    for k, room in enumerate(["CR", "KT", "PA"]):
        base = np.full((24, 32), 0.3)
        base[:, 10 * k:10 * k + 10] = 0.8
        X.append(np.clip(base + 0.15 * rng.standard_normal((n_per, 24, 32)), 0, 1))
        y += [room] * n_per
    return np.concatenate(X).astype(np.float32), np.array(y)


@pytest.fixture(scope="module")
def fitted():
    X, y = rooms_data()
    return PlaceRecognizer(**SMALL).fit(X, y, lengths=[60, 60]), X, y


def test_probabilities_and_classes(fitted):
    rec, X, y = fitted
    P = rec.predict_proba(X)
    assert P.shape == (len(X), 3)
    np.testing.assert_allclose(P.sum(axis=1), 1, rtol=1e-6)
    assert rec.classes_.tolist() == ["CR", "KT", "PA"]
    # the recommended DBN's features: both layers' codes side by side
    assert rec.transform(X).shape == (len(X), sum(SMALL["hidden_layer_sizes"]))
    assert rec.score(X, y) > 0.4  # above chance (1/3); 3 epochs learn little


def test_fast_whitening_equals_the_pipeline(fitted):
    rec, X, _ = fitted
    np.testing.assert_allclose(rec.transform(X), rec.pipeline_[:-1].transform(X),
                               rtol=1e-4, atol=1e-4)


def test_folded_head_equals_the_pipeline(fitted):
    rec, X, y = fitted
    np.testing.assert_allclose(rec.predict_proba(X), rec.pipeline_.predict_proba(X),
                               rtol=1e-4, atol=1e-5)  # float32 features
    two = PlaceRecognizer(**SMALL).fit(X[y != "PA"], y[y != "PA"])  # binary head
    np.testing.assert_allclose(two.predict_proba(X), two.pipeline_.predict_proba(X),
                               rtol=1e-4, atol=1e-5)  # float32 features


def test_threshold_answers_unknown_label(fitted):
    rec, X, _ = fitted
    P = rec.predict_proba(X)
    for thr in (0.55, 0.9, 0.999):
        out = rec.predict(X, threshold=thr)
        np.testing.assert_array_equal(out, decide(P, rec.classes_, thr))
        assert ((out == "unknown") == (P.max(1) < thr)).all()
    np.testing.assert_array_equal(rec.predict(X), decide(P, rec.classes_, 0.55))
    assert "unknown" not in rec.predict(X, threshold=None)


def test_temporal_prediction_uses_hmm(fitted):
    rec, X, _ = fitted
    H = rec.predict_sequence_proba(X, lengths=[60, 60])
    np.testing.assert_allclose(H, rec.hmm_.predict_proba(rec.predict_proba(X), [60, 60]))
    out = rec.predict(X, threshold=None, temporal=True, lengths=[60, 60])
    np.testing.assert_array_equal(out, rec.classes_[H.argmax(1)])


def test_fit_head_keeps_the_alphabet(fitted):
    rec, X, y = fitted
    before = rec.transform(X)
    rec2 = PlaceRecognizer(**SMALL).fit_features(X)
    F = rec2.transform(X)
    rec2.fit_head(X[::2], y[::2])
    np.testing.assert_array_equal(rec2.transform(X), F)
    np.testing.assert_allclose(before, F)  # same seed, same data: same alphabet


def test_heads_default_penalties():
    from tinyplaces.recognition.recognizer import DEFAULT_C, make_head

    assert make_head("softmax").C == DEFAULT_C["softmax"] == 0.01
    assert make_head("svm").C == DEFAULT_C["svm"] == 0.001
    assert make_head("svm", C=0.5).C == 0.5
    X, y = rooms_data(20)
    assert PlaceRecognizer(head="svm", **SMALL).fit(X, y).pipeline_[-1].C == 0.001
    with pytest.raises(ValueError, match="head must be"):
        make_head("tree")


def test_svm_intercept_is_practically_unpenalised():
    """Exact oracle: with features that carry nothing (all zero) the weights are 0 and
    the squared-hinge optimum of the intercept alone is b* = (n_pos - n_neg) / n
    (minimise n_neg (1 + b)^2 + n_pos (1 - b)^2). A penalised intercept (liblinear's
    default scale 1) is shrunk towards 0: -0.48 instead of -0.6 here, which with strong
    penalties and unbalanced rooms cost the SVM head 15-18 points of accuracy."""
    from tinyplaces.recognition.recognizer import make_head

    y = np.array(["CR"] * 1600 + ["KT"] * 400)  # CR is the negative class (classes_[0])
    svm = make_head("svm").fit(np.zeros((len(y), 5)), y)
    b_star = (400 - 1600) / 2000
    assert abs(svm.intercept_[0] - b_star) < 1e-3 * abs(b_star)
    np.testing.assert_allclose(svm.coef_, 0.0, atol=1e-12)


def test_svm_head_and_pixels_features():
    X, y = rooms_data(20)
    svm = PlaceRecognizer(head="svm", **SMALL).fit(X, y)
    assert set(svm.predict(X)) <= {"CR", "KT", "PA"}
    with pytest.raises(AttributeError, match="margins"):
        svm.predict_proba(X)
    with pytest.raises(ValueError, match="only to head='softmax'"):
        svm.predict(X, threshold=0.7)
    pix = PlaceRecognizer(features="pixels", **SMALL).fit(X, y)
    assert pix.transform(X).shape == (len(X), 768)
    assert pix.score(*rooms_data(20, seed=1)) > 0.9
    assert "dbn" not in pix.pipeline_.named_steps


def test_save_load_round_trip(fitted, tmp_path):
    rec, X, _ = fitted
    save(rec, tmp_path / "model.tp")
    back = load(tmp_path / "model.tp")
    np.testing.assert_allclose(back.predict_proba(X), rec.predict_proba(X), rtol=1e-12)
    np.testing.assert_array_equal(back.classes_, rec.classes_)
    np.testing.assert_array_equal(back.hmm_.transmat_, rec.hmm_.transmat_)
    assert back.get_params() == rec.get_params()


def test_image_paths_give_the_same_answers(fitted, tmp_path):
    rec, X, _ = fitted
    paths = []
    for i in (0, 50, 100):
        big = Image.fromarray((X[i] * 255).round().astype(np.uint8)).resize((640, 480))
        paths.append(str(tmp_path / f"f{i}.png"))
        big.save(paths[-1])
    tiny = TinyImages().transform(paths)
    np.testing.assert_allclose(rec.predict_proba(paths), rec.predict_proba(tiny))
    rows = FrameIndex({"source": paths})  # frame-index rows are images too
    np.testing.assert_allclose(rec.predict_proba(rows), rec.predict_proba(tiny))


def test_no_frames_give_no_answers_from_every_method(fitted):
    """predict([]) said "probabilities must be a non-empty 2-D array" and is_novel([])
    named the novelty statistics, where predict_proba([]) gave (0, k): every method now
    answers an empty array of its kind. decide() refuses NaN probabilities (their max is
    below no threshold: every such frame was 'unknown')."""
    from tinyplaces.recognition import decide

    rec, X, _ = fitted
    none = X[:0]
    k = len(rec.classes_)
    assert rec.predict_proba(none).shape == rec.predict_sequence_proba(none).shape == (0, k)
    for kw in ({}, {"novelty": True}, {"temporal": True, "novelty": True},
               {"threshold": None}):
        out = rec.predict(none, **kw)
        assert out.shape == (0,) and out.dtype == rec.predict(X[:3], **kw).dtype
    assert rec.is_novel(none).shape == rec.novelty_score(none).shape == (0,)
    assert rec.predict([]).shape == (0,)
    assert rec.transform(none).shape == (0, rec.transform(X[:1]).shape[1])
    assert rec.decision_function(none).shape == (0, k)
    svm = PlaceRecognizer(head="svm", **SMALL).fit(X, fitted[2])   # the SVM's paths too
    for kw in ({}, {"novelty": True}):
        assert svm.predict(none, **kw).shape == (0,)
    with pytest.raises(ValueError, match=r"must be finite; frame 1 holds \[nan, 0.5\]"):
        decide([[0.5, 0.5], [np.nan, 0.5]], ["CR", "KT"])


def test_errors_name_the_problem():
    X, y = rooms_data(5)
    with pytest.raises(NotFittedError):
        PlaceRecognizer().predict(X)
    with pytest.raises(ValueError, match="at least 2 classes \\(rooms\\)"):
        PlaceRecognizer(**SMALL).fit(X, ["CR"] * len(X))
    with pytest.raises(ValueError, match="one label per image"):
        PlaceRecognizer(**SMALL).fit(X, y[:-1])
    with pytest.raises(ValueError, match="head"):
        PlaceRecognizer(head="tree").fit(X, y)
    with pytest.raises(ValueError, match="calibration='temperature' scales the softmax"):
        PlaceRecognizer(head="svm", calibration="temperature", **SMALL).fit(X, y)


@pytest.mark.parametrize("bad,match", [
    ("unknown", "room 'unknown', which is what the recognizer answers"),
    ("novel", "room 'novel', which is what the recognizer answers"),
    ("CR ", "label 'CR ': a room label must not be empty, padded"),
    ("", "label '': a room label must not be empty"),
    ("CR\nPA", "control characters"),
    (None, "mixes labels of the types NoneType, str"),
    (3, "mixes labels of the types int, str"),
])
def test_labels_the_answers_would_confuse_are_refused(bad, match):
    """A room named 'unknown' (or 'novel') was learned: its frames and the rejected ones
    got one answer. 'CR ' and 'CR' were two rooms; None or a number among strings gave a
    bare TypeError."""
    X, y = rooms_data(5)
    y = np.asarray(y, dtype=object)
    y[0] = bad
    with pytest.raises(ValueError, match=match):
        PlaceRecognizer(**SMALL).fit(X, y)
    with pytest.raises(ValueError, match="no label"):
        PlaceRecognizer(**SMALL).fit(X[:0], y[:0])
    with pytest.raises(ValueError, match="room 'unknown'"):   # as bytes too
        PlaceRecognizer(**SMALL).fit(X, np.where(y == y[1], b"unknown", b"CR"))
    # the names are the recognizer's own: other answers free the name for a room
    y[0] = "unknown"
    with pytest.raises(ValueError, match="one label per image"):   # checked past the name
        PlaceRecognizer(unknown_label="uncertain", **SMALL).fit(X, y[:-1])


def test_labels_lengths_and_settings_are_checked_before_any_work(monkeypatch):
    from tinyplaces.preprocessing import TinyImages

    X, y = rooms_data(5)

    def work(*args, **kwargs):
        raise AssertionError("frames decoded before the check")

    monkeypatch.setattr(TinyImages, "fit_transform", work)
    monkeypatch.setattr(TinyImages, "transform", work)
    for labels, lengths, what in ((y[:-1], None, "got 14 labels for 15 images"),
                                  (y, [5, 5], "sum to 10, but there are 15"),
                                  (y, [7, 8.0], "integers")):
        with pytest.raises(ValueError, match=what):
            PlaceRecognizer(**SMALL).fit(X, labels, lengths=lengths)
    # the nested settings too (they reached the DBN's fit after the decoding, before)
    for kw, what in (({"hidden_layer_sizes": (0, 16)}, "hidden_layer_sizes"),
                     ({"whitening_params": {"epsilon": -1}}, "epsilon"),
                     ({"dbn_params": {"layer_params": [{"learning_rate": -1}, {}]}},
                      "learning_rate"),
                     ({"tiny_params": {"n_jobs": "x"}}, "n_jobs")):
        with pytest.raises(ValueError, match=what):
            PlaceRecognizer(**{**SMALL, **kw}).fit(X, y)


def test_a_frame_index_brings_its_runs_to_the_filter(tmp_path):
    """With a FrameIndex and no lengths, the filter restarts at each run (sequence_id)
    and no transition is counted across two runs."""
    X, y = rooms_data(10)          # CR x10, KT x10, PA x10
    files = []
    for i, img in enumerate(X):
        f = tmp_path / f"{i:02d}.png"
        Image.fromarray((img * 255).astype(np.uint8)).save(f)
        files.append(str(f))
    runs = ["run1"] * 15 + ["run2"] * 15
    frames = FrameIndex({"source": files, "sequence_id": runs, "label": y.tolist()})
    rec = PlaceRecognizer(**SMALL).fit(frames, y)
    by_hand = PlaceRecognizer(**SMALL).fit(X, y, lengths=[15, 15])
    np.testing.assert_allclose(rec.hmm_.transmat_, by_hand.hmm_.transmat_)
    P = rec.predict_proba(frames)
    np.testing.assert_allclose(rec.predict_sequence_proba(frames),
                               rec.hmm_.predict_proba(P, [15, 15]))
    assert not np.allclose(rec.predict_sequence_proba(frames), rec.hmm_.predict_proba(P))


def test_camera_frames_as_arrays_equal_their_files(tmp_path):
    """A robot's driver gives full-size arrays: they are reduced exactly like the same
    frame stored losslessly, so the probabilities agree."""
    X, y = rooms_data(10)
    rec = PlaceRecognizer(**SMALL).fit(X, y)
    rng = np.random.default_rng(5)
    frame = (rng.random((480, 640, 3)) * 255).astype(np.uint8)
    Image.fromarray(frame).save(tmp_path / "frame.png")
    np.testing.assert_array_equal(rec.predict_proba([frame]),
                                  rec.predict_proba([str(tmp_path / "frame.png")]))
    with pytest.raises(ValueError, match="list of image paths or a list of arrays, not both"):
        rec.predict_proba([frame, str(tmp_path / "frame.png")])


@pytest.mark.parametrize("key,value", [("backend", "torch"), ("n_iter", 5),
                                       ("batch_size", 10), ("random_state", 3)])
def test_dbn_params_that_the_recognizer_sets_itself_are_refused_by_name(key, value):
    """They were overridden without a word (a backend there then failed as "needs
    backend='torch'; got 'numpy'"): the error names the key and the parameter to use,
    before any frame is decoded."""
    X = np.random.default_rng(0).random((20, 768)).astype(np.float32)
    rec = PlaceRecognizer(hidden_layer_sizes=(8,), n_iter=1, dbn_params={key: value})
    with pytest.raises(ValueError, match=rf"dbn_params sets '{key}'.*"
                                         rf"PlaceRecognizer\({key}=\.\.\.\)"):
        rec.fit(X, np.repeat(["a", "b"], 10))
