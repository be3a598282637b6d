"""PlaceRecognizer's calibration (temperature) and novelty: equal to their parts, saved."""

import numpy as np
import pytest
from scipy.special import softmax

from tinyplaces import PlaceRecognizer, load, save
from tinyplaces.recognition import decide
from tinyplaces.recognition.calibration import TemperatureScaling, held_out_blocks
from tinyplaces.recognition.novelty import (
    STATISTICS,
    CodeNeighbours,
    OrientationMLP,
    novelty_statistics,
)

# the frames as they are: these tests rebuild the features by hand from them
# (tests/recognition/test_augment.py: the same with mirror images)
SMALL = {"hidden_layer_sizes": (24, 12), "n_iter": 3, "random_state": 0,
         "whitening_params": {"epsilon": 0.1}, "augment": "none"}


def room_runs(n_per=50, seed=0):
    """Two runs through three 'rooms' (bright bands), each room a stay of n_per frames."""
    rng = np.random.default_rng(seed)
    X, y = [], []
    for _run in range(2):
        for k, room in enumerate(["CR", "KT", "PA"]):
            base = np.full((24, 32), 0.3)
            base[:, 10 * k:10 * k + 10] = 0.8
            X.append(np.clip(base + 0.15 * rng.standard_normal((n_per, 24, 32)), 0, 1))
            y += [room] * n_per
    return np.concatenate(X).astype(np.float32), np.array(y), [3 * n_per, 3 * n_per]


@pytest.fixture(scope="module")
def calibrated():
    X, y, lengths = room_runs()
    rec = PlaceRecognizer(calibration="temperature", **SMALL).fit(X, y, lengths=lengths)
    return rec, X, y, lengths


def test_temperature_is_fitted_on_held_out_blocks_the_head_never_saw(calibrated):
    rec, X, y, lengths = calibrated
    held, kept = held_out_blocks(lengths)
    plain = PlaceRecognizer(**SMALL).fit_features(X)
    plain.fit_head(X[kept], y[kept], lengths=None)      # the head on the kept frames only
    # the same frames' features, coded in batches of other shapes, differ by float32
    # rounding that BLAS kernels make differently by shape (AVX2 ones: the coefficients
    # then differ by 7e-6 of the largest); a head trained on every frame differs by 0.22
    coef = plain.pipeline_[-1].coef_
    np.testing.assert_allclose(rec.pipeline_[-1].coef_, coef, rtol=0,
                               atol=1e-4 * np.abs(coef).max())
    z = plain.decision_function(X[held])
    t = TemperatureScaling().fit(z, np.searchsorted(plain.classes_, y[held])).temperature_
    assert rec.temperature_ == pytest.approx(t) and rec.temperature_ != 1.0
    np.testing.assert_allclose(rec.predict_proba(X),
                               softmax(rec.decision_function(X) / t, axis=1),
                               rtol=1e-4)   # float32 features


def test_no_calibration_is_temperature_one_and_the_raw_softmax():
    X, y, lengths = room_runs(seed=1)
    rec = PlaceRecognizer(**SMALL).fit(X, y, lengths=lengths)
    assert rec.temperature_ == 1.0
    np.testing.assert_allclose(rec.predict_proba(X), rec.pipeline_.predict_proba(X),
                               rtol=1e-4, atol=1e-5)


def test_binary_temperature_matches_the_logistic():
    X, y, lengths = room_runs(seed=2)
    two = y != "PA"
    rec = PlaceRecognizer(calibration="temperature", **SMALL).fit(X[two], y[two])
    z = rec.decision_function(X[two])
    p1 = 1 / (1 + np.exp(-z / rec.temperature_))
    np.testing.assert_allclose(rec.predict_proba(X[two])[:, 1], p1, rtol=1e-5)


def test_novelty_score_is_the_detector_on_the_dbn_statistics(calibrated):
    rec, X, _, _ = calibrated
    S = novelty_statistics(X, rec._whiten, rec.pipeline_.named_steps["dbn"],
                           orientation=rec.novelty_orientation_)
    np.testing.assert_allclose(rec.novelty_score(X), rec.novelty_.score_samples(S))
    assert rec.is_novel(X).mean() == pytest.approx(1 - rec.novelty_quantile, abs=0.01)


