"""tinyplaces reproduce end to end through typer's runner, on a small simulated world and
on a small image folder; the report's files exist and are non-empty PNGs."""

import json
import re

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from tinyplaces.cli import app
from tinyplaces.experiments import reproduce as run

runner = CliRunner()
STAGE_LINE = re.compile(r"^(.*):(?: \d+(?:/\d+)?)? in \d+\.\d s$")  # showing_progress's log
PNG = b"\x89PNG\r\n\x1a\n"
FAST_BASELINES = ["pixels_softmax", "gist_linear_svm"]
FILES = ("fig1_samples.png", "fig2_filters.png", "fig3_accuracy.png", "fig4_threshold.png",
         "coverage.png", "confusion.png")


@pytest.fixture
def small_quick(monkeypatch, tmp_path):
    """--quick shrunk to a test's size: one lab, two runs at 32x24, a small DBN."""
    monkeypatch.setenv("TINYPLACES_CACHE", str(tmp_path / "cache"))
    monkeypatch.setitem(run.QUICK, "sim", {"labs": ["saarbruecken"],
                                           "sequences": ["seq1_cloudy1", "seq1_night1"],
                                           "image_size": (32, 24), "n_jobs": 2})
    monkeypatch.setitem(run.QUICK, "n_iter", 3)
    monkeypatch.setitem(run.QUICK, "max_dbn_frames", 600)
    monkeypatch.setitem(run.QUICK, "hidden_layer_sizes", (32, 16))
    # two fast baselines: each baseline is tested in tests/experiments/test_baselines.py
    # and tests/recognition/test_cnn.py (all six here took 106 s of this test's 128)
    monkeypatch.setitem(run.QUICK, "baselines", {"quick": True, "names": FAST_BASELINES})
    return tmp_path


