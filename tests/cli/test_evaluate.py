"""tinyplaces evaluate through typer's runner."""

import json
import sys

import pytest
from test_train import model, monkeypatch_session, tiny_world  # noqa: F401 (fixtures)
from typer.testing import CliRunner

from tinyplaces.cli import app

runner = CliRunner()


def test_evaluate_prints_the_measures(model, tiny_world):  # noqa: F811
    result = runner.invoke(app, ["evaluate", str(model), str(tiny_world), "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    for key in ("no_threshold", "threshold", "acceptance", "temporal"):
        assert 0.0 <= out[key] <= 1.0
    assert out["n_frames"] == 80 and out["rooms_unknown_to_model"] == []
    text = runner.invoke(app, ["evaluate", str(model), str(tiny_world)]).output
    assert "no_threshold:" in text and "%" in text


def test_evaluate_errors(tmp_path, tiny_world):  # noqa: F811
    result = runner.invoke(app, ["evaluate", str(tmp_path / "none.tp"), str(tiny_world)])
    assert result.exit_code == 1 and result.output.startswith("error:")
    bad = tmp_path / "bad.tp"
    bad.write_bytes(b"not a model")
    result = runner.invoke(app, ["evaluate", str(bad), str(tiny_world)])
    assert result.exit_code == 1 and result.output.startswith("error:")


def test_evaluate_json_is_strict_when_nothing_is_accepted(model, tiny_world):  # noqa: F811
    result = runner.invoke(app, ["evaluate", str(model), str(tiny_world), "--json",
                                 "--threshold", "1.0"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.output, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert out["acceptance"] == 0.0 and out["threshold"] is None
    text = runner.invoke(app, ["evaluate", str(model), str(tiny_world), "--threshold",
                               "1.0"]).output
    assert "threshold: not measured (no frame accepted)" in text and "nan" not in text
    # the data's rooms are all the model's: nothing to measure for unknown rooms, and
    # the reason is that, not the threshold
    assert out["novel_unknown_rooms"] is None
    assert ("novel_unknown_rooms: not measured (no frame of a room the model does not "
            "know)") in text


def test_evaluate_selects_runs(model, tiny_world):  # noqa: F811
    both = json.loads(runner.invoke(app, ["evaluate", str(model), str(tiny_world),
                                          "--json"]).output)
    night = runner.invoke(app, ["evaluate", str(model), str(tiny_world), "--json",
                                "--condition", "night"])
    assert night.exit_code == 0, night.output
    night = json.loads(night.output)
    assert night["n_frames"] == 40 and both["n_frames"] == 80


def test_evaluate_rooms_the_model_does_not_know(model, tmp_path):  # noqa: F811
    from PIL import Image

    for room in ("bathroom", "CR"):
        (tmp_path / "rooms" / room).mkdir(parents=True)
        for i in range(3):
            Image.new("L", (64, 48), 30 * i + 10).save(tmp_path / "rooms" / room / f"{i}.png")
    result = runner.invoke(app, ["evaluate", str(model), str(tmp_path / "rooms"), "--json"])
    assert result.exit_code == 0, result.output
    assert "warning: 3 of 6 frames are of rooms the model does not know (bathroom)" in \
        result.output
    out = json.loads(result.output.splitlines()[-1])
    assert out["rooms_unknown_to_model"] == ["bathroom"]
    (tmp_path / "rooms" / "CR").rename(tmp_path / "rooms" / "kitchen")
    result = runner.invoke(app, ["evaluate", str(model), str(tmp_path / "rooms")])
    assert result.exit_code == 1 and "shares no room with the model" in result.output


def test_svm_models_in_evaluate_and_predict(tiny_world, tmp_path):  # noqa: F811
    from test_train import FAST

    svm = tmp_path / "svm.tp"
    assert runner.invoke(app, ["train", str(tiny_world), "-o", str(svm), "--head", "svm",
                               *FAST]).exit_code == 0
    result = runner.invoke(app, ["evaluate", str(svm), str(tiny_world), "--threshold", "0.9"])
    assert result.exit_code == 1 and "--threshold does not apply" in result.output
    result = runner.invoke(app, ["predict", str(svm), str(tiny_world), "--format", "jsonl"])
    assert result.exit_code == 0, result.output
    rows = [json.loads(x) for x in result.output.splitlines()]
    # an SVM rejects nothing: only novel frames are not accepted
    assert len(rows) == 80 and all(r["accepted"] == (r["decision"] != "novel") for r in rows)
    assert all(v is None for r in rows for v in r["probabilities"].values())
    result = runner.invoke(app, ["predict", str(svm), str(tiny_world), "--temporal"])
    assert result.exit_code == 1 and "need a softmax model" in result.output


def test_train_and_evaluate_on_a_manifest(tiny_world, tmp_path):  # noqa: F811
    from test_train import FAST

    lines = ["path,label,sequence"]
    for seq in ("seq1_cloudy1", "seq1_night1"):
        lst = tiny_world / "saarbruecken" / seq / "localization" / "places.lst"
        for row in lst.read_text().split("\n"):
            if row:
                name, label = row.split()
                path = tiny_world / "saarbruecken" / seq / "std_cam" / name
                lines.append(f"{path},{label},{seq}")
    manifest = tmp_path / "frames.csv"
    manifest.write_text("\n".join(lines) + "\n")
    model_path = tmp_path / "m.tp"
    result = runner.invoke(app, ["train", str(manifest), "-o", str(model_path), *FAST])
    assert result.exit_code == 0, result.output
    out = runner.invoke(app, ["evaluate", str(model_path), str(manifest), "--json"])
    assert out.exit_code == 0, out.output
    out = json.loads(out.output)
    assert out["n_frames"] == 80 and "temporal" in out  # the sequence column: time order
    result = runner.invoke(app, ["train", str(manifest), "-o", str(model_path),
                                 "--condition", "night"])
    assert result.exit_code == 1 and "is a manifest" in result.output
    (tmp_path / "notes.txt").write_text("x")
    result = runner.invoke(app, ["train", str(tmp_path / "notes.txt"), "-o", str(model_path)])
    assert result.exit_code == 1 and "is not a data set" in result.output


def test_train_checks_the_output_folder_first(tiny_world, tmp_path):  # noqa: F811
    from tinyplaces import tasks

    def no_training(*a, **k):
        raise AssertionError("the data were loaded before the output folder was checked")

    mp = pytest.MonkeyPatch()
    mp.setattr(tasks, "load_tiny", no_training)
    try:
        result = runner.invoke(app, ["train", str(tiny_world), "-o",
                                     str(tmp_path / "missing" / "m.tp")])
    finally:
        mp.undo()
    assert result.exit_code == 1
    assert "Cannot save the model" in result.output and "does not exist" in result.output


def test_option_errors_name_the_option(model, tiny_world, tmp_path):  # noqa: F811
    for args, what in (
            (["predict", str(model), str(tiny_world), "--threshold", "7"], "--threshold"),
            (["evaluate", str(model), str(tiny_world), "--threshold", "-1"], "--threshold"),
            (["train", str(tiny_world), "-o", str(tmp_path / "m.tp"), "--backend", "jax"],
             "--backend"),
            (["train", str(tiny_world), "-o", str(tmp_path / "m.tp"), "--device", "cuda"],
             "--backend torch"),
            (["train", str(tiny_world), "-o", str(tmp_path / "m.tp"), "--max-frames", "0"],
             "--max-frames"),
            # before training, not after it (the filter counts every room's transitions)
            (["train", str(tiny_world), "-o", str(tmp_path / "m.tp"), "--max-frames", "2"],
             "keeps no frame of the room(s)"),
            (["reproduce", "--backend", "jax", "--out", str(tmp_path / "r")], "--backend")):
        result = runner.invoke(app, args)
        assert result.exit_code == 1, (args, result.output)
        assert result.output.startswith("error:") and what in result.output, result.output


def test_train_and_evaluate_on_a_tinyfy_store(tiny_world, tmp_path):  # noqa: F811
    from test_train import FAST

    store = tmp_path / "store"
    assert runner.invoke(app, ["tinyfy", str(tiny_world), str(store)]).exit_code == 0
    model_path = tmp_path / "m.tp"
    result = runner.invoke(app, ["train", str(store), "-o", str(model_path), *FAST])
    assert result.exit_code == 0, result.output
    assert "80 frames" in result.output
    from_store = json.loads(runner.invoke(app, ["evaluate", str(model_path), str(store),
                                                "--json"]).output)
    from_tree = json.loads(runner.invoke(app, ["evaluate", str(model_path), str(tiny_world),
                                               "--json"]).output)
    for key in ("n_frames", "no_threshold", "threshold", "acceptance", "temporal"):
        assert from_store[key] == pytest.approx(from_tree[key]), key
    result = runner.invoke(app, ["evaluate", str(model_path), str(store), "--lab", "x"])
    assert result.exit_code == 1 and "is a tiny-image store" in result.output


def test_device_and_output_mistakes_fail_first(tiny_world, tmp_path):  # noqa: F811
    torch = pytest.importorskip("torch")
    cases = [("foo", "is not a torch device")]
    if not torch.cuda.is_available():  # on a GPU machine "cuda" is no mistake
        cases.append(("cuda", "no CUDA device"))
    if not torch.backends.mps.is_available():   # a kind torch knows, absent here
        cases.append(("mps", "cannot be used on this machine"))
    for device, what in cases:
        result = runner.invoke(app, ["train", str(tiny_world), "-o", str(tmp_path / "m.tp"),
                                     "--backend", "torch", "--device", device])
        assert result.exit_code == 1 and what in result.output, result.output
        assert len(result.output.strip().splitlines()) == 1 and len(result.output) < 300
    result = runner.invoke(app, ["train", str(tiny_world), "-o", str(tmp_path)])
    assert result.exit_code == 1 and "it is a folder" in result.output


def test_outputs_that_cannot_be_written_fail_first(model, tiny_world, tmp_path,  # noqa: F811
                                                   monkeypatch):
    from tinyplaces import sim, tasks
    from tinyplaces.experiments import reproduce as experiments

    def work(*args, **kwargs):
        raise AssertionError("work began before the output was checked")

    # the decoding, the world, the simulation: the first work of each command
    for module, name in ((tasks, "load_tiny"), (experiments, "simulated_world"),
                         (sim, "simulate")):
        monkeypatch.setattr(module, name, work)
    afile = tmp_path / "afile"
    afile.write_text("x")
    for args, what in (
            (["evaluate", str(model), str(tiny_world), "--plots", str(afile / "figs")],
             f"{afile} is a file, not a folder"),
            (["reproduce", "--quick", "--out", str(afile / "report")],
             f"{afile} is a file, not a folder"),
            (["simulate", str(tmp_path / "w"), "--quick", "--report",
              str(tmp_path / "nowhere" / "r.json")], "does not exist"),
            (["simulate", str(tmp_path / "w"), "--quick", "--compare-to",
              str(tmp_path / "nowhere")], "no such folder")):
        result = runner.invoke(app, args)
        assert result.exit_code == 1, (args, result.output)
        assert result.output.startswith("error:") and what in result.output, result.output


def test_torch_backend_without_torch_fails_first(tiny_world, tmp_path, monkeypatch):  # noqa: F811
    from tinyplaces import tasks
    from tinyplaces.experiments import reproduce as experiments

    def work(*args, **kwargs):
        raise AssertionError("work began before torch was looked for")

    monkeypatch.setitem(sys.modules, "torch", None)     # import torch raises ImportError
    monkeypatch.setattr(tasks, "load_tiny", work)
    monkeypatch.setattr(experiments, "reproduce", work)
    for args in (["train", str(tiny_world), "-o", str(tmp_path / "m.tp"), "--backend",
                  "torch"],
                 ["reproduce", "--quick", "--backend", "torch", "--out", str(tmp_path / "r")]):
        result = runner.invoke(app, args)
        assert result.exit_code == 1, (args, result.output)
        assert result.output.strip() == ("error: --backend torch needs PyTorch: pip install "
                                         "'tinyplaces[torch]'."), result.output


def test_thresholds_from_python_and_warnings_in_one_line(capsys):
    import numpy as np

    from tinyplaces.cli._app import _warn_one_line
    from tinyplaces.recognition.decision import check_threshold

    assert check_threshold(np.float32(0.5), "--threshold") == 0.5
    for bad in (True, "0.5", 1.5, float("nan"), -0.1):
        with pytest.raises(ValueError, match="--threshold"):
            check_threshold(bad, "--threshold")
    _warn_one_line(UserWarning("first line\n  second   line"), UserWarning, "f.py", 1)
    assert capsys.readouterr().err == "warning: first line second line\n"


def _posed_copy(tree, dest):
    """``tree`` with a pose in every frame name (COLD's ``t<time>_x<x>_y<y>_a<heading>``):
    the robot walks 0.25 m a frame along x, turns, and walks back 1 m further north."""
    import shutil

    shutil.copytree(tree, dest)
    for lst in sorted(dest.glob("*/*/localization/places.lst")):
        rows = [r.split() for r in lst.read_text().split("\n") if r]
        lines = []
        for i, (name, label) in enumerate(rows):
            x, y = (0.25 * i, 0.0) if i < len(rows) // 2 else (0.25 * (len(rows) - i), 1.0)
            posed = f"{name.removesuffix('.jpeg')}_x{x:.6f}_y{y:.6f}_a0.000000.jpeg"
            (lst.parent.parent / "std_cam" / name).rename(lst.parent.parent / "std_cam" /
                                                          posed)
            lines.append(f"{posed} {label}")
        lst.write_text("\n".join(lines) + "\n")
    return dest


def test_evaluate_writes_the_figures_of_each_run(model, tiny_world, tmp_path):  # noqa: F811
    from PIL import Image

    posed = _posed_copy(tiny_world, tmp_path / "posed")
    plots = tmp_path / "plots"
    result = runner.invoke(app, ["evaluate", str(model), str(posed), "--json",
                                 "--plots", str(plots)])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    names = ["path_saarbruecken_seq1_cloudy1.png", "timeline_saarbruecken_seq1_cloudy1.png",
             "path_saarbruecken_seq1_night1.png", "timeline_saarbruecken_seq1_night1.png"]
    assert out["plots"] == [str(plots / n) for n in names] and out["plots_notes"] == []
    for name in names:
        with Image.open(plots / name) as im:
            assert im.format == "PNG" and min(im.info["dpi"]) >= 150
    # without poses in the names (the fixture's t<time>.jpeg): timelines only, and a note
    result = runner.invoke(app, ["evaluate", str(model), str(tiny_world), "--plots",
                                 str(tmp_path / "bare"), "--max-runs", "1"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (tmp_path / "bare").iterdir()) == [
        "timeline_saarbruecken_seq1_cloudy1.png"]
    assert "plots_notes: 1 of 2 runs not drawn (at most 1); no path figure for " \
           "saarbruecken/seq1_cloudy1: the frames have no pose" in result.stdout


def test_evaluate_plots_mistakes_and_data_without_time_order(  # noqa: F811
        model, tiny_world, tmp_path):  # noqa: F811
    from PIL import Image

    (tmp_path / "file.png").write_bytes(b"")
    result = runner.invoke(app, ["evaluate", str(model), str(tiny_world), "--plots",
                                 str(tmp_path / "file.png")])
    assert result.exit_code == 1 and "is a file; the figures need a folder" in result.output
    (tmp_path / "rooms" / "CR").mkdir(parents=True)
    for i in range(3):
        Image.new("L", (64, 48), 30 * i + 10).save(tmp_path / "rooms" / "CR" / f"{i}.png")
    result = runner.invoke(app, ["evaluate", str(model), str(tmp_path / "rooms"), "--json",
                                 "--plots", str(tmp_path / "plots")])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["plots"] == [] and "no time order" in out["plots_notes"][0]


def test_evaluate_on_frames_all_unreadable_says_so(model, tmp_path):  # noqa: F811
    """Every frame skipped: the error was an internal one about empty arrays."""
    for n in "ab":
        (tmp_path / f"{n}.jpg").write_bytes(b"")
    (tmp_path / "m.csv").write_text("path,label\na.jpg,CR\nb.jpg,KT\n")
    result = runner.invoke(app, ["evaluate", str(model), str(tmp_path / "m.csv")])
    assert result.exit_code == 1, result.output
    assert "has no frame to evaluate (2 skipped, e.g." in result.output
