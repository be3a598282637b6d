"""Fine-tuning DBN + softmax by back-propagation: the gradient against finite differences,
the loss going down, early stopping keeping the best held-out epoch, the novelty model
left generative, persistence, export and seeding."""

import copy

import numpy as np
import pytest
from sklearn.linear_model import LogisticRegression
from sklearn.preprocessing import StandardScaler

from tinyplaces import PlaceRecognizer, load, save
from tinyplaces.exceptions import InputError
from tinyplaces.rbm import DBN
from tinyplaces.recognition.calibration import held_out_blocks
from tinyplaces.recognition.finetune import FineTuneNetwork, fine_tune


def _rooms_tiny(n_per_room=150, noise=0.3, seed=0):
    """Tiny images of three rooms (smooth random scenes plus noise), (n, 768) float32,
    shuffled so that every held-out block holds every room."""
    rng = np.random.default_rng(seed)
    X, y = [], []
    for k, proto in enumerate(rng.random((3, 6, 8))):
        big = np.kron(proto, np.ones((4, 4)))                     # (24, 32)
        X.append(np.clip(big + noise * rng.standard_normal((n_per_room, 24, 32)), 0, 1))
        y += [f"R{k}"] * n_per_room
    X, y = np.concatenate(X).reshape(-1, 768).astype(np.float32), np.array(y)
    perm = rng.permutation(len(y))
    return X[perm], y[perm]


def _network(n_classes, dtype=np.float64, seed=0, output="top", sizes=(7, 5)):
    """A small DBN (with sigma != 1 on the Gaussian layer, to exercise 1 / sigma), its
    scaler and a softmax head, and data: (net, V, y)."""
    rng = np.random.default_rng(seed)
    V = rng.standard_normal((60, 12)).astype(dtype)
    y = np.arange(60) % n_classes
    dbn = DBN(hidden_layer_sizes=sizes, n_iter=2, output=output, random_state=0).fit(V)
    dbn.layers_[0].sigma_ = rng.uniform(0.5, 2.0, 12).astype(dtype)
    for rbm in dbn.layers_:   # weights of order one: features that vary, a loss of order one
        rbm.components_ = rng.normal(0, 0.5, rbm.components_.shape).astype(dtype)
    H = dbn.transform(V)
    scaler = StandardScaler().fit(H)
    head = LogisticRegression(C=0.5).fit(scaler.transform(H), y)
    net = FineTuneNetwork(dbn, scaler, head, C=0.5, dtype=dtype)
    # move away from the head's optimum so that every gradient is large
    net.params = [p + 0.1 * rng.standard_normal(p.shape) for p in net.params]
    return net, V, y


def _start(n_iter):
    """A fitted recognizer's steps, the whitened frames, labels, the held-out blocks and
    a head fitted on the other frames: what fine_tune starts from."""
    X, y = _rooms_tiny()
    rec = PlaceRecognizer(hidden_layer_sizes=(32, 16), n_iter=n_iter, augment="none",
                          random_state=0).fit(X, y)       # fine_tune sees these frames
    steps = rec.pipeline_.named_steps
    V = rec._whiten(X)
    held, _ = held_out_blocks([len(y)])
    head = copy.deepcopy(steps["head"]).fit(steps["scale"].transform(
        steps["dbn"].transform(V))[~held], y[~held])
    return steps, V, y, held, head


@pytest.mark.parametrize("output, sizes", [("top", (7, 5)), ("all", (7, 5, 4))])
@pytest.mark.parametrize("n_classes", [3, 2])
def test_gradient_matches_central_finite_differences(n_classes, output, sizes):
    # output="all": the head reads every layer, so each layer's gradient sums the path
    # through the layers above and its own path into the head
    net, V, y = _network(n_classes, output=output, sizes=sizes)
    assert net.params[-2].shape[1] == (sum(sizes) if output == "all" else sizes[-1])
    loss, grads = net.loss_and_grad(V, y, n_total=200)
    assert np.isclose(loss, net.loss_and_grad(V, y, 200)[0])
    rng = np.random.default_rng(1)
    eps = 1e-5
    for p, g in zip(net.params, grads, strict=True):
        assert g.shape == p.shape
        for i in rng.choice(p.size, size=min(p.size, 8), replace=False):
            idx = np.unravel_index(i, p.shape)
            old = p[idx]
            p[idx] = old + eps
            up = net.loss_and_grad(V, y, 200)[0]
            p[idx] = old - eps
            down = net.loss_and_grad(V, y, 200)[0]
            p[idx] = old
            assert (up - down) / (2 * eps) == pytest.approx(g[idx], rel=1e-6, abs=1e-8)


