"""tinyplaces predict through typer's runner: CSV, JSON lines, temporal, bad frames."""

import csv
import io
import json

import numpy as np
import pytest
from PIL import Image
from test_train import model, monkeypatch_session, tiny_world  # noqa: F401 (fixtures)
from typer.testing import CliRunner

from tinyplaces import load
from tinyplaces.cli import app

runner = CliRunner()


def frames(world):
    return sorted(world.rglob("*.jpeg"))


def test_predict_csv_one_line_a_frame(model, tiny_world):  # noqa: F811
    files = frames(tiny_world)[:5]
    result = runner.invoke(app, ["predict", str(model), *map(str, files)])
    assert result.exit_code == 0, result.output
    rows = list(csv.reader(io.StringIO(result.output)))
    rec = load(model)
    assert rows[0] == ["frame", *[f"p_{c}" for c in rec.classes_], "novelty", "decision",
                       "accepted"]
    assert len(rows) == 6
    P = rec.predict_proba([str(f) for f in files])
    score = rec.novelty_score([str(f) for f in files])
    for row, p, s in zip(rows[1:], P, score, strict=True):
        np.testing.assert_allclose([float(v) for v in row[1:-3]], p, atol=1e-4)
        assert float(row[-3]) == pytest.approx(s, abs=1e-3)
        novel = s > rec.novelty_threshold_
        accepted = p.max() >= 0.55 and not novel
        assert row[-1] == str(int(accepted))
        want = "novel" if novel else rec.classes_[p.argmax()] if accepted else "unknown"
        assert row[-2] == want


def test_predict_jsonl_threshold_and_temporal(model, tiny_world):  # noqa: F811
    out = runner.invoke(app, ["predict", str(model), str(tiny_world), "--format", "jsonl",
                              "--threshold", "1.0", "--temporal"])
    assert out.exit_code == 0, out.output
    lines = [json.loads(x) for x in out.output.splitlines()]
    assert len(lines) == 80  # the COLD tree: both sequences
    assert all(line["decision"] in ("unknown", "novel") for line in lines
               if not line["accepted"])
    # the temporal posteriors are the HMM's forward filter over each sequence, passing
    # over the novel frames without updating
    rec = load(model)
    cloudy = sorted((tiny_world / "saarbruecken" / "seq1_cloudy1").rglob("*.jpeg"))
    novel = rec.is_novel([str(f) for f in cloudy])
    assert [line["decision"] == "novel" for line in lines[:40]] == novel.tolist()
    H = rec.hmm_.predict_proba(rec.predict_proba([str(f) for f in cloudy]), novel=novel)
    first = np.array([list(line["probabilities"].values()) for line in lines[:40]])
    np.testing.assert_allclose(first, H, atol=1e-4)  # float32 batches differ
    assert lines[0]["frame"] == str(cloudy[0])


def test_predict_skips_a_corrupt_frame(model, tiny_world, tmp_path):  # noqa: F811
    good = frames(tiny_world)[0]
    broken = tmp_path / "broken.jpeg"
    broken.write_bytes(good.read_bytes()[:50])
    folder = tmp_path / "plain"
    folder.mkdir()
    Image.open(good).save(folder / "a.png")
    result = runner.invoke(app, ["predict", str(model), str(broken), str(folder),
                                 "--format", "jsonl"])
    assert result.exit_code == 0, result.output
    lines = [json.loads(x) for x in result.output.splitlines() if x.startswith("{")]
    assert [line["decision"] == "skipped" for line in lines] == [True, False]
    assert lines[0]["error"]


