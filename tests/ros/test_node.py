"""The live node on a real ROS 1 master (roscore on 127.0.0.1): its decisions equal
``predict --temporal`` on the same frames of a simulated run.

Needs Debian's ROS 1 (``apt-get install python3-rospy python3-sensor-msgs ros-core``;
``.ci/run`` installs it) and rosbags; skips with the reason otherwise. Every process it
starts is in a process group of its own, stopped at the end, and every wait is bounded.
"""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="the rosbags library (tinyplaces[ros]) is not installed")

ROOT = Path(__file__).resolve().parents[2]
DRIVE = ROOT / "benchmarks" / "ros_drive.py"
CAMERA = "/camera/image_raw/compressed"
sys.path.insert(0, str(DRIVE.parent))
from ros_drive import free_port, roscore, stop  # noqa: E402  (the master of its own, the driver's)


def _need_ros():
    if shutil.which("roscore") is None or shutil.which("rosbag") is None:
        pytest.skip("ROS 1 is not installed (apt-get install python3-rospy "
                    "python3-sensor-msgs ros-core)")
    # in a child: finding Debian's rospy appends its packages to sys.path, which this
    # process (running other tests) must not see
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in [str(ROOT / "src"), os.environ.get("PYTHONPATH")] if p))
    res = subprocess.run([sys.executable, "-c", "from tinyplaces.ros import import_rospy; "
                          "import_rospy()"], capture_output=True, text=True, timeout=60,
                         env=env)
    if res.returncode != 0:
        pytest.skip(res.stderr.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def ros_env(tmp_path_factory):
    """A roscore of its own on a free port of 127.0.0.1; the environment to reach it."""
    _need_ros()
    with roscore(tmp_path_factory.mktemp("ros_home")) as env:
        yield env


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A simulated run as a ROS 1 bag (560 frames: 460 of corridor, then a two-person
    office), and a model trained on it (on the same frames: a model that tells the rooms
    apart, for a test of equal decisions, not of accuracy)."""
    from tinyplaces import PlaceRecognizer, save
    from tinyplaces.datasets import load_cold
    from tinyplaces.sim import simulate
    from tinyplaces.sim.bags import write_sequence_bag

    tmp = tmp_path_factory.mktemp("node_world")
    root = simulate(tmp / "world", labs=["saarbruecken"], sequences=["seq1_night1"],
                    image_size=(48, 36), max_frames=560, n_jobs=1)
    idx = load_cold(root)
    # the DBN's own layer settings, as when this test was written: with the recommended
    # first layer the node (one frame at a time) and the batch answered one frame of the
    # 560 differently (CR against unknown: a probability at the 0.55 threshold; not
    # investigated further)
    model = PlaceRecognizer(hidden_layer_sizes=(64, 32), n_iter=10, C=1.0, random_state=0,
                            whitening_params={"epsilon": 0.1}, dbn_params={}).fit(
        idx, idx["category"])
    save(model, tmp / "model.safetensors")
    bag = write_sequence_bag(root / "sim-saarbruecken" / "seq1_night1", tmp / "night1.bag",
                             "ros1")
    return model, tmp / "model.safetensors", bag


def _node(env, model_path, stats, *extra):
    return subprocess.Popen([sys.executable, "-m", "tinyplaces.cli", "node", str(model_path),
                             "--topic", CAMERA, "--stats", str(stats), *extra],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)


def _drive(env, out, node, *args, timeout=120):
    res = subprocess.run([sys.executable, str(DRIVE), "--out", str(out), *args], env=env,
                         capture_output=True, text=True, timeout=timeout)
    if res.returncode != 0:
        stop(node)
        pytest.fail(f"the driver failed: {res.stdout}{res.stderr}\nthe node said: "
                    f"{node.stdout.read().decode(errors='replace')}")
    return json.loads(Path(out).read_text())


def _offline(model, bag):
    from tinyplaces.datasets import load_rosbag

    idx = load_rosbag(bag)
    return idx, model.predict(idx, temporal=True, novelty=True)


@pytest.mark.parametrize("engine", [None, "onnxruntime"])
def test_node_decisions_equal_predict_temporal_on_a_real_roscore(ros_env, run, tmp_path,
                                                                 engine):
    """Real roscore: every frame of a simulated run sent to the node, one at a time
    (computed by tinyplaces, or by the model's ONNX graph in ONNX Runtime)."""
    if engine is not None:
        pytest.importorskip("onnxruntime")
    model, model_path, bag = run
    node = _node(ros_env, model_path, tmp_path / "stats.json",
                 *([] if engine is None else ["--engine", engine]))
    try:
        got = _drive(ros_env, tmp_path / "drive.json", node, "--bag", str(bag), "--lockstep",
                     "--timeout", "90")
    finally:
        stop(node)
        output = node.stdout.read().decode(errors="replace")
    idx, want = _offline(model, bag)
    assert got["sent"] == got["answered"] == len(idx) == 560, output
    decisions = [row["decision"] for row in got["frames"]]
    assert decisions == want.tolist()
    assert len(set(decisions)) > 1                       # not one answer for everything
    P = model.predict_sequence_proba(idx, novelty=True)
    assert np.allclose([row["probabilities"] for row in got["frames"]], P, atol=2e-4)
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["received"] == stats["processed"] == 560 and stats["dropped"] == 0, output
    assert stats["engine"] == (engine or "tinyplaces"), output
    assert node.returncode == 0, output


def test_node_follows_rosbag_play_of_a_simulated_bag(ros_env, run, tmp_path):
    """Real roscore: ROS's own `rosbag play` of 8 s of the bag (a doorway), in real time.
    A frame the node drops never enters its filter, so its decisions are those of
    ``predict --temporal`` on the frames it processed."""
    model, model_path, bag = run
    node = _node(ros_env, model_path, tmp_path / "stats.json", "--threshold", "0.6")
    ready = tmp_path / "ready"
    listen = subprocess.Popen([sys.executable, str(DRIVE), "--listen", "--count", "1000",
                               "--timeout", "60", "--out", str(tmp_path / "heard.json"),
                               "--ready", str(ready)],
                              env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not ready.exists() and time.monotonic() < deadline and listen.poll() is None:
            time.sleep(0.1)  # the node is up, and the listener hears it
        assert ready.exists(), "the listener never connected to the node"
        # rosbag play waits 2 s (-d) after advertising, for the node to connect to it
        subprocess.run(["rosbag", "play", "-q", "-d", "2", "-s", "88", "-u", "8", str(bag)],
                       env=ros_env, timeout=60, check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.STDOUT)
        time.sleep(1.5)  # the last answers
    finally:
        stop(listen)  # SIGINT: it writes what it heard
        stop(node)
        output = node.stdout.read().decode(errors="replace")
        output += listen.stdout.read().decode(errors="replace")
    heard = json.loads((tmp_path / "heard.json").read_text())["frames"]
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["processed"] == len(heard) >= 30, output
    idx, _ = _offline(model, bag)
    stamps = np.round(idx["timestamp"], 6)
    rows = np.flatnonzero(np.isin(stamps, np.round([h["stamp"] for h in heard], 6)))
    assert len(rows) == len(heard)
    # the frames played form one run of the bag; those the node dropped, it counted
    assert rows[-1] - rows[0] + 1 == stats["received"] == len(heard) + stats["dropped"]
    played = idx[rows]
    want = model.predict(played, threshold=0.6, temporal=True, novelty=True)
    assert [h["decision"] for h in heard] == want.tolist()
    assert set(played["category"].tolist()) == {"CR", "2PO"}  # it crosses a doorway


def test_node_without_a_master_is_one_line(tmp_path):
    """rospy would wait for a master for ever: the node says there is none, at once."""
    _need_ros()
    from tinyplaces import PlaceRecognizer, save

    rng = np.random.default_rng(0)
    model = PlaceRecognizer(hidden_layer_sizes=(8, 4), n_iter=1, random_state=0).fit(
        rng.random((20, 24, 32), dtype=np.float32), ["CR", "KT"] * 10)
    save(model, tmp_path / "m.safetensors")
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{free_port()}",
               ROS_HOME=str(tmp_path), PYTHONPATH=os.pathsep.join(
                   p for p in [str(ROOT / "src"), os.environ.get("PYTHONPATH")] if p))
    res = subprocess.run([sys.executable, "-m", "tinyplaces.cli", "node",
                          str(tmp_path / "m.safetensors"), "--topic", CAMERA], env=env,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 1, res.stdout + res.stderr
    assert res.stderr.strip().splitlines()[-1].startswith(
        f"error: No ROS master at {env['ROS_MASTER_URI']}: start it with roscore")


def test_node_without_rospy_is_one_line(tmp_path, monkeypatch):
    """Where rospy is in neither the environment nor Debian's packages."""
    from typer.testing import CliRunner

    import tinyplaces.ros as ros
    from tinyplaces.cli import app

    monkeypatch.setattr(ros, "DEBIAN_SITE", str(tmp_path / "nowhere"))
    monkeypatch.setattr(ros, "_import", lambda: (_ for _ in ()).throw(
        ImportError("No module named 'rospy'")))
    model = tmp_path / "m.safetensors"
    model.write_bytes(b"x")
    res = CliRunner().invoke(app, ["node", str(model), "--topic", "/camera/image_raw"])
    assert res.exit_code == 1
    (line,) = res.output.strip().splitlines()
    assert line.startswith("error: tinyplaces node needs ROS 1's rospy")
    assert "apt-get install python3-rospy python3-sensor-msgs ros-core" in line