def test_faulty_frames_are_novel_and_answered_novel_not_unknown(calibrated):
    rec, X, _, _ = calibrated
    faulty = np.stack([np.zeros((24, 32)), np.ones((24, 32)), np.full((24, 32), 0.45),
                       np.full((24, 32), X[0].mean())]).astype(np.float32)
    assert rec.is_novel(faulty).all()
    got = rec.predict(np.concatenate([X[:2], faulty]), threshold=0.0, novelty=True)
    assert got[2:].tolist() == ["novel"] * 4 and "novel" not in got[:2].tolist()
    plain = rec.predict(np.concatenate([X[:2], faulty]), threshold=0.0)
    assert "novel" not in plain.tolist()      # novelty is asked for, never implied
    rec2 = PlaceRecognizer(novelty_label="?", **SMALL).fit(X[:150], np.repeat(
        ["CR", "KT", "PA"], 50))
    assert rec2.predict(faulty[:1], novelty=True).tolist() == ["?"]


def test_temporal_filter_skips_novel_frames(calibrated):
    rec, X, _, _ = calibrated
    frames = X[:40].copy()
    frames[10:15] = 1.0                                   # the lens is blinded a moment
    novel = rec.is_novel(frames)
    assert novel[10:15].all()
    want = rec.hmm_.predict_proba(rec.predict_proba(frames), novel=novel)
    # to float32 rounding: with novelty on the frames and their rotated copies are coded
    # by the DBN in one product
    np.testing.assert_allclose(rec.predict_sequence_proba(frames, novelty=True), want,
                               rtol=0, atol=1e-6)
    dec = rec.predict(frames, temporal=True, novelty=True)
    assert (dec[10:15] == "novel").all()
    np.testing.assert_array_equal(dec[~novel], decide(want, rec.classes_)[~novel])


def test_proba_and_novelty_is_predict_proba_and_is_novel_at_once(calibrated, monkeypatch):
    """The shared path (whitened and coded once) against the two calls: the same novel
    frames, probabilities to float32 rounding; and the classifier really reads the
    novelty pass's codes (the DBN's own up-pass is never called)."""
    from tinyplaces.rbm import DBN

    rec, X, _, _ = calibrated
    frames = X[:30].copy()
    frames[5:8] = 0.0                                     # a covered lens
    assert rec._novelty_shares_dbn()
    want_P, want_novel = rec.predict_proba(frames), rec.is_novel(frames)
    with monkeypatch.context() as m:
        def refuse(self, H):
            raise AssertionError("the frames were coded twice")
        m.setattr(DBN, "_codes", refuse)
        P, novel = rec.proba_and_novelty(frames)
        with pytest.raises(AssertionError, match="coded twice"):
            rec.predict_proba(frames)                     # the patch does bite
    np.testing.assert_array_equal(novel, want_novel)
    assert novel[5:8].all() and not novel.all()
    # float32 rounding: the shared path codes the frames and their rotated copies in one
    # product of 2n rows, which BLAS kernels round differently from one of n rows (AVX2
    # ones: up to 1.1e-5 in these probabilities, after the scaler divides the codes by
    # spreads down to 2.3e-4; AVX-512 ones: under 1e-6)
    np.testing.assert_allclose(P, want_P, rtol=0, atol=5e-5)
    for one in range(3):                                  # one frame at a time, as a robot
        p1, n1 = rec.proba_and_novelty(frames[one:one + 1])
        np.testing.assert_allclose(p1, rec.predict_proba(frames[one:one + 1]), atol=5e-5)
        assert n1.tolist() == [novel[one]]
    assert rec.predict(frames, novelty=True)[5:8].tolist() == ["novel"] * 3


def test_novelty_ranking_is_the_detectors_below_cut_and_leaves_the_decisions():
    X, y, lengths = room_runs(seed=5)
    a = PlaceRecognizer(**SMALL).fit(X, y, lengths=lengths)
    b = PlaceRecognizer(novelty_ranking="max", **SMALL).fit(X, y, lengths=lengths)
    assert a.novelty_.below_cut_ == "models" and b.novelty_.below_cut_ == "max"
    frames = X.copy()
    frames[:5] = 1.0
    np.testing.assert_array_equal(a.is_novel(frames), b.is_novel(frames))
    assert not np.allclose(a.novelty_score(frames), b.novelty_score(frames))


def test_novelty_under_the_svm_head_and_without_dbn():
    X, y, lengths = room_runs(seed=3)
    svm = PlaceRecognizer(head="svm", **SMALL).fit(X, y)
    assert svm.predict(np.ones((1, 768), np.float32), novelty=True).tolist() == ["novel"]
    pix = PlaceRecognizer(features="pixels", **SMALL).fit(X, y)
    assert pix.novelty_dbn_.layers_[0].components_.shape == (24, 768)
    assert pix.is_novel(np.zeros((1, 768), np.float32))[0]


