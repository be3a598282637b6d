"""ONNX export: ONNX Runtime gives predict_proba's probabilities within 1e-5, and
novelty_score's statistics, scores and novel frames."""

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from tinyplaces import PlaceRecognizer
from tinyplaces.exceptions import InputError

ort = pytest.importorskip("onnxruntime", reason="the onnx extra is not installed")
pytest.importorskip("onnx", reason="the onnx extra is not installed")

from tinyplaces.export import to_onnx  # noqa: E402
from tinyplaces.recognition.recognizer import default_dbn_params  # noqa: E402

PHOTOS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "places365-rooms"


def _rooms_tiny(n_per_room=40, seed=0):
    """Tiny images of distinct rooms (smooth random scenes), (n, 768) float32 in [0, 1]."""
    rng = np.random.default_rng(seed)
    protos = rng.random((3, 6, 8))
    X, y = [], []
    for k, proto in enumerate(protos):
        big = np.kron(proto, np.ones((4, 4)))                     # (24, 32)
        X.append(np.clip(big + 0.1 * rng.standard_normal((n_per_room, 24, 32)), 0, 1))
        y += [f"R{k}"] * n_per_room
    return np.concatenate(X).reshape(-1, 768).astype(np.float32), np.array(y)


# Agreement is limited by the conditioning of the model, not by the graph: float32
# rounding of the DBN's top layer (one ulp, 6e-8 near 0.5) differs between NumPy's and
# ONNX Runtime's products, and the standardisation before the softmax divides it by the
# features' spread. With unit-variance whitening the top-layer features spread by ~0.1
# and the two agree within 1e-6; with the paper's ZCA (epsilon 0.01, no rescaling) a
# briefly trained DBN's top layer spreads by only ~3e-4 and the same rounding shows as
# ~2e-5 in the probabilities (measured: 1.2e-5 to 2.3e-5, with the head in float32;
# since the twelfth session the head is float64, as in predict_proba, and these models
# agree within 1e-5 here; the tolerance stays for other BLAS kernels).
TOL = 1e-5
TOL_ILL_CONDITIONED = 5e-5


def _run(model, X):
    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    return sess.run(["probabilities"], {"tiny": X})[0]


UNIT = {"epsilon": 0.01, "unit_variance": True}


@pytest.mark.parametrize("kw, tol", [
    # the recommended DBN: the head reads both layers' codes (a Concat in the graph)
    ({"features": "dbn", "hidden_layer_sizes": (32, 16), "whitening_params": UNIT}, TOL),
    ({"features": "dbn", "hidden_layer_sizes": (24,), "whitening_params": UNIT,
      "dbn_params": {"layer_params": [{"learn_sigma": True}]}}, TOL),  # 1/sigma folded in
    ({"features": "dbn", "hidden_layer_sizes": (32, 16), "whitening_params": UNIT,
      "dbn_params": {**default_dbn_params(2), "output": "top"}}, TOL),   # the top alone
    ({"features": "pixels"}, TOL),
    ({"features": "dbn", "hidden_layer_sizes": (32, 16)}, TOL_ILL_CONDITIONED),
])
def test_onnx_runtime_matches_predict_proba(kw, tol):
    X, y = _rooms_tiny()
    rec = PlaceRecognizer(n_iter=3, random_state=0, **kw).fit(X, y)
    model = to_onnx(rec)
    np.testing.assert_allclose(_run(model, X), rec.predict_proba(X), atol=tol, rtol=0)
    meta = {p.key: p.value for p in model.metadata_props}
    assert json.loads(meta["classes"]) == rec.classes_.tolist()
    assert float(meta["threshold"]) == rec.threshold


def _novelty_run(model, X):
    """ONNX Runtime's probabilities, novelty statistics (an inner tensor, read as an extra
    output), scores and novel flags of ``X``."""
    from onnx import TensorProto, helper

    m = type(model)()
    m.CopyFrom(model)
    m.graph.output.append(helper.make_tensor_value_info("novelty_statistics",
                                                        TensorProto.DOUBLE, ["n", None]))
    sess = ort.InferenceSession(m.SerializeToString(), providers=["CPUExecutionProvider"])
    return sess.run(["probabilities", "novelty_statistics", "novelty", "novel"], {"tiny": X})


