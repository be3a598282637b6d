"""TinyCNN and PlaceRecognizer(features="cnn"): held-out split, the one forward pass against
torch.nn layers, augmentation, determinism, early stopping, persistence, errors."""

import copy
import sys

import numpy as np
import pytest

from tinyplaces import PlaceRecognizer, load, save
from tinyplaces.exceptions import InputError
from tinyplaces.recognition.cnn import TinyCNN, held_out_rows

# small and plain for speed; the residual block's forward pass has its own oracle test below
FAST = {"channels": (4, 8), "block": "plain", "n_epochs": 8, "batch_size": 8,
        "learning_rate": 0.01, "random_state": 0}


def stripes(n_per=24, seed=0):
    """Three rooms told apart by texture, wherever it lies: horizontal stripes, vertical
    stripes, or none (a network that pools over positions and is trained on mirrored
    copies can learn textures, not where a bright band lies)."""
    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[:24, :32]
    X, y = [], []
    for room, base in (("CR", (rows // 2) % 2), ("KT", (cols // 2) % 2),
                       ("PA", np.full((24, 32), 0.5))):
        shift = rng.integers(0, 4, n_per)[:, None, None]
        img = np.roll(np.broadcast_to(0.3 + 0.4 * base, (n_per, 24, 32)), 0)
        img = np.where(shift % 2 == 1, 1.0 - img, img)     # phase of the stripes
        X.append(np.clip(img + 0.1 * rng.standard_normal((n_per, 24, 32)), 0, 1))
        y += [room] * n_per
    return np.concatenate(X).astype(np.float32), np.array(y)


@pytest.fixture(scope="module")
def torch():
    return pytest.importorskip("torch", reason="TinyCNN needs PyTorch")


@pytest.fixture(scope="module")
def fitted(torch):
    X, y = stripes()
    return TinyCNN(**FAST).fit(X, y), X, y


# -- the held-out part ------------------------------------------------------------------


def test_held_out_rows_are_the_tail_of_each_rooms_frames_in_each_sequence():
    #        sequence 1 (10 frames)              sequence 2 (6 frames)
    y = np.array(list("AAAAABBBAA") + list("CCCCCC"))
    rows = held_out_rows(y, [10, 6], fraction=0.25)
    # A: 7 frames in seq 1 -> last 2 (rows 8, 9); B: 3 -> last 1 (row 7); C: 6 -> last 2
    assert rows.tolist() == [7, 8, 9, 14, 15]


def test_unordered_images_are_pooled_into_one_fixed_part():
    y = np.array(list("AAAABBBB"))
    # eight one-frame sequences (an image folder) = one sequence of eight
    np.testing.assert_array_equal(held_out_rows(y, [1] * 8, 0.25), held_out_rows(y, None, 0.25))
    assert held_out_rows(y, None, 0.5).tolist() == [2, 3, 6, 7]
    # a room with one frame keeps it for training; fraction 0 holds out nothing
    assert held_out_rows(np.array(list("AAAAB")), None, 0.6).tolist() == [2, 3]
    assert held_out_rows(y, None, 0.0).size == 0


# -- one forward pass, checked against torch.nn's layers -----------------------------------


@pytest.mark.parametrize("block", ["plain", "residual"])
def test_forward_equals_torch_nn_layers(torch, block):
    """The functional forward pass (used by training and prediction) against the same
    network built from torch.nn modules with the same weights, in eval mode."""
    from tinyplaces.recognition import cnn

    nn = torch.nn
    g = torch.Generator().manual_seed(1)
    channels = (3, 5)
    W = cnn._init_weights(torch, channels, block, 4, g)
    for k, v in W.items():  # non-trivial BN statistics and scales
        if k.endswith(("running_mean", "bn.bias")):
            W[k] = torch.randn(v.shape, generator=g) * 0.3
        elif k.endswith(("running_var", "bn.weight")):
            W[k] = torch.rand(v.shape, generator=g) + 0.5

    def conv_bn(name, c_in, c_out, k):
        conv = nn.Conv2d(c_in, c_out, k, padding=k // 2, bias=False)
        bn = nn.BatchNorm2d(c_out, eps=cnn._BN_EPS)
        conv.weight.data = W[f"{name}.weight"]
        for a in ("weight", "bias", "running_mean", "running_var"):
            getattr(bn, a).data = W[f"{name}.bn.{a}"]
        return nn.Sequential(conv, bn)

    x = torch.randn(6, 1, 24, 32, generator=g)
    h, c_in = x, 1
    with torch.no_grad():
        for s, c in enumerate(channels):
            if block == "plain":
                h = torch.relu(conv_bn(f"s{s}.conv0", c_in, c, 3).eval()(h))
            else:
                branch = nn.Sequential(conv_bn(f"s{s}.conv0", c_in, c, 3), nn.ReLU(),
                                       conv_bn(f"s{s}.conv1", c, c, 3)).eval()
                h = torch.relu(branch(h) + conv_bn(f"s{s}.proj", c_in, c, 1).eval()(h))
            h = nn.MaxPool2d(2)(h)
            c_in = c
        fc = nn.Linear(c_in, 4)
        fc.weight.data, fc.bias.data = W["fc.weight"], W["fc.bias"]
        expected = fc(nn.AdaptiveAvgPool2d(1)(h).flatten(1))
        got = cnn._forward(torch, W, x, block)
    np.testing.assert_allclose(got.numpy(), expected.numpy(), rtol=1e-5, atol=1e-5)


def test_augmentation_is_flip_and_a_shift_with_the_border_repeated(torch):
    from tinyplaces.recognition import cnn

    g = torch.Generator().manual_seed(0)
    x = torch.rand(64, 24, 32, generator=g)
    flipped = cnn._augment(torch, x, g, flip=True, shift=0, brightness=0, contrast=0)
    same = [bool(torch.equal(a, b)) for a, b in zip(flipped, x, strict=True)]
    mirrored = [bool(torch.equal(a, b.flip(1))) for a, b in zip(flipped, x, strict=True)]
    assert all(s or m for s, m in zip(same, mirrored, strict=True))
    assert 10 < sum(mirrored) < 54
    shifted = cnn._augment(torch, x, g, flip=False, shift=2, brightness=0, contrast=0)
    padded = torch.nn.functional.pad(x[:, None], (2, 2, 2, 2), mode="replicate")[:, 0]
    for a, b in zip(shifted, padded, strict=True):   # each one crop of the padded image
        crops = [(dy, dx) for dy in range(5) for dx in range(5)
                 if torch.equal(a, b[dy:dy + 24, dx:dx + 32])]
        assert crops
    jittered = cnn._augment(torch, x, g, flip=False, shift=0, brightness=0.1, contrast=0.2)
    centred, jittered_centred = (v - v.mean((1, 2), keepdim=True) for v in (x, jittered))
    c = jittered_centred.std((1, 2)) / centred.std((1, 2))        # contrast factor
    torch.testing.assert_close(jittered_centred, c[:, None, None] * centred)
    assert float(c.min()) >= 0.8 - 1e-5 and float(c.max()) <= 1.2 + 1e-5
    b = jittered.mean((1, 2)) - x.mean((1, 2))                     # brightness offset
    assert float(b.abs().max()) <= 0.1 + 1e-5 and float(b.std()) > 0.01


def test_one_cycle_warms_up_then_anneals_to_zero():
    from tinyplaces.recognition.cnn import _one_cycle

    f = [_one_cycle(s, 100) for s in range(100)]
    assert f[0] == pytest.approx(1 / 15) and f[14] == pytest.approx(1.0)
    assert f[15] == pytest.approx(1.0) and f[99] < 1e-3
    assert all(a >= b for a, b in zip(f[15:], f[16:], strict=False))


# -- fitting ----------------------------------------------------------------------------


def test_learns_and_gives_probabilities(torch):
    X, y = stripes()
    cnn = TinyCNN(**{**FAST, "block": "residual"}).fit(X, y)
    P = cnn.predict_proba(X)
    assert P.shape == (len(X), 3) and P.dtype == np.float32
    np.testing.assert_allclose(P.sum(axis=1), 1, rtol=1e-5)
    assert cnn.classes_.tolist() == ["CR", "KT", "PA"]
    assert cnn.score(X, y) > 0.9
    np.testing.assert_array_equal(cnn.predict(X.reshape(len(X), -1)), cnn.predict(X))
    np.testing.assert_allclose(np.exp(cnn.decision_function(X)), P, rtol=1e-5)


def test_same_seed_same_model_other_seed_another(torch, fitted):
    cnn, X, y = fitted
    again = TinyCNN(**FAST).fit(X, y)
    other = TinyCNN(**{**FAST, "random_state": 1}).fit(X, y)
    (w,), (w_again,), (w_other,) = cnn.weights_, again.weights_, other.weights_
    assert sorted(w_again) == sorted(w)
    for k, v in w.items():
        np.testing.assert_array_equal(w_again[k], v, err_msg=k)
    assert not np.array_equal(w_other["fc.weight"], w["fc.weight"])
    np.testing.assert_array_equal(again.predict_proba(X), cnn.predict_proba(X))


def test_early_stopping_keeps_the_best_epoch(torch):
    X, y = stripes(30)
    cnn = TinyCNN(**{**FAST, "n_epochs": 12, "n_iter_no_change": 2,
                     "validation_fraction": 0.2}).fit(X, y)
    (scores,), (best,) = cnn.validation_scores_, cnn.best_epoch_
    assert len(scores) == cnn.n_iter_ == len(cnn.loss_curve_[0])
    assert best == int(np.argmax(scores)) + 1
    assert cnn.n_iter_ == 12 or cnn.n_iter_ - best == 2
    assert cnn.n_validation_ == 18   # the last 6 of each room's 30 frames
    # the weights kept are the best epoch's: they score what that epoch scored
    held = held_out_rows(y, None, 0.2)
    assert cnn.score(X[held], y[held]) == pytest.approx(max(scores))
    plain = TinyCNN(**{**FAST, "validation_fraction": 0.0}).fit(X, y)
    assert plain.validation_scores_ == [[]] and plain.best_epoch_ == [8] == [plain.n_iter_]


def test_an_ensemble_averages_its_members(torch, fitted):
    cnn, X, y = fitted
    two = TinyCNN(**FAST, n_members=2).fit(X, y)
    assert len(two.weights_) == 2 and len(two.best_epoch_) == 2
    assert two.n_iter_ == sum(len(c) for c in two.loss_curve_)
    # the first member is drawn from the same seed as a single network's
    np.testing.assert_array_equal(two.weights_[0]["fc.weight"], cnn.weights_[0]["fc.weight"])
    singles = []
    for w in two.weights_:
        one = copy.deepcopy(two)
        one.weights_ = [w]                               # a network of one member
        singles.append(one.predict_proba(X))
    np.testing.assert_allclose(two.predict_proba(X), np.mean(singles, axis=0), rtol=1e-5,
                               atol=1e-6)


@pytest.mark.filterwarnings("ignore:training_precision='bfloat16' on a CPU without")
def test_dataset_normalisation_jitter_and_bfloat16_training(torch):
    X, y = stripes()
    cnn = TinyCNN(**FAST, input_normalization="dataset", brightness=0.1,
                  contrast=0.2, flip_test=False, training_precision="bfloat16").fit(X, y)
    assert cnn.score(X, y) > 0.9
    assert cnn.input_mean_ == pytest.approx(float(X[np.setdiff1d(
        np.arange(len(X)), held_out_rows(y, None, 0.1))].mean()), rel=1e-5)
    assert cnn.predict_proba((X * 255).astype(np.uint8)).shape == (len(X), 3)


@pytest.mark.parametrize("bf16", [False, True])
def test_bfloat16_training_on_a_cpu_without_its_instructions_warns(torch, monkeypatch, bf16):
    """As the RBMs' backend does: emulated bfloat16 trains the CNN 13x slower or more
    (two epochs, an AVX2 CPU); the warning names the caller's line."""
    import warnings

    from tinyplaces.rbm import _backend

    monkeypatch.setattr(torch.cpu, "get_capabilities",
                        lambda: {"architecture": "x86_64", "avx512_bf16": bf16})
    monkeypatch.setitem(_backend._warned, "bfloat16", False)
    X, y = stripes()
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        TinyCNN(**FAST, training_precision="bfloat16").fit(X, y)
        TinyCNN(**FAST).fit(X, y)
    ours = [w for w in seen if "bfloat16 instructions" in str(w.message)]
    assert len(ours) == (0 if bf16 else 1)
    if ours:
        assert ours[0].filename == __file__


def test_save_load_round_trip_without_pickle(fitted, tmp_path):
    cnn, X, _ = fitted
    path = save(cnn, tmp_path / "cnn.safetensors")
    back = load(path)
    assert type(back) is TinyCNN and back.get_params() == cnn.get_params()
    np.testing.assert_array_equal(back.predict_proba(X), cnn.predict_proba(X))
    assert b"pickle" not in path.read_bytes()[:200] and path.read_bytes()[8:9] == b"{"


def test_errors_name_the_problem(torch):
    X, y = stripes(4)
    with pytest.raises(InputError, match="'channels' parameter of TinyCNN"):
        TinyCNN(channels=(2, 2, 2, 2)).fit(X, y)
    with pytest.raises(InputError, match="shape \\(n, 24, 32\\)"):
        TinyCNN(**FAST).fit(X[:, :10], y)
    with pytest.raises(InputError, match="at least 2 rooms"):
        TinyCNN(**FAST).fit(X, ["CR"] * len(X))
    with pytest.raises(InputError, match="one label per image"):
        TinyCNN(**FAST).fit(X, y[:-1])
    with pytest.raises(InputError, match="'dropout' parameter"):
        TinyCNN(dropout=1.0).fit(X, y)


def test_without_torch_one_line_error_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "torch", None)   # import torch raises ImportError
    X, y = stripes(4)
    with pytest.raises(InputError, match=r"pip install 'tinyplaces\[torch\]'") as err:
        TinyCNN().fit(X, y)
    assert "\n" not in str(err.value)

    def learned(*args, **kwargs):
        raise AssertionError("the novelty model was learned before torch was looked for")

    # at once: a recognizer of the CNN first learns its novelty model's DBNs (minutes)
    monkeypatch.setattr(PlaceRecognizer, "_fit_alphabet", learned)
    for call in (lambda rec: rec.fit(X, y), lambda rec: rec.fit_features(X)):
        for rec in (PlaceRecognizer(features="cnn"), PlaceRecognizer(backend="torch")):
            with pytest.raises(InputError, match=r"tinyplaces\[torch\]"):
                call(rec)


# -- the recognizer ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def recognizer(torch):
    X, y = stripes()
    rec = PlaceRecognizer(features="cnn", cnn_params={k: v for k, v in FAST.items()
                                                      if k != "random_state"},
                          random_state=0)
    return rec.fit(X, y, lengths=[36, 36]), X, y


def test_recognizer_with_cnn_features(recognizer, tmp_path):
    rec, X, y = recognizer
    head = rec.pipeline_.named_steps["head"]
    assert isinstance(head, TinyCNN) and [n for n, _ in rec.pipeline_.steps] == ["tiny",
                                                                                 "head"]
    assert head.random_state == 0 and head.channels == (4, 8)
    np.testing.assert_array_equal(rec.predict_proba(X), head.predict_proba(X))
    assert rec.transform(X).shape == (len(X), 768)
    assert rec.score(X, y) > 0.9
    P = rec.predict_proba(X)
    low = P.max(1) < 0.9
    pred = rec.predict(X, threshold=0.9)
    assert (pred[low] == "unknown").all() and (pred[~low] != "unknown").all()
    np.testing.assert_allclose(rec.predict_sequence_proba(X, [36, 36]),
                               rec.hmm_.predict_proba(P, [36, 36]))
    assert rec.predict(X, temporal=True, lengths=[36, 36]).shape == y.shape
    back = load(save(rec, tmp_path / "rec.safetensors"))
    np.testing.assert_array_equal(back.predict_proba(X), P)
    np.testing.assert_array_equal(back.hmm_.transmat_, rec.hmm_.transmat_)


def test_a_cnn_model_trained_on_a_gpu_loads_where_there_is_none(recognizer, torch,
                                                                 tmp_path):
    """load's probe ran the network, so a model trained with --device cuda was refused
    on a robot without CUDA (as a file 'written by other code'); the CNN is not probed,
    and predict names the device it lacks."""
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA: the model would run")
    import copy

    rec = copy.deepcopy(recognizer[0])
    rec.pipeline_.named_steps["head"].set_params(device="cuda")
    back = load(save(rec, tmp_path / "gpu.safetensors"))
    assert back.pipeline_.named_steps["head"].device == "cuda"
    with pytest.raises(InputError, match="cuda"):
        back.predict_proba(recognizer[1][:2])
    # its novelty model (NumPy's) is still probed: a bank of the wrong width is refused
    from tinyplaces.recognition.novelty import CodeNeighbours

    rec.novelty_neighbours_ = CodeNeighbours().fit(np.random.default_rng(0).random((20, 3)))
    with pytest.raises(ValueError, match="cannot recognize a frame"):
        load(save(rec, tmp_path / "bank.safetensors"))


def test_online_loop_with_a_cnn_model(recognizer):
    """One frame at a time, as on the robot: the same posteriors as the offline filter."""
    rec, X, _ = recognizer
    rec.hmm_.reset()
    online = np.array([rec.hmm_.update(rec.predict_proba(x[None])[0]) for x in X[:36]])
    np.testing.assert_allclose(online, rec.predict_sequence_proba(X[:36]), rtol=1e-5,
                               atol=1e-6)


def test_recognizer_passes_its_runs_to_the_held_out_split(recognizer):
    rec, X, y = recognizer
    # 36 + 36 frames: CR x24 + KT x12 | KT x12 + PA x24 -> 2 + 1 | 1 + 2 held out
    assert rec.pipeline_.named_steps["head"].n_validation_ == 6


def test_cnn_needs_the_softmax_head():
    X, y = stripes(4)
    with pytest.raises(InputError, match="features='cnn' needs head='softmax'"):
        PlaceRecognizer(features="cnn", head="svm").fit(X, y)


def test_the_online_recognizer_runs_a_cnn_model(recognizer):
    """The node's logic (OnlineRecognizer: one frame at a time, decoded to a tiny image,
    filtered) gives a CNN model's offline temporal posteriors."""
    from tinyplaces.recognition.online import OnlineRecognizer

    rec, X, _ = recognizer
    frames = (X[:36] * 255).round().astype(np.uint8)          # (36, 24, 32) camera arrays
    online = OnlineRecognizer(rec)
    got = np.stack([online.step(f).posterior for f in frames])
    np.testing.assert_allclose(got, rec.predict_sequence_proba(frames), rtol=0, atol=1e-5)