def test_predict_gives_a_row_to_a_tar_it_cannot_read(model, tiny_world, tmp_path):  # noqa: F811
    """An empty .tar in a folder: a warning only, no row (its frames, if any, missing
    from the answers); now a skipped row of its own, and a folder of nothing else is no
    error."""
    beside = tmp_path / "beside"      # beside a frame
    alone = tmp_path / "alone"        # nothing else
    for folder in (beside, alone):
        folder.mkdir()
        (folder / "seq1_night1.tar").write_bytes(b"")
    Image.open(frames(tiny_world)[0]).save(beside / "a.png")
    for folder, n in ((beside, 2), (alone, 1)):
        result = runner.invoke(app, ["predict", str(model), str(folder), "--format",
                                     "jsonl"])
        assert result.exit_code == 0, result.output
        lines = [json.loads(x) for x in result.output.splitlines() if x.startswith("{")]
        assert len(lines) == n and lines[0]["frame"].endswith("seq1_night1.tar")
        assert lines[0]["decision"] == "skipped"
        assert "not a readable tar" in lines[0]["error"]


def test_predict_errors(model, tmp_path):  # noqa: F811
    result = runner.invoke(app, ["predict", str(model), str(tmp_path / "missing.jpeg")])
    assert result.exit_code == 1 and "does not exist" in result.output
    result = runner.invoke(app, ["predict", str(model), str(tmp_path), "--format", "xml"])
    assert result.exit_code == 1 and "--format" in result.output
    (tmp_path / "notes.txt").write_text("x")
    result = runner.invoke(app, ["predict", str(model), str(tmp_path / "notes.txt")])
    assert result.exit_code == 1 and result.output.startswith("error:")


def test_consecutive_image_files_form_one_sequence(tmp_path):
    from PIL import Image

    from tinyplaces.datasets import load_inputs

    files = []
    for i in range(3):
        f = tmp_path / f"f{i}.jpeg"
        Image.new("L", (64, 48), 40 * i).save(f)
        files.append(str(f))
    folder = tmp_path / "more"
    folder.mkdir()
    Image.new("L", (64, 48), 9).save(folder / "g.jpeg")
    index = load_inputs(files[:2] + [str(folder)] + files[2:])
    assert index.lengths().tolist() == [2, 1, 1]


def test_a_model_file_of_another_estimator_is_a_clear_error(tmp_path):
    from tinyplaces import GaussianBernoulliRBM, save
    from tinyplaces.experiments.reproduce import check_sources
    from tinyplaces.tasks import predict_frames

    rbm_file = save(GaussianBernoulliRBM(n_components=2), tmp_path / "rbm.safetensors")
    with pytest.raises(ValueError, match="holds a GaussianBernoulliRBM, not a PlaceRecogn"):
        list(predict_frames(rbm_file, [str(rbm_file)]))
    report = tmp_path / "report.txt"
    report.write_text("x")
    with pytest.raises(ValueError, match="is a file; the report needs a folder"):
        check_sources(out=report)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        save(GaussianBernoulliRBM(), tmp_path / "missing" / "m.safetensors")


def test_predict_needs_no_labels(model, tiny_world, tmp_path):  # noqa: F811
    """Every image of a COLD run is predicted, listed in places.lst or not, and a COLD
    tar outside any lab folder or a plain tar of images is read as it is."""
    import shutil
    import tarfile
    import warnings

    seq = tmp_path / "seq1_cloudy1"
    shutil.copytree(tiny_world / "saarbruecken" / "seq1_cloudy1", seq)
    lst = seq / "localization" / "places.lst"
    lines = lst.read_text().splitlines()
    lst.write_text("\n".join(lines[1:]) + "\n")  # one frame no longer listed
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no 'skipped' warning either
        out = runner.invoke(app, ["predict", str(model), str(seq), "--format", "jsonl"])
    assert out.exit_code == 0, out.output
    by_folder = [json.loads(x) for x in out.output.splitlines()]
    assert len(by_folder) == len(list((seq / "std_cam").glob("*.jpeg"))) == 40
    assert not any(row["decision"] == "skipped" for row in by_folder)

    cold_tar = tmp_path / "seq1_cloudy1.tar"
    with tarfile.open(cold_tar, "w") as tf:
        tf.add(seq, arcname="seq1_cloudy1")
    out = runner.invoke(app, ["predict", str(model), str(cold_tar), "--format", "jsonl",
                              "--temporal"])
    assert out.exit_code == 0, out.output
    by_tar = [json.loads(x) for x in out.output.splitlines()]
    assert [r["frame"].split("::")[1].rsplit("/", 1)[1] for r in by_tar] == \
        [r["frame"].rsplit("/", 1)[1] for r in by_folder]  # same frames, same time order
    out = runner.invoke(app, ["predict", str(model), str(seq), "--format", "jsonl",
                              "--temporal"])
    np.testing.assert_allclose([list(r["probabilities"].values()) for r in by_tar],
                               [list(json.loads(x)["probabilities"].values())
                                for x in out.output.splitlines()], atol=1e-5)

    plain = tmp_path / "plain.tar"
    with tarfile.open(plain, "w") as tf:
        for i, f in enumerate(frames(tiny_world)[:4]):
            tf.add(f, arcname=f"{'ab'[i % 2]}/{f.name}")
    from tinyplaces.datasets import load_inputs

    assert load_inputs([str(plain)]).lengths().tolist() == [2, 2]  # one run a folder
    out = runner.invoke(app, ["predict", str(model), str(plain)])
    assert out.exit_code == 0 and len(out.output.splitlines()) == 5, out.output


