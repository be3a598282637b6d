"""The commands on ROS bags: train, evaluate, predict and tinyfy read bags like folders."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from test_train import FAST, model, monkeypatch_session, tiny_world  # noqa: F401 (fixtures)
from typer.testing import CliRunner

pytest.importorskip("rosbags", reason="the rosbags library (tinyplaces[ros]) is not installed")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "datasets"))  # bag_helpers

from bag_helpers import compressed, typestore, write_bag  # noqa: E402

from tinyplaces.cli import app  # noqa: E402
from tinyplaces.sim.bags import write_sequence_bag  # noqa: E402

runner = CliRunner()


@pytest.fixture(scope="module")
def bags(tiny_world, tmp_path_factory):  # noqa: F811
    """The two runs of the tiny world as ROS 1 bags, and the cloudy run as ROS 2 (mcap and
    sqlite3)."""
    out = tmp_path_factory.mktemp("bags")
    runs = tiny_world / "saarbruecken"
    (out / "ros1").mkdir()
    return {
        "ros1": [write_sequence_bag(runs / s, out / "ros1" / f"{s}.bag", "ros1")
                 for s in ("seq1_cloudy1", "seq1_night1")],
        "mcap": write_sequence_bag(runs / "seq1_cloudy1", out / "cloudy_mcap", "ros2"),
        "db3": write_sequence_bag(runs / "seq1_cloudy1", out / "cloudy_db3", "ros2",
                                  storage="sqlite3"),
        "folder": out / "ros1",
    }


def _predict(model, *inputs, extra=()):  # noqa: F811
    res = runner.invoke(app, ["predict", str(model), *map(str, inputs), "--temporal",
                              "--format", "jsonl", *extra])
    assert res.exit_code == 0, res.output
    return [json.loads(line) for line in res.output.splitlines()
            if line.startswith("{")]


def test_predict_gives_the_same_on_ros1_ros2_bags_and_the_jpeg_files(model, tiny_world,  # noqa: F811
                                                                       bags):
    files = _predict(model, tiny_world / "saarbruecken" / "seq1_cloudy1")
    assert len(files) == 40
    for bag in (bags["ros1"][0], bags["mcap"], bags["db3"]):
        rows = _predict(model, bag)
        assert [r["decision"] for r in rows] == [r["decision"] for r in files]
        assert [r["probabilities"] for r in rows] == [r["probabilities"] for r in files]
        assert rows[0]["frame"].startswith(f"{bag}::/camera/image_raw/compressed@")


def test_train_and_evaluate_on_bags(bags, tmp_path, monkeypatch_session):  # noqa: F811
    out = tmp_path / "m.tp"
    res = runner.invoke(app, ["train", str(bags["folder"]), "-o", str(out), *FAST])
    assert res.exit_code == 0, res.output
    assert "80 frames" in res.output and "CR, KT, PA" in res.output   # labels from /place
    res = runner.invoke(app, ["evaluate", str(out), str(bags["ros1"][1]), "--json"])
    assert res.exit_code == 0, res.output
    result = json.loads(res.output)
    assert result["n_frames"] == 40 and result["temporal"] is not None
    # labels from a CSV of intervals instead (stamps of the tiny world: 1152292394 + 0.2 i)
    csv = tmp_path / "rooms.csv"
    csv.write_text("start,end,label\n1152292390,1152292396,CR\n1152292396,1152292402,PA\n")
    res = runner.invoke(app, ["evaluate", str(out), str(bags["mcap"]), "--labels", str(csv),
                              "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["n_frames"] == 40
    res = runner.invoke(app, ["evaluate", str(out), str(bags["mcap"]), "--lab", "freiburg"])
    assert res.exit_code == 1 and "is a ROS bag: --lab" in res.output


def test_a_bag_without_labels_is_one_line_for_train(bags, tmp_path):
    ts = typestore("ros1")
    jpeg = bags["ros1"][0]  # any bytes of a real JPEG
    from tinyplaces.datasets import load_rosbag, read_frame_bytes

    idx = load_rosbag(jpeg)
    data = read_frame_bytes(idx["source"][0], idx["member"][0])
    bag = write_bag(tmp_path / "nolabel.bag", "ros1",
                    [("/cam", "sensor_msgs/msg/CompressedImage", 10**18 + k,
                      compressed(ts, "ros1", data, 10**18 + k)) for k in range(3)])
    res = runner.invoke(app, ["train", str(bag), "-o", str(tmp_path / "m.tp"), *FAST])
    assert res.exit_code == 1
    assert res.output.strip().splitlines() == [
        f"error: {bag} holds no labelled frame: its bags have no /place topic "
        "(std_msgs/String); give the rooms as a CSV of start,end,label intervals or a "
        "std_msgs/String topic (--labels)."]
    # beside labelled bags, it would have been trained as a room named ""
    folder = tmp_path / "mixed"
    folder.mkdir()
    for b in bags["ros1"]:
        (folder / b.name).write_bytes(b.read_bytes())
    (folder / bag.name).write_bytes(bag.read_bytes())
    res = runner.invoke(app, ["train", str(folder), "-o", str(tmp_path / "m.tp"), *FAST])
    assert res.exit_code == 1 and len(res.output.strip().splitlines()) == 1, res.output
    assert f"{folder / bag.name} holds no labelled frame where the other bags" in res.output


def test_predict_on_folders_of_bags_and_several_camera_topics(model, bags, tmp_path,  # noqa: F811
                                                              tiny_world):  # noqa: F811
    rows = _predict(model, bags["folder"])                     # a folder of bags only
    assert len(rows) == 80
    assert rows[40]["frame"].startswith(str(bags["ros1"][1]))
    # a folder holding images and bags: the images, and a warning about the bags
    mixed = tmp_path / "mixed"
    (mixed / "std_cam").mkdir(parents=True)
    for f in sorted((tiny_world / "saarbruecken" / "seq1_cloudy1" / "std_cam").iterdir())[:3]:
        (mixed / "std_cam" / f.name).write_bytes(f.read_bytes())
    (mixed / "run.bag").write_bytes(bags["ros1"][0].read_bytes())
    res = runner.invoke(app, ["predict", str(model), str(mixed)])
    assert res.exit_code == 0, res.output
    assert "warning:" in res.output and "ROS bags: the bags are left out" in res.output
    assert len([x for x in res.output.splitlines() if x.endswith(("0", "1"))]) == 3
    # two camera topics: the error lists them, --topic chooses
    from tinyplaces.datasets import load_rosbag, read_frame_bytes

    idx = load_rosbag(bags["ros1"][0])
    data = [read_frame_bytes(s, m) for s, m in zip(idx["source"], idx["member"], strict=True)]
    ts = typestore("ros1")
    msgs = []
    for k, d in enumerate(data[:4]):
        t = 10**18 + k * 10**8
        msgs += [("/front", "sensor_msgs/msg/CompressedImage", t, compressed(ts, "ros1", d, t)),
                 ("/rear", "sensor_msgs/msg/CompressedImage", t, compressed(ts, "ros1", d, t))]
    two = write_bag(tmp_path / "two.bag", "ros1", msgs)
    res = runner.invoke(app, ["predict", str(model), str(two)])
    assert res.exit_code == 1 and "2 camera topics: /front (CompressedImage), /rear" in \
        res.output
    assert len(_predict(model, two, extra=["--topic", "/rear"])) == 4


def test_predict_max_gap_starts_a_new_run_of_the_filter_as_the_node_does(model, bags,  # noqa: F811
                                                                          tiny_world):  # noqa: F811
    """--max-gap: the node's runs, offline. Longer than the whole run: the same as
    without; shorter than the frames' spacing: every frame a run of its own, the filter's
    first step on that frame's probabilities."""
    from tinyplaces import load

    bag = bags["ros1"][0]
    whole = _predict(model, bag)
    assert _predict(model, bag, extra=["--max-gap", "1e9"]) == whole
    alone = _predict(model, bag, extra=["--max-gap", "1e-6"])
    # no frame here is novel (a novel frame would be passed over, not a run's first step)
    assert "novel" not in {r["decision"] for r in alone}
    hmm = load(model).hmm_
    for got, row in zip(alone, _predict_single(model, bag), strict=True):
        want = hmm.reset().update(np.array(list(row["probabilities"].values())))
        np.testing.assert_allclose(list(got["probabilities"].values()), want, atol=1e-6)
    assert alone[0] == whole[0] and alone != whole
    # the same run as COLD files: their stamps are in their names
    files = _predict(model, tiny_world / "saarbruecken" / "seq1_cloudy1",
                     extra=["--max-gap", "1e-6"])
    assert [r["probabilities"] for r in files] == [r["probabilities"] for r in alone]
    for bad in ("0", "-5", "nan"):
        res = runner.invoke(app, ["predict", str(model), str(bag), "--temporal",
                                  "--max-gap", bad])
        assert res.exit_code == 1 and "--max-gap must be a positive number" in res.output
    res = runner.invoke(app, ["predict", str(model), str(bag), "--max-gap", "2"])
    assert res.exit_code == 1 and "give --temporal too" in res.output
    # a typo in --topic on a folder of bags is an error, not every bag skipped
    res = runner.invoke(app, ["predict", str(model), str(bags["folder"]), "--topic", "/typo"])
    assert res.exit_code == 1 and "it has no topic '/typo'" in res.output


