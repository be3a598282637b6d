"""OnlineRecognizer and FrameWorker: frame by frame, the decisions of predict(temporal=True)."""

import io
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from tinyplaces import PlaceRecognizer
from tinyplaces.datasets import FrameIndex
from tinyplaces.exceptions import InputError
from tinyplaces.preprocessing.tiny import tiny_frame
from tinyplaces.recognition import OnlineRecognizer
from tinyplaces.recognition.online import FrameWorker, LatestFrame, posterior_json

SMALL = {"hidden_layer_sizes": (24, 12), "n_iter": 3, "random_state": 0,
         "whitening_params": {"epsilon": 0.1}}
ROOMS = ("CR", "KT", "PA")


def _scene(room, rng, size=(160, 120)):
    """A room = where the bright band is, plus noise; an RGB frame (h, w, 3) uint8."""
    k = ROOMS.index(room)
    w, h = size
    base = np.full((h, w), 70.0)
    base[:, k * w // 3:(k + 1) * w // 3] = 190
    base += rng.normal(0, 45, (h, w))
    return np.repeat(np.clip(base, 0, 255).astype(np.uint8)[..., None], 3, axis=2)


def _jpeg(arr):
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="JPEG", quality=85)
    return buf.getvalue()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A fitted model and a test run of 60 JPEG files (room visits of 8-12 frames)."""
    rng = np.random.default_rng(0)
    folder = tmp_path_factory.mktemp("frames")
    train = [r for r in ROOMS for _ in range(40)]
    X = np.stack([tiny_frame(_scene(r, rng)) for r in train])  # (120, 24, 32) uint8
    model = PlaceRecognizer(**SMALL).fit(X, np.array(train), lengths=[40, 40, 40])
    labels = (["CR"] * 12 + ["KT"] * 8 + ["CR"] * 10 + ["PA"] * 12 + ["CR"] * 8
              + ["KT"] * 10)
    paths = []
    for i, room in enumerate(labels):
        p = folder / f"f{i:03d}.jpeg"
        p.write_bytes(_jpeg(_scene(room, rng)))
        paths.append(str(p))
    return model, paths


def _step_all(online, frames, stamps=None):
    stamps = stamps if stamps is not None else [0.2 * i for i in range(len(frames))]
    return [online.step(f, s) for f, s in zip(frames, stamps, strict=True)]


def test_online_decisions_equal_the_offline_temporal_ones(run):
    model, paths = run
    want = model.predict(paths, temporal=True, novelty=True)
    P = model.predict_sequence_proba(paths, novelty=True)
    online = OnlineRecognizer(model)
    got = _step_all(online, [open(p, "rb").read() for p in paths])   # the files' bytes
    assert [r.decision for r in got] == want.tolist()
    # float32 features: a frame alone and in a batch differ in the last bits (NumPy's
    # vector loops), which the DBN and softmax carry to ~3e-5 on some frames
    np.testing.assert_allclose(np.stack([r.posterior for r in got]), P, rtol=0, atol=2e-4)
    assert {r.decision for r in got} - {"unknown"}      # it does recognise rooms
    assert online.n_frames_ == len(paths)
    # the filter is the model's, copied: the model's own state was not touched
    model.hmm_.reset()
    assert not hasattr(model.hmm_, "_alpha") or model.hmm_._alpha is None
    # a second pass after reset() gives the same again; paths and arrays too
    online.reset()
    assert [r.decision for r in _step_all(online, paths)] == want.tolist()


def test_threshold_and_single_frame_decisions(run):
    model, paths = run
    for threshold in (0.0, 0.9):
        online = OnlineRecognizer(model, threshold=threshold, temporal=False)
        got = [r.decision for r in _step_all(online, paths)]
        assert got == model.predict(paths, threshold=threshold, novelty=True).tolist()
    assert OnlineRecognizer(model).threshold == model.threshold
    with pytest.raises(InputError, match="threshold"):
        OnlineRecognizer(model, threshold=1.5)


def test_gaps_and_stamps_going_back_start_a_new_run(run):
    model, paths = run
    stamps = [0.2 * i for i in range(30)] + [100 + 0.2 * i for i in range(30)]
    want = model.predict(paths, temporal=True, lengths=[30, 30], novelty=True)
    got = _step_all(OnlineRecognizer(model, max_gap=5.0), paths, stamps)
    assert [r.decision for r in got] == want.tolist()
    back = [0.2 * i for i in range(30)] * 2                   # a bag played twice
    got = _step_all(OnlineRecognizer(model), paths, back)
    assert [r.decision for r in got] == want.tolist()
    with pytest.raises(InputError, match="max_gap"):
        OnlineRecognizer(model, max_gap=-1)
    online = OnlineRecognizer(model)
    for stamp in ("8", float("nan"), True):   # a string failed in a comparison, NaN passed
        with pytest.raises(InputError, match="stamp must be the frame's time"):
            online.step(paths[0], stamp)


def test_a_corrupt_frame_is_skipped_and_the_filter_passes_over_it(run):
    model, paths = run
    frames = [open(p, "rb").read() for p in paths]
    frames[5] = b"not a jpeg"
    frames[9] = np.zeros((3, 4000), np.uint8)      # decodes, but is no frame: too small
    got = _step_all(OnlineRecognizer(model), frames)
    assert got[5].decision == "skipped" and got[5].posterior is None
    assert got[5].error.startswith("cannot decode: UnidentifiedImageError")
    assert got[9].decision == "skipped"
    assert got[9].error.startswith("the image is 4000 x 3 pixels: its centred 4:3 part")
    keep = [p for i, p in enumerate(paths) if i not in (5, 9)]
    want = model.predict(keep, temporal=True, novelty=True)
    assert [r.decision for i, r in enumerate(got) if i not in (5, 9)] == want.tolist()
    text = posterior_json(got[5])
    assert '"decision": "skipped"' in text and '"probabilities": null' in text
    with pytest.raises(InputError, match="takes encoded image bytes"):
        OnlineRecognizer(model).step(42)


def test_a_corrupt_frame_with_a_stamp_back_or_far_ahead_does_not_reset_the_filter(run):
    # the stamp of a frame that cannot be decoded is not a new run's start either
    model, paths = run
    frames = [open(p, "rb").read() for p in paths[:30]]
    want = [r.posterior for r in _step_all(OnlineRecognizer(model, max_gap=5.0), frames)]
    for bad_stamp in (0.0, 1e6):   # back to the start; beyond max_gap
        online = OnlineRecognizer(model, max_gap=5.0)
        got = _step_all(online, frames[:20])
        assert online.step(b"garbage", bad_stamp).decision == "skipped"
        got += [online.step(f, 0.2 * (20 + i)) for i, f in enumerate(frames[20:])]
        np.testing.assert_allclose(np.stack([r.posterior for r in got]), np.stack(want),
                                   rtol=0, atol=1e-6)


def test_novel_frames_are_answered_novel_and_carry_no_evidence(run):
    model, paths = run
    online = OnlineRecognizer(model)
    first = online.step(paths[0])
    white = np.full((120, 160, 3), 255, dtype=np.uint8)       # a blinded camera
    result = online.step(white)
    assert result.decision == "novel"
    # never accepted, whatever its probabilities (a low threshold accepts almost all)
    assert not result.accepted and result.posterior.max() >= 1 / len(model.classes_)
    low = OnlineRecognizer(model, temporal=False, threshold=1e-9).step(white)
    assert low.decision == "novel" and not low.accepted
    # the filter only predicted: the posterior is the last one moved by the transitions
    np.testing.assert_allclose(result.posterior, first.posterior @ model.hmm_.transmat_)
    assert OnlineRecognizer(model, novelty=False).step(white).decision != "novel"


def test_models_that_cannot_run_online(run):
    model, _ = run
    with pytest.raises(Exception, match="not fitted"):
        OnlineRecognizer(PlaceRecognizer())
    X = np.stack([tiny_frame(_scene(r, np.random.default_rng(1))) for r in ROOMS * 10])
    svm = PlaceRecognizer(head="svm", **SMALL).fit(X, np.array(ROOMS * 10))
    with pytest.raises(InputError, match="softmax"):
        OnlineRecognizer(svm)


def test_latest_frame_is_a_queue_of_one():
    slot = LatestFrame()
    assert slot.get(timeout=0.01) is None
    assert slot.put(1) is False and slot.put(2) is True and slot.put(3) is True
    assert slot.get() == 3 and slot.get(timeout=0.01) is None
    assert (slot.put_count, slot.dropped) == (3, 2)
    slot.close()
    assert slot.get() is None      # closed: returns at once


def _raw_message(arr):
    h, w = arr.shape[:2]
    return SimpleNamespace(encoding="rgb8", height=h, width=w, step=w * 3, is_bigendian=0,
                           data=arr.tobytes())


def test_worker_processes_messages_and_counts_the_frames_it_drops(run):
    model, paths = run
    rng = np.random.default_rng(5)
    arrays = [_scene(r, rng) for r in ["CR"] * 5 + ["PA"] * 5]
    # raw Image messages (as rospy gives them) through the default conversion
    got, done = [], threading.Event()

    def publish(result):
        got.append(result)
        if len(got) == len(arrays):
            done.set()

    worker = FrameWorker(OnlineRecognizer(model), publish).start()
    for k, arr in enumerate(arrays):
        worker.submit(_raw_message(arr), 0.2 * k)
        while len(got) <= k and worker.error is None:       # one at a time: no drop
            time.sleep(0.001)
    assert done.wait(10)
    worker.stop()
    want = model.predict(np.stack([tiny_frame(a) for a in arrays]), temporal=True,
                         novelty=True)
    assert [r.decision for r in got] == want.tolist()
    stats = worker.stats()
    assert stats["received"] == stats["processed"] == 10 and stats["dropped"] == 0
    assert all(r.latency > 0 for r in got) and stats["latency_p99_ms"] > 0

    # a publisher slower than the camera: frames are replaced, never queued
    slow_got = []

    def slow(result):
        time.sleep(0.05)
        slow_got.append(result.stamp)

    worker = FrameWorker(OnlineRecognizer(model, temporal=False), slow).start()
    for k in range(40):
        worker.submit(_raw_message(arrays[k % 10]), float(k))
        time.sleep(0.005)
    deadline = time.monotonic() + 60     # the last frame taken, however loaded the machine
    while worker.processed + worker.slot.dropped < 40 and time.monotonic() < deadline:
        time.sleep(0.01)
    worker.stop()
    stats = worker.stats()
    assert stats["dropped"] > 20 and stats["processed"] + stats["dropped"] == 40
    assert slow_got == sorted(slow_got) and slow_got[-1] == 39.0   # the newest is taken
    # (no bound on the latency in milliseconds: under a load of 8 a p99 of 395 ms was
    # seen; the drops and the newest frame taken show the queue holds one frame)
    # a message that is no image is a skipped frame, not a dead worker
    got = []
    worker = FrameWorker(OnlineRecognizer(model), got.append).start()
    worker.submit(SimpleNamespace(encoding="yuv422", height=2, width=2, step=4,
                                  is_bigendian=0, data=b"0000"), 1.0)
    deadline = time.monotonic() + 60
    while not got and time.monotonic() < deadline:   # however loaded the machine
        time.sleep(0.01)
    worker.stop()
    assert got[0].decision == "skipped" and "yuv422" in got[0].error
    assert worker.error is None
    assert worker.stats()["skipped"] == 1 and worker.stats()["processed"] == 1


def test_posterior_json_names_the_rooms(run):
    import json

    model, paths = run
    result = OnlineRecognizer(model).step(paths[0], stamp=12.5)
    obj = json.loads(posterior_json(result))
    assert obj["classes"] == list(ROOMS) and obj["stamp"] == 12.5
    assert sum(obj["probabilities"]) == pytest.approx(1)
    assert obj["decision"] == result.decision and "error" not in obj


def test_a_frame_index_is_not_a_frame(run):
    model, _ = run
    with pytest.raises(InputError, match="takes encoded image bytes"):
        OnlineRecognizer(model).step(FrameIndex())


@pytest.mark.parametrize("temporal", [True, False])
def test_the_onnxruntime_engine_answers_as_tinyplaces(run, temporal):
    """engine="onnxruntime": the model's ONNX graph computes each frame; the same
    decisions over a run with blinded and covered frames in it, posteriors within
    float32 rounding, a novel frame novel."""
    pytest.importorskip("onnxruntime")
    model, paths = run
    frames = [open(p, "rb").read() for p in paths]
    frames[20:20] = [np.full((120, 160, 3), 255, np.uint8), np.zeros((120, 160), np.uint8)]
    ours = _step_all(OnlineRecognizer(model, temporal=temporal), frames)
    ort = OnlineRecognizer(model, temporal=temporal, engine="onnxruntime")
    session, calls = ort._session, []

    class Spy:                                   # the graph computes every frame
        def run(self, *args):
            calls.append(1)
            return session.run(*args)

    ort._session = Spy()
    got = _step_all(ort, frames)
    assert len(calls) == len(frames)
    assert [r.decision for r in got] == [r.decision for r in ours]
    assert {"novel", "CR"} <= {r.decision for r in got}
    # this briefly trained model, whitened without rescaling, is ill-conditioned: its
    # float32 products' last bits show as up to 4.4e-5 in a frame's probabilities, and
    # the filter carries them to 1.6e-4 over the run (measured; tinyplaces' own frame
    # alone and in a batch differ as much, the tolerance of the test above)
    np.testing.assert_allclose(np.stack([r.posterior for r in got]),
                               np.stack([r.posterior for r in ours]), rtol=0, atol=2e-4)
    assert [r.accepted for r in got] == [r.accepted for r in ours]
    # without novelty the graph has no novel output, and nothing is novel
    plain = _step_all(OnlineRecognizer(model, novelty=False, engine="onnxruntime"), frames)
    assert "novel" not in {r.decision for r in plain}


def test_engines_that_cannot_run(run, monkeypatch):
    model, _ = run
    with pytest.raises(InputError, match="engine must be one of 'tinyplaces', 'onnxruntime'"):
        OnlineRecognizer(model, engine="onnx")
    import builtins

    real_import = builtins.__import__

    def no_onnxruntime(name, *args, **kwargs):
        if name == "onnxruntime":
            raise ImportError("No module named 'onnxruntime'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_onnxruntime)
    with pytest.raises(InputError, match=r"pip install 'tinyplaces\[onnx\]'"):
        OnlineRecognizer(model, engine="onnxruntime")