def _probe_frames(X):
    """Normal frames and every camera fault of the suite, (n, 768) float32."""
    from tinyplaces.experiments.faults import camera_faults

    faults = camera_faults(X.reshape(-1, 24, 32), max_frames=12)
    return np.concatenate([X] + [F.reshape(-1, 768) for F in faults.values()]).astype(
        np.float32)


def _statistics_scale(rec, S):
    """Per statistic, the scale a difference is measured in: the detector's (its
    distance from the median to the reference quantile, on the side(s) it counts)."""
    det = rec.novelty_
    scale = np.minimum(det.scale_high_, det.scale_low_)
    return np.where(np.isfinite(scale), scale, np.abs(S).max(axis=0) + 1)


def _assert_novelty_matches(rec, model, X, tol=1e-4):
    """The graph's statistics, scores and decisions are tinyplaces': each statistic
    within ``tol`` of the detector's scale of it (or of its size), each score within
    ``tol``, and the same
    novel frames but for scores within ``tol`` of the cut."""
    from tinyplaces.recognition.novelty import STATISTICS

    P, S, score, novel = _novelty_run(model, X)
    S_ref = rec._novelty_statistics(rec.tiny_images(X))     # (n, 11)
    assert S.shape == (len(X), len(rec.novelty_.center_))   # those the detector reads
    S_ref = S_ref[:, :S.shape[1]]
    # the neighbour distance sqrt(2 - 2 u.b) of a training frame's own code is the root
    # of one float32 ulp of the similarity (5e-4), whoever computes it: compare squares
    k = list(STATISTICS).index("neighbour")
    S, S_ref = S.copy(), S_ref.copy()
    S[:, k], S_ref[:, k] = S[:, k] ** 2, S_ref[:, k] ** 2
    # relative to its scale, or to its size where it is larger (a white frame's free
    # energy is 1e3 x its scale, and float32 sums of 768 terms are good to ~1e-6 of it)
    err = np.abs(S - S_ref) / np.maximum(_statistics_scale(rec, S_ref), np.abs(S_ref))
    assert err.max() <= tol, dict(zip(STATISTICS, err.max(axis=0).round(8).tolist(), strict=False))
    ref = rec.novelty_score(X)
    np.testing.assert_allclose(score, ref, atol=tol, rtol=tol)
    tau = rec.novelty_threshold_
    clear = np.abs(ref - tau) > tol
    np.testing.assert_array_equal(novel[clear], rec.is_novel(X)[clear])
    assert novel.any() and not novel.all()                 # both decisions are exercised
    np.testing.assert_allclose(P, rec.predict_proba(X), atol=TOL_ILL_CONDITIONED, rtol=0)
    meta = {p.key: p.value for p in model.metadata_props}
    assert float(meta["novelty_threshold"]) == tau
    assert meta["novelty_label"] == rec.novelty_label


@pytest.mark.parametrize("kw", [
    # the novelty model shares the classifier's whitening and first layer (one product)
    {"hidden_layer_sizes": (32, 16), "whitening_params": UNIT},
    {"hidden_layer_sizes": (24,), "whitening_params": UNIT,          # 1/sigma, one layer
     "dbn_params": {"layer_params": [{"learn_sigma": True}]}},
    {"features": "pixels"},                     # a DBN of the novelty model's own
    {"hidden_layer_sizes": (32, 16)},           # the paper's whitening
])
def test_onnx_novelty_matches_novelty_score(kw):
    X, y = _rooms_tiny()
    rec = PlaceRecognizer(n_iter=3, random_state=0, **kw).fit(X, y)
    _assert_novelty_matches(rec, to_onnx(rec), _probe_frames(X))


def test_onnx_novelty_of_a_fine_tuned_recognizer():
    """Fine-tuned, the classifier's DBN is not the novelty model's (``novelty_dbn_``):
    the graph codes the frames with both."""
    X, y = _rooms_tiny(n_per_room=400)
    rec = PlaceRecognizer(hidden_layer_sizes=(32, 16), n_iter=3, random_state=0,
                          whitening_params=UNIT, fine_tune=True,
                          fine_tune_params={"max_epochs": 2}).fit(X, y)
    assert rec.fine_tuned_ and not rec._novelty_shares_dbn()
    # briefly trained, this generative DBN's top codes spread by only 7e-4 to 1e-3 per
    # unit, which the code bank's standardisation divides by: one float32 ulp of the
    # codes moves the squared neighbour distance by 3.6e-4 of its scale (measured), and
    # the graph's float32 products differ from NumPy's by about that
    _assert_novelty_matches(rec, to_onnx(rec), _probe_frames(X[::10]), tol=1e-3)