def test_threshold_can_be_set_and_everything_is_saved(calibrated, tmp_path):
    rec, X, _, _ = calibrated
    back = load(save(rec, tmp_path / "m.safetensors"))
    assert back.temperature_ == rec.temperature_
    assert back.novelty_threshold_ == rec.novelty_threshold_
    np.testing.assert_allclose(back.novelty_score(X), rec.novelty_score(X))
    np.testing.assert_array_equal(back.predict(X, novelty=True), rec.predict(X, novelty=True))
    back.novelty_threshold_ = -np.inf
    assert back.is_novel(X[:3]).all()


def _bank(dbn, W):
    """The neighbour statistic's bank fitted by hand on the top-layer codes of whitened
    frames ``W``."""
    H = W
    for layer in dbn.layers_:
        H = layer.transform(H)
    return CodeNeighbours().fit(H)


def test_novelty_cut_is_fitted_on_frames_held_out_of_the_dbn():
    from tinyplaces.recognition.novelty import NoveltyDetector

    X, y, _ = room_runs(n_per=200, seed=4)                  # 1,200 frames: 10 % held out
    rec = PlaceRecognizer(**SMALL).fit_features(X)
    held, kept = held_out_blocks([len(X)], fraction=0.1)
    assert 100 <= held.sum() <= 140
    few = PlaceRecognizer(**SMALL).fit_features(X[:999])      # < 1,000: no hold-out
    assert few.pipeline_[1].n_samples_seen_ == 999
    assert rec.pipeline_[1].n_samples_seen_ == kept.sum()   # the whitening saw the rest
    dbn = rec.pipeline_.named_steps["dbn"]
    bank = _bank(dbn, rec._whiten(X[kept].reshape(-1, 768)))   # the DBN's own frames
    np.testing.assert_allclose(rec.novelty_neighbours_.bank_, bank.bank_, atol=1e-6)
    S = novelty_statistics(X[held], rec._whiten, dbn, orientation=rec.novelty_orientation_,
                           neighbours=rec.novelty_neighbours_)
    want = NoveltyDetector().fit(S).novelty_threshold_
    assert rec.novelty_threshold_ == pytest.approx(want)


def test_novelty_under_the_cnn_with_a_density_of_its_own(tmp_path):
    pytest.importorskip("torch", reason="features='cnn' needs PyTorch")
    X, y, lengths = room_runs(seed=5)
    rec = PlaceRecognizer(features="cnn", cnn_params={"channels": (4, 8), "block": "plain",
                                                      "n_epochs": 2, "batch_size": 16},
                          **SMALL).fit(X, y, lengths=lengths)
    assert "whiten" not in rec.pipeline_.named_steps                # the CNN has none
    zca, dbn = rec.novelty_whitening_, rec.novelty_dbn_
    want = novelty_statistics(X, lambda T: zca.transform(T).astype(np.float32), dbn,
                              orientation=rec.novelty_orientation_)
    np.testing.assert_allclose(rec.novelty_score(X), rec.novelty_.score_samples(want),
                               rtol=1e-5)
    white = np.ones((1, 768), np.float32)
    assert rec.predict(white, novelty=True).tolist() == ["novel"]
    back = load(save(rec, tmp_path / "cnn.safetensors"))
    np.testing.assert_allclose(back.novelty_score(X), rec.novelty_score(X), rtol=1e-6)


def test_block_folds_partition_each_run_into_contiguous_blocks():
    from tinyplaces.recognition.calibration import block_folds

    fold = block_folds([1000, 1, 1, 1, 500], n_folds=5, n_blocks=20)
    assert fold.shape == (1503,) and set(fold.tolist()) == set(range(5))
    run = fold[:1000]
    for k in range(5):
        m = run == k
        assert m.sum() == 200
        assert np.count_nonzero(np.diff(m.astype(int)) == 1) + m[0] == 20   # 20 blocks
    assert fold[1000:1003].tolist() == [0, 1, 2]             # photographs in turn
    assert np.bincount(fold[1003:], minlength=5).tolist() == [100] * 5
    short = block_folds([36, 36, 3])                  # spans of 1-2 frames: fewer spans
    assert short.max() == 4 and np.bincount(short[:36], minlength=5).min() >= 7
    odd = block_folds([1013])                          # spans of unequal lengths
    assert odd.max() == 4 and np.bincount(odd).min() >= 200
    assert short[36:72].tolist() == short[:36].tolist()
    assert short[72:].tolist() == [0, 1, 2]


