"""load_rosbag: ROS 1 and ROS 2 bags (mcap, sqlite3) read without ROS, frames bit for bit."""

import io
import warnings

import numpy as np
import pytest
from bag_helpers import KINDS, bag_path, compressed, image, string, typestore, write_bag
from PIL import Image

from tinyplaces.datasets import FrameSkippedWarning, load_cold, load_rosbag
from tinyplaces.datasets import rosbag as rb
from tinyplaces.exceptions import InputError
from tinyplaces.preprocessing import TinyImages, tiny_image
from tinyplaces.preprocessing.tiny import tiny_frame

CAM, CAM_T = "/camera/image_raw/compressed", "sensor_msgs/msg/CompressedImage"
RAW_T = "sensor_msgs/msg/Image"
STR_T = "std_msgs/msg/String"
T0 = 1_700_000_000_000_000_000


def _jpeg(value, size=(160, 120), seed=0):
    rng = np.random.default_rng(seed)
    arr = np.clip(value + rng.normal(0, 30, (size[1], size[0], 3)), 0, 255).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="JPEG", quality=85)
    return buf.getvalue()


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A simulated run of 12 frames at 160x120 (the JPEG fast path decodes at 1/2 scale)."""
    from tinyplaces.sim import simulate

    return simulate(tmp_path_factory.mktemp("world"), labs=["saarbruecken"],
                    sequences=["seq1_cloudy1"], image_size=(160, 120), max_frames=12,
                    n_jobs=1)


@pytest.mark.parametrize("kind", KINDS)
def test_simulated_bags_give_the_tiny_images_of_the_jpeg_files_bit_for_bit(world, tmp_path,
                                                                          kind):
    from tinyplaces.sim.bags import write_sequence_bag

    seq = world / "sim-saarbruecken" / "seq1_cloudy1"
    storage = "sqlite3" if kind == "ros2-sqlite3" else "mcap"
    bag = write_sequence_bag(seq, bag_path(tmp_path, kind), kind[:4], storage=storage)
    idx, cold = load_rosbag(bag), load_cold(world)
    assert len(idx) == len(cold) == 12
    assert np.array_equal(TinyImages().transform(idx), TinyImages().transform(cold))
    assert np.array_equal(TinyImages(fast=False).transform(idx),
                          TinyImages(fast=False).transform(cold))
    assert idx["label"].tolist() == cold["label"].tolist()           # from /place
    assert idx["category"].tolist() == cold["category"].tolist()
    assert np.allclose(idx["timestamp"], cold["timestamp"], atol=1e-6, rtol=0)
    for col in ("x", "y", "heading"):                                 # from /pose
        assert np.allclose(idx[col], cold[col], atol=1e-12), col
    assert idx.lengths().tolist() == [12]
    # a frame read alone is the same as in a batch, and its bytes are the file's
    first = cold["source"][0]
    assert np.array_equal(tiny_image(idx["source"][0], idx["member"][0]), tiny_image(first))
    from tinyplaces.datasets import read_frame_bytes

    assert read_frame_bytes(idx["source"][0], idx["member"][0]) == open(first, "rb").read()
    if kind != "ros1":  # a ROS 2 storage file given alone reads like its folder
        (storage_file,) = [p for p in bag.iterdir() if p.suffix in (".mcap", ".db3")]
        assert np.array_equal(TinyImages().transform(load_rosbag(storage_file)),
                              TinyImages().transform(idx))


def _raw_frames():
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    rgba = np.dstack([rgb, rng.integers(0, 256, (48, 64), dtype=np.uint8)])
    gray = rng.integers(0, 256, (48, 64), dtype=np.uint8)
    return rgb, rgba, gray


@pytest.mark.parametrize("kind", KINDS)
def test_raw_images_of_every_encoding_equal_their_lossless_frames(tmp_path, kind):
    ts = typestore(kind)
    rgb, rgba, gray = _raw_frames()
    cases = [  # (message, the frame as an array tiny_frame reads)
        (image(ts, kind, gray, "mono8", T0), gray),
        (image(ts, kind, gray.astype(np.uint16) * 257, "mono16", T0 + 1), gray),
        (image(ts, kind, gray.astype(np.uint16) * 257, "mono16", T0 + 2, bigendian=True),
         gray),
        (image(ts, kind, rgb, "rgb8", T0 + 3), rgb),
        (image(ts, kind, rgb[..., ::-1], "bgr8", T0 + 4), rgb),
        (image(ts, kind, rgba, "rgba8", T0 + 5), rgba),
        (image(ts, kind, rgba[..., [2, 1, 0, 3]], "bgra8", T0 + 6), rgba),
        (image(ts, kind, rgb, "rgb8", T0 + 7, pad=5), rgb),   # rows padded: step > width
        (image(ts, kind, gray, "8UC1", T0 + 8), gray),       # what some drivers call mono8
    ]
    bag = write_bag(bag_path(tmp_path, kind), kind,
                    [("/cam", RAW_T, msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec,
                      msg) for msg, _ in cases])
    idx = load_rosbag(bag)
    X = TinyImages().transform(idx)
    want = np.stack([tiny_frame(f).ravel() for _, f in cases]).astype(np.float32) / 255
    assert np.array_equal(X, want)
    # mono16 is scaled like a 16-bit file: a 16-bit (x257) copy gives the 8-bit levels
    assert np.array_equal(X[1], X[0]) and np.array_equal(X[2], X[0])


@pytest.mark.parametrize("encoding", ["bayer_rggb8", "yuv422", "32FC1", "16UC1"])
def test_other_encodings_are_refused_naming_them(tmp_path, encoding):
    ts = typestore("ros1")
    msg = image(ts, "ros1", np.zeros((4, 8), np.uint8), encoding, T0)
    bag = write_bag(tmp_path / "a.bag", "ros1", [("/cam", RAW_T, T0, msg)])
    with pytest.raises(InputError, match=f"encoding '{encoding}' is not read.*mono8"):
        load_rosbag(bag)


def test_depth_compressed_images_are_refused(tmp_path):
    ts = typestore("ros1")
    msg = compressed(ts, "ros1", _jpeg(100), T0, fmt="16UC1; compressedDepth png")
    bag = write_bag(tmp_path / "a.bag", "ros1", [("/depth", CAM_T, T0, msg)])
    with pytest.raises(InputError, match="compressedDepth png' is not read"):
        load_rosbag(bag)


def test_png_compressed_images_and_an_empty_format(tmp_path):
    ts = typestore("ros1")
    rgb = _raw_frames()[0]
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG")
    msgs = [("/cam", CAM_T, T0, compressed(ts, "ros1", buf.getvalue(), T0, fmt="png")),
            ("/cam", CAM_T, T0 + 1, compressed(ts, "ros1", buf.getvalue(), T0 + 1, fmt=""))]
    idx = load_rosbag(write_bag(tmp_path / "a.bag", "ros1", msgs))
    want = tiny_frame(rgb).ravel().astype(np.float32) / 255
    assert np.array_equal(TinyImages().transform(idx), np.stack([want, want]))


def test_one_camera_topic_is_taken_several_are_listed(tmp_path):
    ts = typestore("ros1")
    jpeg = _jpeg(120)
    msgs = [("/front", CAM_T, T0, compressed(ts, "ros1", jpeg, T0)),
            ("/rear", RAW_T, T0 + 5, image(ts, "ros1", np.zeros((6, 8), np.uint8), "mono8",
                                           T0 + 5)),
            ("/note", STR_T, T0, string(ts, "hello"))]
    bag = write_bag(tmp_path / "a.bag", "ros1", msgs)
    with pytest.raises(InputError, match=r"2 camera topics: /front \(CompressedImage\), "
                                         r"/rear \(Image\)"):
        load_rosbag(bag)
    assert load_rosbag(bag, topic="/front")["member"].tolist() == [f"/front@{T0}"]
    with pytest.raises(InputError, match="its topic '/note' is a std_msgs/msg/String "
                                         "topic, not a camera"):
        load_rosbag(bag, topic="/note")
    with pytest.raises(InputError, match="it has no topic '/side'; its camera topics are"):
        load_rosbag(bag, topic="/side")
    only_text = write_bag(tmp_path / "b.bag", "ros1", msgs[2:])
    with pytest.raises(InputError, match="has no camera topic"):
        load_rosbag(only_text)


def test_frames_in_header_stamp_order_and_gaps_start_sequences(tmp_path):
    ts = typestore("ros2-mcap")
    # recorded out of stamp order (a driver's queue), and a 5 s gap after the 3rd frame
    stamps = [T0 + 200_000_000, T0, T0 + 400_000_000, T0 + 5_400_000_000,
              T0 + 5_600_000_000]
    recorded = [T0 + 10**9 + k for k in range(5)]
    msgs = [(CAM, CAM_T, r, compressed(ts, "ros2", _jpeg(40 * k, seed=k), s))
            for k, (s, r) in enumerate(zip(stamps, recorded, strict=True))]
    bag = write_bag(tmp_path / "run", "ros2-mcap", msgs)
    idx = load_rosbag(bag)
    assert np.array_equal(np.diff(idx["timestamp"]) > 0, [True] * 4)
    assert idx["member"].tolist() == [f"{CAM}@{recorded[k]}" for k in (1, 0, 2, 3, 4)]
    assert idx.lengths().tolist() == [5]
    split = load_rosbag(bag, max_gap=1.0)
    assert split.lengths().tolist() == [3, 2]
    assert split["sequence"].tolist() == ["run/1"] * 3 + ["run/2"] * 2
    with pytest.raises(InputError, match="max_gap"):
        load_rosbag(bag, max_gap=0)
    # tiny images follow the index order, whatever order the bag holds them in
    X = TinyImages().transform(idx)
    assert np.array_equal(X[0], tiny_image(_jpeg(40, seed=1)).ravel() / np.float32(255))


def _labelled_bag(tmp_path, with_place=True):
    ts = typestore("ros1")
    msgs = []
    for k in range(6):
        t = T0 + k * 200_000_000
        if with_place and k in (1, 4):
            msgs.append(("/place", STR_T, t, string(ts, "CR-A" if k == 1 else "2PO1-A")))
        msgs.append((CAM, CAM_T, t, compressed(ts, "ros1", _jpeg(30 * k, seed=k), t)))
    return write_bag(tmp_path / "lab.bag", "ros1", msgs)


def test_labels_from_a_string_topic(tmp_path):
    bag = _labelled_bag(tmp_path)
    with pytest.warns(FrameSkippedWarning, match="no label on /place yet"):
        idx = load_rosbag(bag)                       # /place is read by default
    assert idx["label"].tolist() == ["CR-A"] * 3 + ["2PO1-A"] * 2
    assert idx["category"].tolist() == ["CR"] * 3 + ["2PO"] * 2
    assert [r["member"] for r in idx.skipped] == [f"{CAM}@{T0}"]
    assert idx.skipped[0]["timestamp"] == pytest.approx(T0 / 1e9)
    with pytest.raises(InputError, match="label topic '/camera/image_raw/compressed' is a "
                                         "sensor_msgs/msg/CompressedImage topic"):
        load_rosbag(bag, labels=CAM)
    (tmp_path / "x").mkdir()
    unlabelled = load_rosbag(_labelled_bag(tmp_path / "x", with_place=False))
    assert unlabelled["label"].tolist() == [""] * 6 and not unlabelled.skipped


def test_labels_from_a_csv_of_intervals(tmp_path):
    bag = _labelled_bag(tmp_path, with_place=False)
    t0 = T0 / 1e9
    csv = tmp_path / "rooms.csv"
    csv.write_text(f"start,end,label\n{t0 - 1},{t0 + 0.5},CR-A\n# a comment\n"
                   f"{t0 + 0.5},{t0 + 0.9},KT-A\n")
    with pytest.warns(FrameSkippedWarning, match="outside every interval"):
        idx = load_rosbag(bag, labels=csv)
    assert idx["label"].tolist() == ["CR-A"] * 3 + ["KT-A"] * 2   # [start, end)
    assert len(idx.skipped) == 1 and idx.skipped[0]["member"].endswith(str(T0 + 10**9))
    csv.write_text("0,10,CR-A\n")                     # relative times: no frame inside
    with pytest.raises(InputError, match="No frame falls in an interval.*header stamps"):
        load_rosbag(bag, labels=csv)
    csv.write_text("0,10,CR-A\n5,20,KT\n")
    with pytest.raises(InputError, match="lines 1 and 2 overlap"):
        load_rosbag(bag, labels=csv)
    csv.write_text("start,end,label\n3,x,CR\n")
    with pytest.raises(InputError, match="line 2: expected start,end,label"):
        load_rosbag(bag, labels=csv)
    with pytest.raises(InputError, match="neither a CSV file.*nor a topic"):
        load_rosbag(bag, labels=tmp_path / "missing.csv")


def test_corrupt_messages_are_skipped_frames_with_their_stamp(tmp_path):
    ts = typestore("ros1")
    msgs = [(CAM, CAM_T, T0, compressed(ts, "ros1", _jpeg(50), T0)),
            (CAM, CAM_T, T0 + 1, b"\x01\x02"),                        # does not deserialize
            (CAM, CAM_T, T0 + 2, compressed(ts, "ros1", b"not a jpeg", T0 + 2)),
            (CAM, CAM_T, T0 + 3, compressed(ts, "ros1", _jpeg(90), T0 + 3))]
    bag = write_bag(tmp_path / "a.bag", "ros1", msgs)
    with pytest.warns(FrameSkippedWarning, match=f"{CAM}@{T0 + 1}: cannot decode"):
        idx = load_rosbag(bag)
    assert len(idx) == 3 and idx.skipped[0]["timestamp"] == pytest.approx((T0 + 1) / 1e9)
    reader = TinyImages(on_error="skip")
    with pytest.warns(FrameSkippedWarning, match=f"{CAM}@{T0 + 2}: cannot decode"):
        X = reader.transform(idx)
    assert X.shape == (2, 768)
    assert [(r["position"], r["member"]) for r in reader.skipped_] == [(1, f"{CAM}@{T0 + 2}")]
    with pytest.raises(InputError, match=f"Cannot make a tiny image of .*@{T0 + 2}"):
        TinyImages().transform(idx)
    # a frame asked for that the bag does not hold
    ghost = idx[[0]]
    ghost = type(idx)({**ghost.to_dict(), "member": [f"{CAM}@{T0 + 99}"]})
    with pytest.warns(FrameSkippedWarning, match=f"cannot read: no message {CAM}@{T0 + 99}"):
        assert TinyImages(on_error="skip").transform(ghost).shape == (0, 768)


def test_a_message_of_an_encoding_not_read_is_a_skipped_frame_among_good_ones(tmp_path):
    # one corrupt encoding field stopped the whole bag ('mono\x008', message 4 of 6)
    ts = typestore("ros1")
    gray = np.full((24, 32), 90, np.uint8)
    msgs = [("/cam", RAW_T, T0 + i, image(ts, "ros1", gray, "mono\x008" if i == 3 else
                                          "mono8", T0 + i)) for i in range(6)]
    bag = write_bag(tmp_path / "a.bag", "ros1", msgs)
    with pytest.warns(FrameSkippedWarning, match=rf"/cam@{T0 + 3}: Image encoding "
                                                 r"'mono\\x008' is not read"):
        idx = load_rosbag(bag)
    assert len(idx) == 5 and len(idx.skipped) == 1
    assert idx.skipped[0]["timestamp"] == pytest.approx((T0 + 3) / 1e9)
    assert TinyImages().transform(idx).shape == (5, 768)


def test_a_folder_s_unreadable_bag_is_a_record_and_the_others_are_read(tmp_path):
    from tinyplaces.datasets import load_inputs

    ts = typestore("ros1")
    (tmp_path / "bags").mkdir()
    write_bag(tmp_path / "bags" / "a.bag", "ros1",
              [(CAM, CAM_T, T0 + i, compressed(ts, "ros1", _jpeg(50 + i), T0 + i))
               for i in range(3)])
    (tmp_path / "bags" / "b.bag").write_bytes(b"#ROSBAG V2.0\ngarbage")   # cut off
    with pytest.warns(FrameSkippedWarning, match=r"b\.bag is not a readable ROS bag: .*"
                                                 r"`rosbag reindex`\): not read"):
        idx = load_inputs([str(tmp_path / "bags")])
    assert len(idx) == 3 and [r["source"] for r in idx.skipped] == [
        str(tmp_path / "bags" / "b.bag")]
    # a bag of labels alone (no camera topic) beside it: a record too, not an error
    (tmp_path / "bags" / "b.bag").unlink()
    write_bag(tmp_path / "bags" / "c.bag", "ros1", [("/place", STR_T, T0, string(ts, "CR"))])
    with pytest.warns(FrameSkippedWarning, match=r"c\.bag has no camera topic \(its topics "
                                                 r"are \['/place'\]\): not read"):
        idx = load_inputs([str(tmp_path / "bags")])
    assert len(idx) == 3 and len(idx.skipped) == 1
    # a topic one bag lacks: that bag a record; a topic none has: the error (a typo)
    write_bag(tmp_path / "bags" / "d.bag", "ros1",
              [("/front", CAM_T, T0, compressed(ts, "ros1", _jpeg(60), T0))])
    with pytest.warns(FrameSkippedWarning) as caught:
        idx = load_inputs([str(tmp_path / "bags")], topic="/front")
    assert len(idx) == 1
    text = " ".join(str(w.message) for w in caught)
    assert "a.bag has no camera topic '/front'" in text and "c.bag has no camera" in text
    with pytest.raises(InputError, match="it has no topic '/typo'"):
        load_inputs([str(tmp_path / "bags")], topic="/typo")
    # a bag whose camera is a depth camera (an encoding not read): a record too
    (tmp_path / "bags" / "d.bag").unlink()
    write_bag(tmp_path / "bags" / "e.bag", "ros1",
              [("/depth", RAW_T, T0, image(ts, "ros1", np.zeros((4, 8), np.uint16), "16UC1",
                                           T0))])
    with pytest.warns(FrameSkippedWarning) as caught:
        idx = load_inputs([str(tmp_path / "bags")])
    assert len(idx) == 3
    assert "e.bag topic /depth: Image encoding '16UC1' is not read" in " ".join(
        str(w.message) for w in caught)


@pytest.mark.parametrize("compression", ["bz2", "lz4"])
def test_compressed_ros1_chunks(tmp_path, compression):
    ts = typestore("ros1")
    jpegs = [_jpeg(30 * k, seed=k) for k in range(6)]
    msgs = [(CAM, CAM_T, T0 + k, compressed(ts, "ros1", j, T0 + k))
            for k, j in enumerate(jpegs)]
    idx = load_rosbag(write_bag(tmp_path / "c.bag", "ros1", msgs, compression=compression))
    want = np.stack([tiny_image(j).ravel() for j in jpegs]) / np.float32(255)
    assert np.array_equal(TinyImages().transform(idx), want)


def test_messages_at_the_same_time_are_told_apart(tmp_path):
    ts = typestore("ros1")
    a, b = _jpeg(40, seed=1), _jpeg(200, seed=2)
    msgs = [(CAM, CAM_T, T0, compressed(ts, "ros1", a, T0)),
            (CAM, CAM_T, T0, compressed(ts, "ros1", b, T0 + 1))]
    idx = load_rosbag(write_bag(tmp_path / "a.bag", "ros1", msgs))
    assert idx["member"].tolist() == [f"{CAM}@{T0}", f"{CAM}@{T0}#1"]
    X = TinyImages().transform(idx)
    assert np.array_equal(X, np.stack([tiny_image(a).ravel(), tiny_image(b).ravel()])
                          / np.float32(255))


def test_a_bag_is_read_once_per_batch_not_once_per_frame(tmp_path, monkeypatch):
    ts = typestore("ros1")
    msgs = [(CAM, CAM_T, T0 + k, compressed(ts, "ros1", _jpeg(20 * k, seed=k), T0 + k))
            for k in range(10)]
    bag = write_bag(tmp_path / "a.bag", "ros1", msgs)
    idx = load_rosbag(bag)
    opened, passes = [], []
    real_init, real_messages = rb._Bag.__init__, rb._Bag.messages

    def init(self, path):
        opened.append(path)
        real_init(self, path)

    def messages(self, *a, **k):
        passes.append(a)
        return real_messages(self, *a, **k)

    monkeypatch.setattr(rb._Bag, "__init__", init)
    monkeypatch.setattr(rb._Bag, "messages", messages)
    TinyImages(n_jobs=1).transform(idx)
    assert opened == [] and len(passes) == 1     # kept open since load_rosbag, one pass
    bag.write_bytes(bag.read_bytes())            # rewritten: opened anew
    import os

    os.utime(bag, ns=(1, 1))
    TinyImages(n_jobs=1).transform(idx)
    assert len(opened) == 1 and len(passes) == 2


def test_not_a_bag_and_missing_rosbags(tmp_path, monkeypatch):
    (tmp_path / "x.txt").write_text("hi")
    with pytest.raises(InputError, match="is not a ROS bag"):
        load_rosbag(tmp_path / "x.txt")
    with pytest.raises(FileNotFoundError, match="No ROS bag"):
        load_rosbag(tmp_path / "none.bag")
    (tmp_path / "bad.bag").write_bytes(b"#ROSBAG V2.0\ngarbage")
    with pytest.raises(InputError, match="is not a readable ROS bag"):
        load_rosbag(tmp_path / "bad.bag")
    import builtins

    real_import = builtins.__import__

    def no_rosbags(name, *args, **kwargs):
        if name.startswith("rosbags"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_rosbags)
    bag = tmp_path / "other.bag"
    bag.write_bytes(b"")
    with pytest.raises(InputError, match=r"pip install 'tinyplaces\[ros\]'"):
        with warnings.catch_warnings():
            load_rosbag(bag)
