"""tinyplaces train / evaluate / predict through typer's runner, on a tiny simulated world."""

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from tinyplaces.cli import app

runner = CliRunner()
FAST = ["--hidden", "16,8", "--n-iter", "2", "--seed", "0"]


def make_cold_tree(root, n=40, stay=10, seed=0):
    """A COLD-layout tree: saarbruecken/seq1_{cloudy1,night1}/std_cam/*.jpeg and
    localization/places.lst, rooms CR-A / PA-A / KT-A in stays of ``stay`` frames."""
    rng = np.random.default_rng(seed)
    protos = {r: rng.random((12, 16)) for r in ("CR-A", "PA-A", "KT-A")}
    for seq, gain in (("seq1_cloudy1", 1.0), ("seq1_night1", 0.6)):
        cam = root / "saarbruecken" / seq / "std_cam"
        cam.mkdir(parents=True)
        (cam.parent / "localization").mkdir()
        lines = []
        for i in range(n):
            room = list(protos)[(i // stay) % 3]
            img = np.clip(gain * protos[room] + 0.1 * rng.standard_normal((12, 16)), 0, 1)
            name = f"t{1152292394 + i * 0.2:.6f}.jpeg"
            Image.fromarray((img * 255).astype(np.uint8)).resize((64, 48)).save(cam / name)
            lines.append(f"{name} {room}")
        (cam.parent / "localization" / "places.lst").write_text("\n".join(lines) + "\n")
    return root


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory):
    return make_cold_tree(tmp_path_factory.mktemp("world"))


@pytest.fixture(scope="session")
def model(tiny_world, tmp_path_factory, monkeypatch_session):
    path = tmp_path_factory.mktemp("model") / "model.tp"
    result = runner.invoke(app, ["train", str(tiny_world), "-o", str(path), *FAST])
    assert result.exit_code == 0, result.output
    return path


@pytest.fixture(scope="session")
def monkeypatch_session(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("TINYPLACES_CACHE", str(tmp_path_factory.mktemp("cache")))
    yield mp
    mp.undo()


def test_train_saves_a_model(model):
    assert model.is_file() and model.stat().st_size > 1000


def test_train_with_cold_selections(tiny_world, tmp_path, monkeypatch_session):
    out = tmp_path / "m.tp"
    result = runner.invoke(app, ["train", str(tiny_world), "-o", str(out), "--condition",
                                 "night", "--head", "svm", *FAST])
    assert result.exit_code == 0, result.output
    assert "saved" in result.output


def test_train_fine_tune(tmp_path, monkeypatch_session):
    from tinyplaces import load

    # runs of 120 frames: 20 held-out blocks of 1 frame each to stop on (runs of 40 have
    # spans of 2 frames, of which 20 % rounds to none, and training says so)
    world = make_cold_tree(tmp_path / "world", n=120)
    out = tmp_path / "m.tp"
    result = runner.invoke(app, ["train", str(world), "-o", str(out), "--fine-tune",
                                 *FAST])
    assert result.exit_code == 0, result.output
    rec = load(out)
    assert rec.fine_tune and set(rec.fine_tune_history_) == {
        "held_out_log_loss", "train_loss", "best_epoch"}
    assert hasattr(rec, "novelty_dbn_")   # the generative DBN, for the novelty model
    # without the flag: the recognizer's "auto" (fine-tuned from 1,000 training frames)
    result = runner.invoke(app, ["train", str(world), "-o", str(out), *FAST])
    assert result.exit_code == 0, result.output
    rec = load(out)
    # this world's 600 frames are under auto's 1,000 (the recognizer's own tests check
    # both sides of the rule); the command says which it did
    assert int(result.output.split(": ")[1].split(" frames")[0]) < 1000
    assert rec.fine_tune == "auto" and not rec.fine_tuned_
    assert "softmax alone" in result.output
    result = runner.invoke(app, ["train", str(world), "-o", str(out), "--no-fine-tune",
                                 *FAST])
    assert result.exit_code == 0, result.output
    assert load(out).fine_tune is False and not load(out).fine_tuned_
    result = runner.invoke(app, ["train", str(world), "-o", str(out), "--fine-tune",
                                 "--head", "svm", *FAST])
    assert result.exit_code == 1 and "--fine-tune needs" in result.output


def test_train_errors_are_one_line(tmp_path):
    result = runner.invoke(app, ["train", str(tmp_path / "nowhere"), "-o",
                                 str(tmp_path / "m.tp")])
    assert result.exit_code == 1
    assert result.output.strip().startswith("error:") and "\n" not in result.output.strip()
    result = runner.invoke(app, ["train", str(tmp_path), "-o", "m.tp", "--hidden", "a,b"])
    assert result.exit_code == 1 and "--hidden" in result.output
