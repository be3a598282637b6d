"""train --features cnn, then evaluate and predict on the CNN model, through typer's runner."""

import json
import sys

import numpy as np
import pytest
from test_train import monkeypatch_session, tiny_world  # noqa: F401 (fixtures)
from typer.testing import CliRunner

from tinyplaces import load
from tinyplaces.cli import app

runner = CliRunner()
CNN = ["--features", "cnn", "--epochs", "3", "--seed", "0"]


@pytest.fixture(scope="module")
def cnn_model(tiny_world, tmp_path_factory, monkeypatch_session):  # noqa: F811
    pytest.importorskip("torch", reason="the CNN recognizer needs PyTorch")
    path = tmp_path_factory.mktemp("cnn") / "cnn.safetensors"
    result = runner.invoke(app, ["train", str(tiny_world), "-o", str(path), *CNN])
    assert result.exit_code == 0, result.output
    assert "saved" in result.output and "80 frames" in result.output
    return path


def test_train_saves_a_cnn_recognizer(cnn_model):
    from tinyplaces.recognition.cnn import TinyCNN

    rec = load(cnn_model)
    cnn = rec.pipeline_.named_steps["head"]
    assert rec.features == "cnn" and isinstance(cnn, TinyCNN)
    assert cnn.n_epochs == 3 and cnn.random_state == 0 and cnn.n_iter_ <= 3
    # the held-out tail of each room in each of the two runs (10 % of 40 frames a run)
    assert cnn.n_validation_ > 0


def test_evaluate_and_predict_a_cnn_model(cnn_model, tiny_world):  # noqa: F811
    result = runner.invoke(app, ["evaluate", str(cnn_model), str(tiny_world), "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    for key in ("no_threshold", "acceptance", "temporal", "temporal_acceptance"):
        assert 0.0 <= out[key] <= 1.0, key
    assert out["n_frames"] == 80
    result = runner.invoke(app, ["predict", str(cnn_model), str(tiny_world), "--format",
                                 "jsonl", "--temporal", "--threshold", "0.5"])
    assert result.exit_code == 0, result.output
    lines = [json.loads(x) for x in result.output.splitlines()]
    assert len(lines) == 80
    rec = load(cnn_model)
    cloudy = sorted((tiny_world / "saarbruecken" / "seq1_cloudy1").rglob("*.jpeg"))
    novel = rec.is_novel([str(f) for f in cloudy])   # no evidence to the filter
    H = rec.hmm_.predict_proba(rec.predict_proba([str(f) for f in cloudy]), novel=novel)
    first = np.array([list(line["probabilities"].values()) for line in lines[:40]])
    np.testing.assert_allclose(first, H, atol=1e-4)
    assert all((line["decision"] in ("unknown", "novel")) != line["accepted"]
               for line in lines)


def test_cnn_option_mistakes_are_one_line(tiny_world, tmp_path):  # noqa: F811
    out = str(tmp_path / "m.tp")
    for args, what in ((["--features", "cnn", "--head", "svm"], "--head softmax"),
                       (["--epochs", "3"], "needs --features cnn"),
                       (["--features", "cnn", "--epochs", "0"], "positive"),
                       (["--features", "rbm"], "--features must be")):
        result = runner.invoke(app, ["train", str(tiny_world), "-o", out, *args])
        assert result.exit_code == 1, (args, result.output)
        assert result.output.startswith("error:") and what in result.output, result.output
        assert result.output.count("\n") == 1


def test_cnn_without_torch_is_one_line(tiny_world, tmp_path, monkeypatch):  # noqa: F811
    from tinyplaces import tasks

    def decoded(*args, **kwargs):
        raise AssertionError("the frames were decoded before torch was looked for")

    monkeypatch.setitem(sys.modules, "torch", None)     # import torch raises ImportError
    monkeypatch.setattr(tasks, "load_tiny", decoded)    # said before any decoding
    result = runner.invoke(app, ["train", str(tiny_world), "-o", str(tmp_path / "m.tp"),
                                 *CNN])
    assert result.exit_code == 1
    assert result.output.strip() == ("error: The CNN recognizer needs PyTorch: pip install "
                                     "'tinyplaces[torch]'")
