"""The novelty decision on the command line: predict answers 'novel' for a blinded or
dark frame (and skips a 1x1 image, no frame: too small for a tiny image), evaluate
reports the false-novel rate, train --calibration temperature."""

import csv
import io
import json

import numpy as np
from PIL import Image
from test_train import FAST, model, monkeypatch_session, tiny_world  # noqa: F401
from typer.testing import CliRunner

from tinyplaces import load
from tinyplaces.cli import app

runner = CliRunner()


def faulty_frames(folder):
    folder.mkdir()
    Image.fromarray(np.full((48, 64), 255, np.uint8)).save(folder / "white.png")
    Image.fromarray(np.zeros((48, 64), np.uint8)).save(folder / "black.png")
    Image.fromarray(np.full((1, 1), 128, np.uint8)).save(folder / "one_pixel.png")
    return sorted(folder.iterdir())


def test_predict_answers_novel_for_faulty_frames(model, tiny_world, tmp_path):  # noqa: F811
    files = faulty_frames(tmp_path / "faulty")
    normal = sorted(tiny_world.rglob("*.jpeg"))[:3]
    out = runner.invoke(app, ["predict", str(model), *map(str, files + normal)])
    assert out.exit_code == 0, out.output
    assert "one_pixel.png: the image is 1 x 1 pixels" in out.output   # the warning, why
    table = "".join(line for line in io.StringIO(out.output) if not line.startswith("warn"))
    rows = list(csv.reader(io.StringIO(table)))
    rec = load(model)
    # files sorted: black, one_pixel, white
    assert [r[-2] for r in rows[1:4]] == ["novel", "skipped", "novel"]
    assert [r[-1] for r in rows[1:4]] == ["0"] * 3
    frames = [str(f) for f in files + normal if f.name != "one_pixel.png"]
    scores = rec.novelty_score(frames)
    np.testing.assert_allclose([float(r[-3]) for r in rows[1:] if r[-2] != "skipped"],
                               scores, atol=1e-3)
    assert (scores[:2] > rec.novelty_threshold_).all()
    off = runner.invoke(app, ["predict", str(model), *map(str, files), "--no-novelty",
                              "--format", "jsonl"])
    lines = [json.loads(x) for x in off.output.splitlines() if not x.startswith("warn")]
    assert len(lines) == 3 and lines[1]["decision"] == "skipped"
    assert all(line["decision"] != "novel" and line["novelty"] is None for line in lines)


def test_evaluate_reports_false_novel_and_calibration(model, tiny_world):  # noqa: F811
    out = json.loads(runner.invoke(app, ["evaluate", str(model), str(tiny_world),
                                         "--json"]).output)
    rec = load(model)
    frames = sorted(tiny_world.rglob("*.jpeg"))
    assert out["false_novel"] == np.mean(rec.is_novel([str(f) for f in frames]))
    assert out["novel_unknown_rooms"] is None and 0 <= out["ece"] <= 1


def test_train_with_temperature(tiny_world, tmp_path):  # noqa: F811
    path = tmp_path / "cal.tp"
    res = runner.invoke(app, ["train", str(tiny_world), "-o", str(path), *FAST,
                              "--calibration", "temperature"])
    assert res.exit_code == 0, res.output
    assert load(path).calibration == "temperature" and load(path).temperature_ > 0
    bad = runner.invoke(app, ["train", str(tiny_world), "-o", str(path), "--calibration",
                              "platt"])
    assert bad.exit_code == 1 and "--calibration must be" in bad.output