def _first_statistics(det, k):
    """``det`` as saved before the statistics after the ``k``-th existed."""
    for attr in ("center_", "scale_high_", "scale_low_"):
        setattr(det, attr, getattr(det, attr)[:k])
    return det


def test_onnx_novelty_of_older_and_partial_models():
    """Detectors and networks of earlier versions score as they did: the max rule
    (``below_cut="max"``), the orientation network's linear read-out and its one strip
    of the whole frame, fewer statistics (the first ten), a subset of the statistics,
    and no orientation network or code bank (their columns 0)."""
    from tinyplaces.recognition.novelty import NoveltyDetector, OrientationMLP

    X, y = _rooms_tiny()
    F = _probe_frames(X)
    base = PlaceRecognizer(hidden_layer_sizes=(32, 16), n_iter=3, random_state=0,
                           whitening_params=UNIT).fit(X, y)
    # the detectors fitted on frames the models did not learn from (the code bank holds
    # the training frames' own codes: on them the neighbour distance is 0)
    held = np.clip(X + 0.1 * np.random.default_rng(1).standard_normal(X.shape), 0, 1)
    held = held.astype(np.float32)
    S = base._novelty_statistics(held)
    variants = {
        "max": {"novelty_": NoveltyDetector(below_cut="max").fit(S)},
        "all": {"novelty_": NoveltyDetector(below_cut="all").fit(S)},
        "ten statistics": {"novelty_": _first_statistics(NoveltyDetector().fit(S), 10)},
        "a subset": {"novelty_": NoveltyDetector(
            statistics=["free_energy", "mean", "darkest"]).fit(S)},
        "one strip": {"novelty_orientation_": OrientationMLP(
            strip_width=32, max_iter=20, random_state=0).fit(X)},
        "linear read-out": {"novelty_orientation_":
                            np.random.default_rng(0).standard_normal(32)},
        "no orientation, no bank": {"novelty_orientation_": None,
                                    "novelty_neighbours_": None},
    }
    for name, attrs in variants.items():
        rec = copy.deepcopy(base)
        for attr, value in attrs.items():
            setattr(rec, attr, value)
        if "novelty_" not in attrs:                 # a detector of these statistics
            rec.novelty_ = NoveltyDetector().fit(rec._novelty_statistics(held))
        try:
            _assert_novelty_matches(rec, to_onnx(rec), F)
        except AssertionError as exc:
            raise AssertionError(f"{name}: {exc}") from exc


def test_a_dead_unit_keeps_its_probabilities():
    """A DBN unit off on every training frame (sigmoid of -21 and below: 1e-10) that the
    feature scaler divides by its spread of 1e-10: the graph's logistic is exact to
    float32 rounding there (ONNX Runtime's Sigmoid gives 0 from -18 down, and moved
    these probabilities by 0.06)."""
    X, y = _rooms_tiny()
    rec = PlaceRecognizer(n_iter=3, random_state=0, hidden_layer_sizes=(32, 16),
                          whitening_params=UNIT).fit_features(X)
    first = rec.pipeline_.named_steps["dbn"].layers_[0]
    x = rec._whiten(X) @ first.components_.T + first.intercept_hidden_
    c = first.intercept_hidden_.copy()
    c[0] -= 21 + x[:, 0].max()                              # unit 0: below -21 on all
    first.intercept_hidden_ = c
    dbn = rec.pipeline_.named_steps["dbn"]
    rec.pipeline_.named_steps["scale"].fit(dbn.transform(rec._whiten(X)))
    rec.fit_head(X, y)
    assert rec.pipeline_.named_steps["scale"].scale_.min() < 1e-8
    np.testing.assert_allclose(_run(to_onnx(rec), X), rec.predict_proba(X), atol=TOL, rtol=0)