def test_small_training_sets_cross_fit_the_novelty_cut():
    from sklearn.base import clone
    from sklearn.pipeline import Pipeline

    from tinyplaces.recognition.calibration import block_folds
    from tinyplaces.recognition.novelty import NoveltyDetector

    X, _, _ = room_runs(n_per=50, seed=6)                     # 300 frames: no hold-out
    rec = PlaceRecognizer(**SMALL).fit_features(X)
    assert rec.pipeline_[1].n_samples_seen_ == 300              # features see them all
    fold = block_folds([300])
    S = np.empty((300, rec.novelty_.center_.size))
    for k in range(5):                                          # by hand: 5 alphabets
        part = clone(rec)
        pipe = Pipeline(part._make_feature_steps() + [("head", part._make_head())])
        pipe[1:-1].fit(X.reshape(300, -1)[fold != k])
        part.pipeline_ = pipe
        dbn = pipe.named_steps["dbn"]
        w = OrientationMLP(random_state=0).fit(X[fold != k])
        bank = _bank(dbn, part._whiten(X[fold != k].reshape(-1, 768)))
        S[fold == k] = novelty_statistics(X[fold == k], part._whiten, dbn, orientation=w,
                                          neighbours=bank)
    want = NoveltyDetector().fit(S)
    assert rec.novelty_threshold_ == pytest.approx(want.novelty_threshold_)
    np.testing.assert_allclose(rec.novelty_.center_, want.center_)
    # new frames like the training frames are called novel near 1 - quantile; the cut
    # on the DBN's own training frames calls far more of them novel
    new, _, _ = room_runs(n_per=100, seed=7)
    own = NoveltyDetector().fit(rec._novelty_statistics(X))
    rate, own_rate = rec.is_novel(new).mean(), own.predict(rec._novelty_statistics(new)).mean()
    assert rate <= 0.04, (rate, own_rate)
    assert own_rate > 2 * rate, (rate, own_rate)


def lit_runs(n_per=200, seed=8):
    """Two runs of frames lit from above (a bright ceiling band, a dark floor, a door
    whose height varies), 6 * n_per frames."""
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(6 * n_per):
        t = np.full((24, 32), 0.45)
        t[:5] = 0.85                                           # ceiling lights
        t[19:] = 0.2                                           # floor
        x, h = rng.integers(0, 24), rng.integers(8, 14)
        t[19 - h:19, x:x + 8] = 0.6                            # a door standing on it
        frames.append(t + 0.08 * rng.standard_normal((24, 32)))
    return np.clip(np.stack(frames), 0, 1).astype(np.float32)


@pytest.fixture(scope="module")
def lit():
    X = lit_runs()
    return PlaceRecognizer(**SMALL).fit_features(X), X


def test_upside_down_frames_are_novel_by_their_orientation(lit):
    rec, X = lit
    new = lit_runs(n_per=20, seed=9)
    turned = new[:, ::-1, ::-1]
    assert isinstance(rec.novelty_orientation_, OrientationMLP)
    assert rec.is_novel(new).mean() <= 0.1                  # 1 %, of 120 frames
    assert rec.is_novel(turned).mean() >= 0.99
    S = rec._novelty_statistics(turned)
    k = list(STATISTICS).index("orientation")
    np.testing.assert_allclose(S[:, k], -rec._novelty_statistics(new)[:, k], atol=1e-9)
    np.testing.assert_allclose(S[:, k], rec.novelty_orientation_.decision_function(turned))
    # caught by it: its own scaled value is past the cut (whatever else also is; on these
    # plain frames the free energy of a turned frame is as far out)
    z = rec.novelty_._z(S)[:, k]
    assert (z > rec.novelty_threshold_).mean() >= 0.99
    assert (rec.novelty_._z(rec._novelty_statistics(new))[:, k]
            <= rec.novelty_threshold_).mean() >= 0.95


def test_orientation_network_is_saved_and_an_older_linear_one_still_scores(lit, tmp_path):
    rec, X = lit
    back = load(save(rec, tmp_path / "lit.safetensors"))
    assert isinstance(back.novelty_orientation_, OrientationMLP)
    np.testing.assert_array_equal(back.novelty_orientation_.coef_hidden_,
                                  rec.novelty_orientation_.coef_hidden_)
    np.testing.assert_allclose(back.novelty_score(X[:50]), rec.novelty_score(X[:50]))
    # a model of the linear read-out (the weights of the first RBM's pair difference)
    from sklearn.base import clone

    old = clone(rec)
    old.__dict__.update({k: v for k, v in rec.__dict__.items() if k.endswith("_")})
    w = np.random.default_rng(0).standard_normal(SMALL["hidden_layer_sizes"][0])
    old.novelty_orientation_ = w
    dbn = old.pipeline_.named_steps["dbn"]
    want = old.novelty_.score_samples(novelty_statistics(X[:50], old._whiten, dbn,
                                                         orientation=w))
    back = load(save(old, tmp_path / "old.safetensors"))
    assert isinstance(back.novelty_orientation_, np.ndarray)
    np.testing.assert_allclose(back.novelty_score(X[:50]), want, rtol=1e-6)