@pytest.mark.parametrize("output", ["top", "all"])
def test_forward_is_the_recognizers_probabilities(output):
    X, y = _rooms_tiny(60)
    rec = PlaceRecognizer(hidden_layer_sizes=(32, 16), n_iter=2, random_state=0,
                          dbn_params={"output": output}).fit(X, y)
    steps = rec.pipeline_.named_steps
    net = FineTuneNetwork(steps["dbn"], steps["scale"], steps["head"], C=0.01)
    Z = net.full_logits(net.forward(rec._whiten(X))[0])
    P = np.exp(Z - Z.max(axis=1, keepdims=True))
    np.testing.assert_allclose(P / P.sum(axis=1, keepdims=True), rec.predict_proba(X),
                               atol=1e-5)


def test_fine_tuning_lowers_the_training_loss_and_keeps_the_best_held_out_epoch():
    steps, V, y, held, head = _start(n_iter=3)
    before = copy.deepcopy((steps["dbn"].layers_[0].components_, head.coef_))
    dbn, tuned, hist = fine_tune(steps["dbn"], steps["scale"], head, V, y, held, C=0.01,
                                 learning_rate=3e-3, max_epochs=40, patience=40,
                                 random_state=0)
    train = hist["train_loss"][1:]
    assert train[-1] < 0.5 * train[0]                      # the loss goes down
    losses = hist["held_out_log_loss"]
    assert len(losses) == 41                                # epoch 0 and all 40
    assert hist["best_epoch"] == int(np.argmin(losses)) > 0
    assert np.argmin(losses) < 40                           # it over-fits later: stopped
    net = FineTuneNetwork(dbn, steps["scale"], tuned, C=0.01)
    yi = np.searchsorted(tuned.classes_, y)
    assert net.log_loss(V[held], yi[held]) == pytest.approx(min(losses), rel=1e-5)
    # the inputs are left alone
    np.testing.assert_array_equal(steps["dbn"].layers_[0].components_, before[0])
    np.testing.assert_array_equal(head.coef_, before[1])
    # patience stops it: no better epoch in the last `patience` ones
    _, _, short = fine_tune(steps["dbn"], steps["scale"], head, V, y, held, C=0.01,
                            learning_rate=3e-3, max_epochs=40, patience=3, random_state=0)
    assert len(short["held_out_log_loss"]) - 1 == short["best_epoch"] + 3
    assert short["held_out_log_loss"] == losses[:len(short["held_out_log_loss"])]


def test_recognizer_fine_tune_is_seeded_and_leaves_the_novelty_model_generative():
    X, y = _rooms_tiny()
    kw = {"hidden_layer_sizes": (32, 16), "n_iter": 3, "random_state": 0}
    plain = PlaceRecognizer(**kw).fit(X, y)
    a = PlaceRecognizer(fine_tune=True, **kw).fit(X, y)
    b = PlaceRecognizer(fine_tune=True, **kw).fit(X, y)
    np.testing.assert_array_equal(a.predict_proba(X), b.predict_proba(X))
    assert a.fine_tune_history_ == b.fine_tune_history_
    assert a.fine_tune_history_["best_epoch"] > 0
    assert a.score(X, y) > plain.score(X, y)
    assert not np.allclose(a.predict_proba(X), plain.predict_proba(X), atol=1e-3)
    # the density model is the DBN before fine-tuning: the same scores as without it
    np.testing.assert_array_equal(a.novelty_score(X), plain.novelty_score(X))
    np.testing.assert_array_equal(a.novelty_dbn_.layers_[0].components_,
                                  plain.pipeline_.named_steps["dbn"].layers_[0].components_)
    # the tuned DBN is not the novelty model's: the one-pass path codes the frames twice
    assert plain._novelty_shares_dbn() and not a._novelty_shares_dbn()
    P, novel = a.proba_and_novelty(X)
    np.testing.assert_array_equal(P, a.predict_proba(X))
    np.testing.assert_array_equal(novel, a.is_novel(X))
    # a second fit_head starts again from the generative DBN, not from the tuned one
    a.fit_head(X, y)
    np.testing.assert_array_equal(a.predict_proba(X), b.predict_proba(X))
    a.set_params(fine_tune=False).fit_head(X, y)
    np.testing.assert_array_equal(a.predict_proba(X), plain.predict_proba(X))
    assert not hasattr(a, "novelty_dbn_") and not hasattr(a, "fine_tune_history_")