def test_onnx_novelty_at_its_edges():
    """A pixel exactly at the clipping level counts as clipped; a frame scoring exactly
    at the cut is not novel (above it is); an infinite cut scores by the most unusual
    statistic, as tinyplaces does."""
    from tinyplaces.recognition.novelty import _CLIPPED, STATISTICS

    X, y = _rooms_tiny()
    rec = PlaceRecognizer(hidden_layer_sizes=(32, 16), n_iter=3, random_state=0,
                          whitening_params=UNIT).fit(X, y)
    frames = X[[0, 0, 2, 3]].copy()            # the first two: one frame, two edges
    frames[0, :100] = np.float32(_CLIPPED)                    # at the level: clipped
    frames[1, :100] = np.nextafter(np.float32(_CLIPPED), np.float32(0))   # just under
    k = list(STATISTICS).index("clipped")
    _, S, _, _ = _novelty_run(to_onnx(rec), frames)
    S_ref = rec._novelty_statistics(frames)
    np.testing.assert_allclose(S[:, k], S_ref[:, k], rtol=1e-6)
    assert S[0, k] - S[1, k] == pytest.approx(100 / 768, rel=1e-5)
    # a cut exactly at a frame's most unusual z (its score when above the cut): not
    # novel, the squashed sum under it; one ulp lower: novel. Each implementation at
    # its own top (they may differ in the last bits)
    det = rec.novelty_
    rec.novelty_threshold_ = -1.0                          # every frame above the cut
    top = det._z(S_ref).max(axis=1)
    _, _, onnx_top, _ = _novelty_run(to_onnx(rec), frames)
    np.testing.assert_allclose(onnx_top, top, rtol=1e-4)
    for cut, novel_at in ((top[2], False), (np.nextafter(top[2], -np.inf), True)):
        rec.novelty_threshold_ = cut
        assert rec.is_novel(frames)[2] == novel_at
    for cut, novel_at in ((onnx_top[2], False), (np.nextafter(onnx_top[2], -np.inf), True)):
        rec.novelty_threshold_ = cut
        _, _, onnx_score, novel = _novelty_run(to_onnx(rec), frames)
        assert novel[2] == novel_at
        assert (onnx_score[2] < cut) if not novel_at else (onnx_score[2] == onnx_top[2])
    # an older detector ranks by the max alone: a score exactly at the cut, not novel
    below, det.below_cut_ = det.below_cut_, "max"
    rec.novelty_threshold_ = top[2]
    assert rec.novelty_score(frames)[2] == top[2] and not rec.is_novel(frames)[2]
    rec.novelty_threshold_ = onnx_top[2]
    _, _, onnx_score, novel = _novelty_run(to_onnx(rec), frames)
    assert onnx_score[2] == onnx_top[2] and not novel[2]
    det.below_cut_ = below
    for cut in (np.inf, -np.inf):
        rec.novelty_threshold_ = cut
        _, _, onnx_score, novel = _novelty_run(to_onnx(rec), frames)
        np.testing.assert_allclose(onnx_score, rec.novelty_score(frames), rtol=1e-4)
        np.testing.assert_array_equal(novel, rec.is_novel(frames))


def test_onnx_without_novelty():
    X, y = _rooms_tiny()
    rec = PlaceRecognizer(hidden_layer_sizes=(16,), n_iter=2, random_state=0,
                          whitening_params=UNIT).fit(X, y)
    model = to_onnx(rec, novelty=False)
    assert [o.name for o in model.graph.output] == ["probabilities"]
    assert "novelty_threshold" not in {p.key for p in model.metadata_props}
    rec.novelty_ = None
    assert [o.name for o in to_onnx(rec).graph.output] == ["probabilities"]


def test_two_rooms_give_two_columns():
    X, y = _rooms_tiny()
    keep = y != "R2"
    rec = PlaceRecognizer(hidden_layer_sizes=(16, 8), n_iter=2, random_state=0,
                          whitening_params=UNIT).fit(X[keep], y[keep])
    P = _run(to_onnx(rec), X[keep])
    assert P.shape == (keep.sum(), 2)
    np.testing.assert_allclose(P, rec.predict_proba(X[keep]), atol=TOL, rtol=0)


@pytest.mark.skipif(not (PHOTOS / "train").is_dir(), reason="../shared/data (real photographs) "
                    "is not beside the checkout")
