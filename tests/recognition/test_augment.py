"""``augment="flip"``: the whitening, the DBN and the classifier learn from every training
frame and its mirror image; the temporal filter, the held-out blocks and prediction see
the frames as they are."""

import numpy as np
import pytest

from tinyplaces import PlaceRecognizer
from tinyplaces.preprocessing import mirror_images
from tinyplaces.recognition.calibration import fit_with_temperature, held_out_blocks
from tinyplaces.recognition.novelty import (
    NEIGHBOUR_BANK,
    NoveltyDetector,
    novelty_statistics,
    top_codes,
)
from tinyplaces.recognition.recognizer import make_head
from tinyplaces.recognition.temporal import HMMFilter


def _data(n_per_room=40, seed=0):
    """Tiny images whose rooms differ on the left side only (mirror images differ)."""
    rng = np.random.default_rng(seed)
    y = np.repeat(["CR", "KT", "PA"], n_per_room)
    X = rng.random((len(y), 24, 32), dtype=np.float32) * 0.5
    for k, room in enumerate(["CR", "KT", "PA"]):
        X[y == room, :, 2 + 4 * k:6 + 4 * k] += 0.5
    return X, y


def test_mirror_images_moves_each_pixel_to_the_mirrored_column():
    rng = np.random.default_rng(1)
    T = rng.random((3, 768), dtype=np.float32)
    M = mirror_images(T)
    assert M.shape == (3, 768) and M.dtype == np.float32
    for i in range(3):
        for r in range(24):
            for c in range(32):
                assert M[i, 32 * r + c] == T[i, 32 * r + (31 - c)]
    np.testing.assert_array_equal(mirror_images(M), T)     # an involution


def _small(**kw):
    return PlaceRecognizer(hidden_layer_sizes=(16, 8), n_iter=2, random_state=0, **kw)


def test_the_features_learn_from_the_mirror_images_too():
    X, y = _data()
    flat = X.reshape(len(X), -1)
    flip = _small(augment="flip").fit(X, y).pipeline_.named_steps["whiten"]
    none = _small(augment="none").fit(X, y).pipeline_.named_steps["whiten"]
    # the whitening's mean is that of the frames and their mirror images: symmetric
    both = np.concatenate([flat, mirror_images(flat)])
    np.testing.assert_allclose(flip.mean_, both.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(none.mean_, flat.mean(0), rtol=1e-5, atol=1e-6)
    assert np.abs(none.mean_ - mirror_images(none.mean_[None])[0]).max() > 0.1


def test_the_novelty_cut_sees_the_held_out_frames_only_and_not_their_mirrors():
    X, _ = _data(n_per_room=400)                             # 1,200 frames: 10 % held out
    rec = _small(augment="flip").fit_features(X)
    held, kept = held_out_blocks([len(X)], fraction=0.1)
    assert rec.pipeline_[1].n_samples_seen_ == 2 * kept.sum()   # kept frames and mirrors
    dbn = rec.pipeline_.named_steps["dbn"]
    # the neighbour bank holds the kept frames' codes, not their mirrors'
    assert len(rec.novelty_neighbours_.bank_) == min(kept.sum(), NEIGHBOUR_BANK)
    np.testing.assert_allclose(rec.novelty_neighbours_.mean_, top_codes(
        dbn, dbn.layers_[0].transform(rec._whiten(X[kept].reshape(-1, 768)))).mean(axis=0),
        rtol=1e-5)
    S = novelty_statistics(X[held], rec._whiten, dbn, orientation=rec.novelty_orientation_,
                           neighbours=rec.novelty_neighbours_)
    assert rec.novelty_threshold_ == pytest.approx(NoveltyDetector().fit(S).novelty_threshold_)


def test_the_head_is_the_one_fitted_on_frames_and_mirror_images():
    X, y = _data()
    rec = _small(augment="flip").fit(X, y)
    flat = X.reshape(len(X), -1)
    F, Fm = rec._features(flat), rec._features(mirror_images(flat))
    ref = make_head("softmax", C=None, max_iter=1000, random_state=0).fit(
        np.concatenate([F, Fm]), np.tile(y, 2))
    head = rec.pipeline_.named_steps["head"]
    np.testing.assert_allclose(head.coef_, ref.coef_, rtol=1e-6, atol=1e-8)
    # without augmentation: the frames alone
    none = _small(augment="none").fit(X, y)
    ref = make_head("softmax", C=None, max_iter=1000).fit(none.transform(X), y)
    np.testing.assert_allclose(none.pipeline_.named_steps["head"].coef_, ref.coef_,
                               rtol=1e-6, atol=1e-8)


def test_the_temporal_filter_counts_the_frames_as_they_are():
    X, y = _data()
    lengths = [60, 60]
    rec = _small(augment="flip").fit(X, y, lengths=lengths)
    ref = HMMFilter(smoothing=1.0, classes=rec.classes_).fit(y, lengths)
    np.testing.assert_array_equal(rec.hmm_.transmat_, ref.transmat_)


def test_temperature_sees_held_out_frames_only_and_the_head_their_mirrors_not():
    rng = np.random.default_rng(3)
    F = rng.standard_normal((200, 5))
    y = np.where(F[:, 0] > 0, "a", "b")
    Fm = rng.standard_normal((200, 5))
    head, T = fit_with_temperature(make_head("softmax", C=None, max_iter=1000), F, y,
                                   [200], mirrored=Fm)
    held, _ = held_out_blocks([200])
    ref = make_head("softmax", C=None, max_iter=1000).fit(
        np.concatenate([F[~held], Fm[~held]]), np.tile(y[~held], 2))
    np.testing.assert_allclose(head.coef_, ref.coef_, rtol=1e-6, atol=1e-8)
    assert np.isfinite(T) and T > 0


@pytest.mark.parametrize("calibration", ["none", "temperature"])
def test_fine_tuning_with_mirror_images(calibration, monkeypatch):
    from tinyplaces.recognition import finetune

    seen = {}
    real = finetune.fine_tune

    def spy(dbn, scaler, head, V, y, held, **kw):
        seen.update(V=V, y=y, held=held)
        return real(dbn, scaler, head, V, y, held, **kw)

    monkeypatch.setattr(finetune, "fine_tune", spy)
    X, y = _data(n_per_room=60)
    rec = _small(augment="flip", fine_tune=True, calibration=calibration,
                 fine_tune_params={"max_epochs": 2}).fit(X, y, lengths=[90, 90])
    # the frames, then their mirror images, whitened; each mirror held out with its frame
    flat = X.reshape(len(X), -1)
    held, _ = held_out_blocks([90, 90])
    np.testing.assert_array_equal(seen["held"], np.tile(held, 2))
    np.testing.assert_array_equal(seen["y"], np.tile(y, 2))
    np.testing.assert_allclose(seen["V"][180:], rec._whiten(mirror_images(flat)), atol=1e-6)
    assert rec.predict_proba(X).shape == (180, 3)
    assert np.isfinite(rec.temperature_) and rec.temperature_ > 0
    assert len(rec.fine_tune_history_["held_out_log_loss"]) >= 2


def test_prediction_is_unchanged_by_augmentation_settings_once_fitted():
    X, y = _data()
    rec = _small(augment="flip").fit(X, y)
    p = rec.predict_proba(X[:5])
    rec.set_params(augment="none")     # a fitting setting: prediction ignores it
    np.testing.assert_array_equal(rec.predict_proba(X[:5]), p)


def test_augment_is_checked():
    X, y = _data()
    with pytest.raises(ValueError, match="augment"):
        _small(augment="sideways").fit(X, y)