def test_fine_tuned_held_out_frames_are_never_trained_on():
    """Changing the frames the early stopping holds out changes which epoch is kept, but
    not the path of the training: with patience beyond the epochs, the held-out losses
    of the same epochs come from the same parameters whatever the held-out frames are."""
    steps, V, y, held, head = _start(n_iter=2)
    kw = {"C": 0.01, "max_epochs": 6, "patience": 6, "random_state": 0}
    V2 = V.copy()
    V2[held] = np.random.default_rng(5).standard_normal(V2[held].shape)  # other frames
    y2 = y.copy()
    y2[held] = np.roll(y[held], 1)
    _, _, h1 = fine_tune(steps["dbn"], steps["scale"], head, V, y, held, **kw)
    _, _, h2 = fine_tune(steps["dbn"], steps["scale"], head, V2, y2, held, **kw)
    assert h1["train_loss"] == h2["train_loss"]


def test_fine_tuned_recognizer_round_trips_and_exports(tmp_path):
    X, y = _rooms_tiny()
    rec = PlaceRecognizer(hidden_layer_sizes=(32, 16), n_iter=3, random_state=0,
                          fine_tune=True, calibration="temperature").fit(X, y)
    assert rec.temperature_ != 1.0
    save(rec, tmp_path / "m.tp")
    back = load(tmp_path / "m.tp")
    np.testing.assert_array_equal(back.predict_proba(X), rec.predict_proba(X))
    np.testing.assert_array_equal(back.novelty_score(X), rec.novelty_score(X))
    assert back.fine_tune_history_ == rec.fine_tune_history_
    pytest.importorskip("onnxruntime", reason="the onnx extra is not installed")
    pytest.importorskip("onnx", reason="the onnx extra is not installed")
    import onnxruntime as ort

    from tinyplaces.export import to_onnx

    sess = ort.InferenceSession(to_onnx(rec).SerializeToString(),
                                providers=["CPUExecutionProvider"])
    P = sess.run(["probabilities"], {"tiny": X})[0]
    # a DBN of 3 epochs spreads its top layer by ~1e-3, which the standardisation divides
    # float32 rounding by, and the temperature (~0.5 here) doubles it: tests/test_export.py
    # explains the 5e-5 of such ill-conditioned models (measured here: 1.8e-5)
    np.testing.assert_allclose(P, rec.predict_proba(X), atol=5e-5, rtol=0)


def test_fine_tune_needs_the_dbn_and_the_softmax():
    X, y = _rooms_tiny(20)
    for kw in ({"features": "pixels"}, {"head": "svm"}):
        with pytest.raises(InputError, match="fine_tune=True"):
            PlaceRecognizer(fine_tune=True, **kw).fit(X, y)
    with pytest.raises(InputError, match="unknown keys"):
        PlaceRecognizer(fine_tune=True, fine_tune_params={"epochs": 3}).fit(X, y)