def test_onnx_on_real_photographs():
    from tinyplaces.datasets import load_image_folder
    from tinyplaces.preprocessing import TinyImages

    index = load_image_folder(PHOTOS / "train")
    rows = np.linspace(0, len(index) - 1, 1000).round().astype(int)
    index = index[rows]
    X = TinyImages(n_jobs=1).transform(index)                       # real tiny images
    # 1,000 frames: fine-tuned, as the default recognizer is (3 epochs at most, for time)
    rec = PlaceRecognizer(n_iter=20, random_state=0, whitening_params=UNIT,
                          fine_tune_params={"max_epochs": 3}).fit(X, index["label"])
    assert rec.fine_tuned_
    model = to_onnx(rec)
    np.testing.assert_allclose(_run(model, X), rec.predict_proba(X), atol=TOL, rtol=0)
    # the novelty model on real frames and their camera faults (its own generative DBN)
    _assert_novelty_matches(rec, model, _probe_frames(X[::10]))


def test_what_cannot_be_exported_says_why(tmp_path):
    from sklearn.exceptions import NotFittedError

    X, y = _rooms_tiny()
    with pytest.raises(NotFittedError):
        to_onnx(PlaceRecognizer())
    svm = PlaceRecognizer(head="svm", hidden_layer_sizes=(8,), n_iter=1, random_state=0)
    with pytest.raises(InputError, match="softmax head"):
        to_onnx(svm.fit(X, y))
    rec = PlaceRecognizer(features="pixels").fit(X, y)
    with pytest.raises(InputError, match="is a folder"):
        to_onnx(rec, tmp_path)
    with pytest.raises(InputError, match="does not exist"):
        to_onnx(rec, tmp_path / "nowhere" / "m.onnx")
    to_onnx(rec, tmp_path / "m.onnx")
    assert [p.name for p in tmp_path.iterdir()] == ["m.onnx"]      # no temporary left


def test_export_command(tmp_path):
    from typer.testing import CliRunner

    from tinyplaces import save
    from tinyplaces.cli import app

    X, y = _rooms_tiny()
    rec = PlaceRecognizer(features="pixels").fit(X, y)
    save(rec, tmp_path / "m.tp")
    result = CliRunner().invoke(app, ["export", str(tmp_path / "m.tp"), "-o",
                                      str(tmp_path / "m.onnx")])
    assert result.exit_code == 0, result.output
    assert rec.novelty_ is not None
    lines = result.output.splitlines()
    assert lines[1].startswith("and outputs 'novelty' (n,) float64, the novelty score, and "
                               "'novel' (n,) bool, score > ")
    # the filter of the sequence is in the metadata, and the export says so
    assert rec.hmm_ is not None
    assert lines[2:] == ["The HMM filter of the image sequence holds a state from frame to "
                         "frame, which a graph does not: it travels in the metadata 'hmm' "
                         "(JSON), for the few lines of its forward step in the README."]
    sess = ort.InferenceSession(str(tmp_path / "m.onnx"), providers=["CPUExecutionProvider"])
    P, score, novel = sess.run(None, {"tiny": X[:5]})
    np.testing.assert_allclose(P, rec.predict_proba(X[:5]), atol=TOL, rtol=0)
    np.testing.assert_allclose(score, rec.novelty_score(X[:5]), rtol=1e-4, atol=1e-4)
    sess_meta = sess.get_modelmeta().custom_metadata_map
    meta = json.loads(sess_meta["hmm"])
    np.testing.assert_array_equal(meta["transmat"], rec.hmm_.transmat_)
    np.testing.assert_array_equal(meta["startprob"], rec.hmm_.startprob_)
    assert float(sess_meta["novelty_threshold"]) == rec.novelty_threshold_
    rec.hmm_ = None                                       # no filter: no such line
    save(rec, tmp_path / "m.tp")
    result = CliRunner().invoke(app, ["export", str(tmp_path / "m.tp"), "-o",
                                      str(tmp_path / "m.onnx")])
    assert result.exit_code == 0 and len(result.output.splitlines()) == 2, result.output
    result = CliRunner().invoke(app, ["export", str(tmp_path / "none.tp"), "-o",
                                      str(tmp_path / "x.onnx")])
    assert result.exit_code == 1 and result.output.startswith("error:")


def _readme_snippet(marker="onnx-snippet"):
    """The Python block of README.md that follows the ``marker`` comment."""
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    after = text.split(f"<!-- {marker}:", 1)[1]
    return after.split("```python\n", 1)[1].split("```", 1)[0]