def test_predict_on_cold_as_downloaded_and_damaged_tars(model, tiny_world, tmp_path):  # noqa: F811
    """A folder of sequence tars (COLD as downloaded) is read tar by tar; omni_cam images
    beside std_cam are not frames of the run; a tar whose headers break off part-way warns
    and records it instead of silently dropping the rest."""
    import shutil
    import tarfile

    from tinyplaces.datasets import load_inputs

    seq = tmp_path / "seq1_cloudy1"
    shutil.copytree(tiny_world / "saarbruecken" / "seq1_cloudy1", seq)
    (seq / "omni_cam").mkdir()
    Image.new("L", (64, 64), 7).save(seq / "omni_cam" / "t1152292394.000000.jpeg")
    lab = tmp_path / "download" / "cold-saarbruecken"
    lab.mkdir(parents=True)
    with tarfile.open(lab / "seq1_cloudy1.tar", "w") as tf:
        tf.add(seq, arcname="seq1_cloudy1")
    index = load_inputs([str(tmp_path / "download")])
    assert index.lengths().tolist() == [40]       # std_cam only: one run of 40 frames
    assert all("/std_cam/" in m for m in index["member"])
    assert load_inputs([str(seq)]).lengths().tolist() == [40]
    out = runner.invoke(app, ["predict", str(model), str(tmp_path / "download")])
    assert out.exit_code == 0 and len(out.output.splitlines()) == 41, out.output

    data = bytearray((lab / "seq1_cloudy1.tar").read_bytes())
    start = 512 * 30                              # inside the member headers, past a few
    data[start:start + 512] = b"\xff" * 512
    damaged = tmp_path / "damaged.tar"
    damaged.write_bytes(bytes(data))
    # its places.lst (read before the damage) names the frames the tar lacks: each is
    # a frame, skipped, in its place in the run
    with pytest.warns(UserWarning, match=r"ends early \(tar headers unreadable.*\); 39 "
                                         r"frames that its places.lst names are missing"):
        index = load_inputs([str(damaged)])
    assert len(index) == 40 and index.lengths().tolist() == [40]
    assert len(index.skipped) == 1 and "ends early" in index.skipped[0]["reason"]
    out = runner.invoke(app, ["predict", str(model), str(damaged), "--format", "jsonl"])
    rows = [json.loads(line) for line in out.output.splitlines() if line.startswith("{")]
    assert out.exit_code == 0 and len(rows) == 40
    assert sum(r["decision"] == "skipped" for r in rows) == 39
    assert all("ends early" in r["error"] for r in rows if r["decision"] == "skipped")


def test_frames_without_timestamps_sort_as_numbers(tmp_path):
    from tinyplaces.datasets import load_inputs

    for i in (10, 2, 1):
        Image.new("L", (64, 48), i).save(tmp_path / f"frame_{i}.png")
    names = [s.rsplit("/", 1)[1] for s in load_inputs([str(tmp_path)])["source"]]
    assert names == ["frame_1.png", "frame_2.png", "frame_10.png"]
