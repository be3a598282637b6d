"""ONNX export: ONNX Runtime gives predict_proba's probabilities within 1e-5."""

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
# ~2e-5 in the probabilities (measured: 1.2e-5 to 2.3e-5).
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
    np.testing.assert_allclose(_run(to_onnx(rec), X), rec.predict_proba(X), atol=TOL, rtol=0)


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
    assert result.output.splitlines()[1].startswith("Not in the graph: the novelty model (a "
                                                    "frame unlike the training frames gets")
    sess = ort.InferenceSession(str(tmp_path / "m.onnx"), providers=["CPUExecutionProvider"])
    np.testing.assert_allclose(sess.run(None, {"tiny": X[:5]})[0], rec.predict_proba(X[:5]),
                               atol=TOL, rtol=0)
    result = CliRunner().invoke(app, ["export", str(tmp_path / "none.tp"), "-o",
                                      str(tmp_path / "x.onnx")])
    assert result.exit_code == 1 and result.output.startswith("error:")


def _readme_snippet():
    """The Python block of README.md that follows the ``onnx-snippet`` marker."""
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    after = text.split("<!-- onnx-snippet", 1)[1]
    return after.split("```python\n", 1)[1].split("```", 1)[0]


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
    assert namespace["place"] == rec.predict(tiny)[0]
    assert namespace["rooms"] == list(rec.classes_)