def test_readme_hmm_snippet_filters_as_the_recognizer_does(tmp_path, monkeypatch):
    """The README's forward step over the metadata's HMM gives HMMFilter.update's
    posteriors and the online decisions, a covered lens mid-run (novel: no evidence)
    among the frames."""
    from PIL import Image

    from tinyplaces.recognition import decide

    X, y = _rooms_tiny()
    rec = PlaceRecognizer(hidden_layer_sizes=(32, 16), n_iter=5, random_state=0,
                          whitening_params=UNIT).fit(X, y)
    assert rec.hmm_ is not None
    to_onnx(rec, tmp_path / "places.onnx")
    monkeypatch.chdir(tmp_path)
    first, step = _readme_snippet(), _readme_snippet("onnx-hmm-snippet")
    again = "posterior = " + step.split("\nposterior = ", 1)[1]    # a frame after the first
    run = [X[3], X[5], X[50], X[51], np.zeros(768), X[52], X[90], X[91], X[92]]
    namespace, places, want = {}, [], []
    rec.hmm_.reset()
    for k, frame in enumerate(run):
        scene = np.kron(frame.reshape(24, 32), np.ones((20, 20)))  # 640 x 480
        Image.fromarray((scene * 255).astype(np.uint8)).convert("RGB").save(
            "frame.jpeg", quality=95)
        exec(compile(first, "README.md", "exec"), namespace)  # noqa: S102
        exec(compile(step if k == 0 else again, "README.md", "exec"), namespace)  # noqa: S102
        tiny = namespace["tiny_image"]("frame.jpeg")
        P, novel = rec.proba_and_novelty(tiny)
        posterior = rec.hmm_.update(P[0], novel=novel[0])
        np.testing.assert_allclose(namespace["posterior"], posterior, atol=1e-5, rtol=0)
        places.append(namespace["place"])
        want.append("novel" if novel[0] else decide(posterior[None], rec.classes_)[0])
    assert places == want
    assert places[4] == "novel" and set(places) - {"novel", "unknown"}    # and rooms


@pytest.mark.parametrize("size", [(640, 480), (500, 375), (600, 400), (300, 420)])
def test_readme_robot_snippet_gives_the_recognizers_decision(tmp_path, monkeypatch, size):
    """The README's few lines (NumPy, Pillow, ONNX Runtime only) make tinyplaces' tiny
    image of the full decode within one gray level from a JPEG of any shape (and of the
    reduced-scale decode where its cells fall on JPEG blocks, as at 640x480), and give
    the recognizer's probabilities and decision on it."""
    from PIL import Image

    from tinyplaces.preprocessing.tiny import tiny_image

    X, y = _rooms_tiny()
    rec = PlaceRecognizer(hidden_layer_sizes=(32, 16), n_iter=5, random_state=0,
                          whitening_params=UNIT).fit(X, y)
    to_onnx(rec, tmp_path / "places.onnx")
    w, h = size
    scene = np.kron(X[7].reshape(24, 32), np.ones((20, 20)))         # a room-0 scene
    scene = np.asarray(Image.fromarray((scene * 255).astype(np.uint8)).resize((w, h)))
    Image.fromarray(scene).convert("RGB").save(tmp_path / "frame.jpeg", quality=95)

    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(compile(_readme_snippet(), "README.md", "exec"), namespace)  # noqa: S102
    tiny = namespace["tiny_image"]("frame.jpeg")
    full = tiny_image(tmp_path / "frame.jpeg", fast=False).reshape(1, 768) / 255
    assert np.abs(tiny - full).max() <= 1 / 255 + 1e-6
    if size == (640, 480):
        fast = tiny_image(tmp_path / "frame.jpeg").reshape(1, 768) / 255
        assert np.abs(tiny - fast).max() <= 1 / 255 + 1e-6
    np.testing.assert_allclose(namespace["p"], rec.predict_proba(tiny)[0], atol=TOL, rtol=0)
    assert namespace["place"] == rec.predict(tiny, novelty=True)[0]
    np.testing.assert_allclose(namespace["score"], rec.novelty_score(tiny)[0], rtol=1e-4)
    # a covered lens: the snippet answers "novel", as tinyplaces does
    Image.new("RGB", size).save(tmp_path / "frame.jpeg", quality=95)
    namespace = {}
    exec(compile(_readme_snippet(), "README.md", "exec"), namespace)  # noqa: S102
    assert namespace["place"] == "novel" == rec.predict(namespace["tiny_image"](
        "frame.jpeg"), novelty=True)[0]
    assert namespace["rooms"] == list(rec.classes_)