def test_predict_max_gap_equals_the_online_loop_around_a_frame_it_cannot_read(model, bags,  # noqa: F811
                                                                            tmp_path):
    """A frame that cannot be decoded is no run's end or start offline either: the runs
    are split over the frames read, as OnlineRecognizer (the node) does."""
    from tinyplaces import load
    from tinyplaces.datasets import load_rosbag, read_frame_bytes
    from tinyplaces.recognition import OnlineRecognizer

    idx = load_rosbag(bags["ros1"][0])
    data = [read_frame_bytes(s, m) for s, m in zip(idx["source"], idx["member"], strict=True)]
    data = data[:8]
    data[2] = b"not a jpeg"                      # at 2 s; the frames 1 s apart
    ts = typestore("ros1")
    t0 = 10**18
    bag = write_bag(tmp_path / "gap.bag", "ros1", [
        ("/cam", "sensor_msgs/msg/CompressedImage", t0 + k * 10**9,
         compressed(ts, "ros1", d, t0 + k * 10**9)) for k, d in enumerate(data)])
    got = _predict(model, bag, extra=["--max-gap", "1.5"])
    online = OnlineRecognizer(load(model), max_gap=1.5)
    want = [online.step(d, k * 1.0) for k, d in enumerate(data)]
    assert [r["decision"] for r in got] == [r.decision for r in want]
    assert got[2]["decision"] == "skipped"
    for g, w in zip(got, want, strict=True):
        if w.posterior is not None:
            np.testing.assert_allclose(list(g["probabilities"].values()), w.posterior,
                                       atol=2e-4)
    # the frame after the gap starts a run (the node resets there): not the run before
    whole = _predict(model, bag)
    assert got[:2] == whole[:2] and got[3] != whole[3]


def _predict_single(model, bag):  # noqa: F811
    res = runner.invoke(app, ["predict", str(model), str(bag), "--format", "jsonl"])
    assert res.exit_code == 0, res.output
    return [json.loads(line) for line in res.output.splitlines() if line.startswith("{")]


def test_tinyfy_a_bag(bags, tmp_path):
    res = runner.invoke(app, ["tinyfy", str(bags["mcap"]), str(tmp_path / "store"), "-q"])
    assert res.exit_code == 0, res.output
    assert "40 tiny images" in res.output and "layout rosbag" in res.output
    from tinyplaces.preprocessing import TinyImages, open_store

    store = open_store(tmp_path / "store")
    assert store.provenance["layout"] == "rosbag"
    assert store.index["label"].tolist()[:1] == ["CR-A"]           # from /place
    assert np.array_equal(store.X, TinyImages().transform(store.index))