def check_report(out):
    for name in FILES:
        data = (out / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 1000, name
    assert (out / "report.md").stat().st_size > 500
    return json.loads((out / "results.json").read_text())


def test_reproduce_on_a_small_simulated_world(small_quick):
    out = small_quick / "report"
    result = runner.invoke(app, ["reproduce", "--quick", "--out", str(out), "--backend",
                                 "numpy"])
    assert result.exit_code == 0, result.output
    res = check_report(out)
    assert res["data"]["kind"] == "simulated" and res["data"]["real"] is False
    assert len(res["data"]["fingerprint"]) == 64
    assert res["seeds"] == {"random_state": 0}
    assert {"tinyplaces", "numpy", "scikit-learn"} <= set(res["versions"])
    assert len(res["table1"]) == 2  # trained on cloudy, trained on night
    for cell in res["table1"]:
        for f in ("lab", "train_condition", "no_threshold", "svm", "threshold", "acceptance",
                  "temporal", "pixels_softmax", "per_test_condition"):
            assert f in cell
        for f in ("no_threshold", "svm", "acceptance", "temporal", "pixels_softmax"):
            assert 0.0 <= cell[f] <= 1.0
    # How much the threshold and the filter help on this 32x24 world is measured, not
    # asserted (tests/experiments/test_protocol.py asserts it on a world built for it).
    assert res["summary"]["n_cells"]["threshold"] + len(
        res["summary"]["dropped_cells"].get("threshold", [])) == 2
    for cell in res["table1"]:  # beside the paper's cell of the lab it is named after
        assert cell["lab"] == "sim-saarbruecken"
        assert cell["paper"]["lab"] == "saarbruecken"
        assert cell["paper"]["compared"] == "simulated lab named after it"
    text = (out / "report.md").read_text()
    assert "SIMULATED" in text and "paper: saarbruecken" in text
    # the novelty section: calibration, false-novel rate, faults, open set, its figure
    nv = res["novelty"]
    assert set(nv) >= {"calibration", "false_novel", "faults", "openset"}
    assert nv["faults"]["all_white"]["novel"] == 1.0 and nv["openset"]["per_room"]
    assert "## Knowing when it does not know" in text
    assert (out / "novelty.png").read_bytes().startswith(PNG)
    # the baselines, on the same two cells, a row each in the report beside the DBN's
    base = res["baselines"]
    assert base["names"] == FAST_BASELINES
    assert [c["n_train_frames"] for c in base["cells"]] == [
        c["n_train_frames"] for c in res["table1"]]
    for name in base["names"]:
        assert all(0 <= c["baselines"][name]["accuracy"] <= 1 for c in base["cells"])
    assert "## Baselines on the same tiny images and cells" in text
    assert res["config"]["baselines"] is True and res["timings"]["baselines_s"] > 0
    # the paper's settings beside the recommended ones and the fine-tuned DBN, per cell
    rows = res["settings_rows"]
    assert [c["train_condition"] for c in rows["cells"]] == ["cloudy", "night"]
    assert rows["summary"]["paper"]["no_threshold"] == res["summary"]["no_threshold"]
    for name in ("recommended", "fine_tuned", "pixels"):
        assert 0 <= rows["summary"][name]["no_threshold"] <= 1
    assert res["config"]["recommended"] is True and res["timings"]["settings_rows_s"] > 0
    assert res["config"]["dbn_params"]["layer_params"][1]["learning_rate"] == 0.002
    assert "## The paper's settings, the recommended settings, fine-tuning" in text
    assert rows["dbn"]["locality"]["median_spread"] > 0       # Figure 2 of that alphabet
    assert (out / "fig2_filters_recommended.png").read_bytes().startswith(PNG)
    assert "](fig2_filters_recommended.png)" in text
    # one test run per lab on the robot: trained on cloudy1, tested under night light
    assert [f["run"] for f in res["run_figures"]] == ["sim-saarbruecken/seq1_night1"]
    for name in ("path_sim-saarbruecken_seq1_night1.png",
                 "timeline_sim-saarbruecken_seq1_night1.png"):
        assert (out / name).read_bytes().startswith(PNG) and f"]({name})" in text
    # stderr is no terminal here: one line per stage with its time, in the order done
    log = [STAGE_LINE.match(line) for line in result.stderr.splitlines()]
    assert all(log), result.stderr
    stages = [m[1] for m in log]
    mine = [stages.index(s) for s in (
        "the simulated world (built on first use, then cached)",
        f"indexing {next((small_quick / 'cache').glob('sim-world-quick-*'))}",
        "decoding the tiny images (once: cached)",
        "classifiers of the 2 cells (train, test)", "Figure 1's sample frames",
        "writing the report")]
    assert mine == sorted(mine)
    assert "classifiers of the 2 cells (train, test): 2/2 in " in result.stderr
    assert "writing the report: 8/8 in " in result.stderr
    # the world is cached: a second run reuses it (and the tiny-image store)
    world = next((small_quick / "cache").glob("sim-world-quick-*"))
    stamp = (world / "world.json").stat().st_mtime_ns
    again = runner.invoke(app, ["reproduce", "--quick", "--out", str(out), "--backend",
                                "numpy", "--no-baselines", "--no-recommended",
                                "--no-openset"])   # the open set ran above
    assert again.exit_code == 0, again.output
    assert (world / "world.json").stat().st_mtime_ns == stamp
    res = json.loads((out / "results.json").read_text())
    assert "baselines" not in res and res["config"]["baselines"] is False
    assert "settings_rows" not in res and res["config"]["recommended"] is False
    assert "## Baselines" not in (out / "report.md").read_text()


def test_reproduce_on_an_image_folder(small_quick):
    rng = np.random.default_rng(0)
    root = small_quick / "photos"
    for split, n in (("train", 30), ("test", 10)):  # test/ as train and evaluate take it
        for k, room in enumerate(("bathroom", "kitchen")):
            d = root / split / room
            d.mkdir(parents=True)
            for i in range(n):
                img = np.full((48, 64), 60.0)
                img[:, 32 * k:32 * k + 32] = 190
                img += 25 * rng.standard_normal(img.shape)
                Image.fromarray(np.clip(img, 0, 255).astype(np.uint8)).save(d / f"{i}.jpg")
    out = small_quick / "folder-report"
    result = runner.invoke(app, ["reproduce", "--folder", str(root), "--quick", "--out",
                                 str(out)])
    assert result.exit_code == 0, result.output
    res = check_report(out)
    assert res["data"]["kind"] == "folder" and res["data"]["real"] is True
    (cell,) = res["table1"]
    assert cell["test_sequences"] == ["test"]
    assert "| tested on test/ |" in (out / "report.md").read_text()
    assert cell["temporal"] is None  # no time order in a folder of photographs
    assert "run_figures" not in res and not list(out.glob("timeline_*"))  # no runs
    assert cell["pixels_softmax"] > 0.9  # two rooms told apart by a bright half
    assert 0.0 <= cell["no_threshold"] <= 1.0  # (a 3-epoch 32-16 DBN learns little)
    (base,) = res["baselines"]["cells"]
    assert base["n_train_frames"] == 60 and base["n_test_frames"] == 20
    # bright left half or right half: the linear baselines see it (the CNN, trained on
    # mirrored copies, cannot tell a room from its mirror image: no claim on it here)
    assert base["baselines"]["pixels_softmax"]["accuracy"] > 0.9


def test_another_data_set_without_frames_fails_first(tmp_path, monkeypatch):
    def work(*args, **kwargs):
        raise AssertionError("the world was built before --other was read")

    monkeypatch.setattr(run, "simulated_world", work)
    (tmp_path / "empty").mkdir()
    result = runner.invoke(app, ["reproduce", "--quick", "--other", str(tmp_path / "empty"),
                                 "--out", str(tmp_path / "r")])
    assert result.exit_code == 1 and result.output.startswith("error: --other "), \
        result.output
    assert len(result.output.strip().splitlines()) == 1


def test_reproduce_errors_are_one_line(tmp_path):
    result = runner.invoke(app, ["reproduce", "--cold", str(tmp_path / "nowhere"), "--out",
                                 str(tmp_path / "r")])
    assert result.exit_code == 1 and result.output.startswith("error:")
    assert len(result.output.strip().splitlines()) == 1
    result = runner.invoke(app, ["reproduce", "--folder", str(tmp_path), "--out",
                                 str(tmp_path / "r")])
    assert result.exit_code == 1 and "train/ is missing" in result.output
    (tmp_path / "train" / "a").mkdir(parents=True)
    result = runner.invoke(app, ["reproduce", "--folder", str(tmp_path), "--out",
                                 str(tmp_path / "r")])
    assert result.exit_code == 1
    assert "eval/ (or test/, val/, validation/) is missing" in result.output
    assert len(result.output.strip().splitlines()) == 1
    result = runner.invoke(app, ["reproduce", "--folder", str(tmp_path), "--cold",
                                 str(tmp_path)])
    assert result.exit_code == 1 and "not both" in result.output


def test_auto_trains_the_dbns_on_numpy_on_the_cpu_and_on_torch_elsewhere():
    from tinyplaces.experiments.reproduce import dbn_backend

    assert dbn_backend("auto", "cpu") == "numpy"      # whether torch is installed or not
    assert dbn_backend("auto", "cuda") == "torch"
    assert dbn_backend("auto", "mps") == "torch"
    assert dbn_backend("torch", "cpu") == "torch"
    assert dbn_backend("numpy", "cpu") == "numpy"