def test_fine_tune_auto_fine_tunes_from_1000_frames_where_it_applies():
    """``fine_tune="auto"`` (the default) is ``fine_tune=True`` from 1,000 training
    frames, ``False`` below, and the softmax alone wherever fine-tuning does not apply
    (the SVM, the pixels) instead of an error; ``fine_tuned_`` says which was done."""
    X, y = _rooms_tiny(334)                                           # 1,002 frames
    kw = {"hidden_layer_sizes": (16, 8), "n_iter": 1, "random_state": 0,
          "fine_tune_params": {"max_epochs": 2}}
    auto = PlaceRecognizer(**kw)
    assert auto.fine_tune == "auto"
    auto.fit(X, y)
    tuned = PlaceRecognizer(fine_tune=True, **kw).fit(X, y)
    assert auto.fine_tuned_ and tuned.fine_tuned_ and hasattr(auto, "fine_tune_history_")
    np.testing.assert_array_equal(auto.predict_proba(X), tuned.predict_proba(X))
    few = slice(0, 999)
    auto.fit_head(X[few], y[few])                                     # 999 frames
    plain = PlaceRecognizer(fine_tune=False, **kw).fit_features(X).fit_head(X[few], y[few])
    assert not auto.fine_tuned_ and not plain.fine_tuned_
    assert not hasattr(auto, "fine_tune_history_")
    np.testing.assert_array_equal(auto.predict_proba(X), plain.predict_proba(X))
    # runs too short to hold any block out (20 % of blocks of 1 frame): the softmax
    # alone, not fine_tune=True's error
    short = np.full(len(y) // 2, 2)
    auto.fit_head(X, y, lengths=short)
    assert not auto.fine_tuned_
    with pytest.raises(InputError, match="held out"):
        PlaceRecognizer(fine_tune=True, **kw).fit(X, y, lengths=short)
    # the fewest held-out frames auto stops on is 100: runs of 44 frames hold 88 out,
    # runs of 45 hold 110 (fine_tune=True stops on either)
    from tinyplaces.recognition.calibration import held_out_blocks

    for run, tunes in ((44, False), (45, True)):
        lengths = [run] * (len(y) // run) + [len(y) % run]
        assert (held_out_blocks(lengths)[0].sum() >= 100) == tunes
        assert auto.fit_head(X, y, lengths=lengths).fine_tuned_ == tunes
    for other in ({"head": "svm"}, {"features": "pixels"}):
        rec = PlaceRecognizer(**kw, **other).fit(X, y)
        assert not rec.fine_tuned_
        with pytest.raises(InputError, match="fine_tune=True"):   # a NumPy True too
            PlaceRecognizer(fine_tune=np.True_, **kw, **other).fit(X, y)


def test_shifted_frames_are_each_frame_moved_by_its_offset_border_repeated():
    """Oracle: each output pixel is the input pixel at (i + dy, j + dx), clamped to the
    image (the border repeated), for the offsets the generator draws."""
    from tinyplaces.recognition.finetune import shifted_frames

    T = np.random.default_rng(0).random((40, 768)).astype(np.float32)
    out = shifted_frames(T, np.random.default_rng(1), 2)
    dy, dx = np.random.default_rng(1).integers(-2, 3, size=(2, 40))
    assert out.shape == (40, 768) and out.dtype == np.float32
    assert {int(v) for v in dy} == set(range(-2, 3))       # every offset is drawn
    for k in range(40):
        img = T[k].reshape(24, 32)
        want = np.array([[img[min(max(i + dy[k], 0), 23), min(max(j + dx[k], 0), 31)]
                          for j in range(32)] for i in range(24)])
        np.testing.assert_array_equal(out[k].reshape(24, 32), want)
    np.testing.assert_array_equal(shifted_frames(T, np.random.default_rng(1), 0), T)


def test_fine_tuning_with_shifts_trains_on_shifted_frames_and_stops_on_the_frames():
    """With max_shift the batches are the shifted tiny images, whitened by the given
    whitening (never the held-out frames, which stay as they are); without the tiny
    images, or with a shift that is no whole number of pixels, it is a clear error; the
    recognizer passes them (fine_tune_params={"max_shift": 1}), seeded."""
    X, y = _rooms_tiny()
    rec = PlaceRecognizer(hidden_layer_sizes=(32, 16), n_iter=2, augment="none",
                          random_state=0).fit(X, y)
    steps = rec.pipeline_.named_steps
    held, _ = held_out_blocks([len(y)])
    head = copy.deepcopy(steps["head"]).fit(steps["scale"].transform(
        steps["dbn"].transform(rec._whiten(X)))[~held], y[~held])
    seen = []

    def whiten(T):
        seen.append(T.copy())
        return rec._whiten(T)

    kw = {"C": 0.01, "max_epochs": 2, "patience": 5, "random_state": 0}
    _, _, plain = fine_tune(steps["dbn"], steps["scale"], head, rec._whiten(X), y, held, **kw)
    _, _, shifted = fine_tune(steps["dbn"], steps["scale"], head, rec._whiten(X), y, held,
                              max_shift=2, frames=X, whiten=whiten, **kw)
    assert shifted["train_loss"] != plain["train_loss"]
    batches = np.concatenate(seen)
    assert len(batches) == 2 * (~held).sum()               # each training frame, each epoch
    held_rows = {X[i].tobytes() for i in np.flatnonzero(held)}
    assert not any(b.tobytes() in held_rows for b in batches)
    assert sum(b.tobytes() in {x.tobytes() for x in X} for b in batches) < len(batches)
    with pytest.raises(InputError, match="max_shift needs the frames"):
        fine_tune(steps["dbn"], steps["scale"], head, rec._whiten(X), y, held, max_shift=1,
                  **kw)
    for bad in (-1, 0.5, True):
        with pytest.raises(InputError, match="max_shift must be a whole number"):
            fine_tune(steps["dbn"], steps["scale"], head, rec._whiten(X), y, held,
                      max_shift=bad, frames=X, whiten=whiten, **kw)
    # the recognizer (its features as fitted above): seeded, and the shifts change the path
    runs = []
    for shift in (1, 1, 0):
        rec.set_params(fine_tune=True, fine_tune_params={"max_shift": shift, "max_epochs": 3})
        rec.fit_head(X, y)
        runs.append((rec.predict_proba(X), rec.fine_tune_history_["train_loss"]))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1] != runs[2][1]
