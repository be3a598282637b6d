"""The recognizer on the robot, one frame at a time, knowing nothing of ROS.

:class:`OnlineRecognizer` is the whole logic of a live node: frame in, posterior and
decision out, with the online HMM filter of a fitted :class:`PlaceRecognizer` and its
confidence threshold; it gives, frame by frame, the decisions
``PlaceRecognizer.predict(frames, temporal=True)`` gives for the whole run.
:class:`FrameWorker` runs it on a thread behind a queue of one (:class:`LatestFrame`):
a frame that arrives while another is processed replaces the one waiting, so latency
never grows when the camera is faster than the recognizer; the frames replaced are
counted. A middleware wrapper (the ROS 1 node of :mod:`tinyplaces.ros.node`, or a ROS 2
one) only hands messages to :meth:`FrameWorker.submit` and publishes what its
``publish`` callback receives::

    worker = FrameWorker(OnlineRecognizer(tp.load("places.safetensors")), publish)
    worker.start()
    ...                                   # on each camera message:
    worker.submit(msg, stamp)             #   msg: sensor_msgs Image / CompressedImage
    worker.stop()                         # publish(result) was called per frame processed
"""

import copy
import json
import math
import numbers
import threading
import time

import numpy as np

from tinyplaces.exceptions import InputError
from tinyplaces.recognition.decision import check_threshold, decide

__all__ = ["ENGINES", "FrameWorker", "LatestFrame", "OnlineRecognizer", "Result",
           "posterior_json"]

# what computes a frame's probabilities and novelty (OnlineRecognizer's engine)
ENGINES = ("tinyplaces", "onnxruntime")


class Result:
    """What one frame gave: ``posterior`` (n_classes,) in the order of ``classes``,
    ``decision`` (a room, the unknown label, or ``"novel"``; ``"skipped"`` when the frame
    could not be decoded), ``accepted`` (not novel, and posterior max >= threshold),
    ``stamp`` (s, or None), ``error`` (why a frame was skipped, else None), ``latency`` (s from
    :meth:`FrameWorker.submit` to the end of ``publish``, set by the worker)."""

    __slots__ = ("accepted", "classes", "decision", "error", "latency", "posterior", "stamp")

    def __init__(self, classes, posterior, decision, accepted, stamp=None, error=None):
        self.classes = classes
        self.posterior = posterior
        self.decision = decision
        self.accepted = accepted
        self.stamp = stamp
        self.error = error
        self.latency = None

    def __repr__(self):
        return f"Result(decision={self.decision!r}, stamp={self.stamp!r})"


def posterior_json(result):
    """The JSON text a node publishes for a frame: ``{"stamp", "classes",
    "probabilities", "decision", "accepted"}`` (``"error"`` too for a skipped frame,
    whose probabilities are null)."""
    probs = None if result.posterior is None else [float(p) for p in result.posterior]
    out = {"stamp": result.stamp, "classes": list(result.classes), "probabilities": probs,
           "decision": result.decision, "accepted": bool(result.accepted)}
    if result.error is not None:
        out["error"] = result.error
    return json.dumps(out)


def _check_frame(frame):
    from PIL import Image

    if not (isinstance(frame, (np.ndarray, bytes, bytearray, Image.Image, str))
            or hasattr(frame, "__fspath__")):
        raise InputError(f"OnlineRecognizer.step takes encoded image bytes, a PIL image, "
                         f"an (H, W[, C]) array or a path; got {type(frame).__name__}.")


def _tiny(frame):
    """A frame -> its tiny image (24, 32) uint8, by the code that reduces files: encoded
    bytes, a decoded PIL image (a raw camera message), an (H, W[, C]) array, or a path."""
    from tinyplaces.preprocessing.tiny import tiny_frame, tiny_image

    return tiny_frame(frame) if isinstance(frame, np.ndarray) else tiny_image(frame)


class OnlineRecognizer:
    """Frame in, room posterior and decision out: a fitted recognizer run online.

    Parameters
    ----------
    model : PlaceRecognizer
        Fitted, with the softmax head (the SVM head gives no probabilities to filter).
    threshold : float in [0, 1] or None, optional
        Confidence threshold; None (default) takes the model's (0.55).
    temporal : bool, default=True
        Filter the posteriors over the run with the model's HMM (``model.hmm_``, whose
        transitions were counted on the training runs); False decides on each frame
        alone.
    max_gap : float, optional
        Seconds: a frame stamped more than this after the previous one starts a new run
        (the filter forgets the past), as ``load_rosbag(max_gap=...)`` cuts sequences. A
        stamp earlier than the previous one (a bag played again from the start) always
        starts a new run. None: only :meth:`reset` and stamps going back do.
    novelty : bool, default=True
        Answer ``model.novelty_label`` ("novel") for frames unlike the training frames
        (``model.is_novel``), which carry no evidence to the filter (it predicts over
        them without updating), as ``model.predict(frames, temporal=True,
        novelty=True)``. A model saved without a novelty model never says "novel".
    engine : {"tinyplaces", "onnxruntime"}, default="tinyplaces"
        What computes each frame's probabilities and novelty from its tiny image:
        tinyplaces itself, or the model's ONNX graph (:func:`tinyplaces.export.to_onnx`,
        built once here) in ONNX Runtime on one thread (``pip install
        "tinyplaces[onnx]"``; a DBN model with the softmax head). The graph's
        probabilities equal tinyplaces' to float32 rounding, as the model's conditioning
        carries it (1e-6 to 5e-5 on the tests' models, as a frame alone and in a batch
        differ in tinyplaces), and its novel frames are the same but for a score within
        1e-4 of the cut; its model part of one frame ran 2.5-3x faster
        (``benchmarks/bench_predict.py``). Decoding and the filter are the same.

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
        The rooms, in the order of the posteriors.
    n_frames_ : int
        Frames stepped since the last reset.

    Notes
    -----
    Novelty is decided by ``model.proba_and_novelty(tiny)`` (:meth:`_proba_and_novel`,
    the one place that asks; what ``model.is_novel`` decides): a covered or failed
    camera, a room of a kind never seen.

    Examples
    --------
    >>> import numpy as np
    >>> from tinyplaces import PlaceRecognizer
    >>> rng = np.random.default_rng(0)
    >>> X = rng.random((60, 24, 32), dtype=np.float32)
    >>> y = np.repeat(["CR", "KT"], 30); X[y == "KT", :12] += 0.5; X = np.clip(X, 0, 1)
    >>> model = PlaceRecognizer(hidden_layer_sizes=(16, 8), n_iter=2, random_state=0)
    >>> online = OnlineRecognizer(model.fit(X, y))
    >>> frame = np.full((480, 640, 3), 128, dtype=np.uint8)    # a camera's RGB frame
    >>> result = online.step(frame, stamp=0.0)     # uniform gray: a covered lens
    >>> result.posterior.shape, result.decision
    ((2,), 'novel')
    """

    def __init__(self, model, *, threshold=None, temporal=True, max_gap=None, novelty=True,
                 engine="tinyplaces"):
        from sklearn.utils.validation import check_is_fitted

        check_is_fitted(model, "classes_")
        if getattr(model, "head", "softmax") != "softmax":
            raise InputError("OnlineRecognizer needs a softmax model: an SVM head gives "
                             "margins, not probabilities to threshold or filter.")
        if max_gap is not None and not (isinstance(max_gap, (int, float)) and max_gap > 0):
            raise InputError(f"max_gap must be a positive number of seconds or None; got "
                             f"{max_gap!r}.")
        self.model = model
        self.threshold = check_threshold(model.threshold if threshold is None else threshold)
        self.temporal = bool(temporal)
        self.max_gap = max_gap
        self.novelty = bool(novelty) and hasattr(model, "novelty_")
        self.classes_ = np.asarray(model.classes_)
        self._hmm = copy.deepcopy(model.hmm_) if self.temporal else None
        if engine not in ENGINES:
            raise InputError(f"engine must be one of {', '.join(map(repr, ENGINES))}; got "
                             f"{engine!r}.")
        self.engine = engine
        self._session = _onnx_session(model, self.novelty) if engine == "onnxruntime" \
            else None
        if self._session is not None:   # a model without a novelty model has no "novel"
            names = {o.name for o in self._session.get_outputs()}
            self._outputs = ["probabilities"] + (["novel"] if self.novelty
                                                 and "novel" in names else [])
            self.novelty = len(self._outputs) > 1
        self.reset()

    def reset(self):
        """Forget the run: the next frame starts a new one. Returns ``self``."""
        if self._hmm is not None:
            self._hmm.reset()
        self._last_stamp = None
        self.n_frames_ = 0
        return self

    def _proba_and_novel(self, tiny):
        """The room probabilities (n_classes,) of the (1, 24, 32) tiny image and whether
        it is novel (False without novelty): the model's ONNX graph with the
        ``onnxruntime`` engine, else ``model.proba_and_novelty``, which whitens and codes
        the frame once for both."""
        if self._session is not None:
            x = self.model.tiny_images(tiny).reshape(1, 768)         # float32 in [0, 1]
            out = self._session.run(self._outputs, {"tiny": x})
            return out[0][0].astype(np.float64), bool(len(out) > 1 and out[1][0])
        if not self.novelty:
            return self.model.predict_proba(tiny)[0], False
        P, novel = self.model.proba_and_novelty(tiny)
        return P[0], bool(np.asarray(novel)[0])

    def step(self, frame, stamp=None):
        """Recognize one frame.

        Parameters
        ----------
        frame : bytes, PIL image, ndarray or path
            Encoded image bytes (a ``CompressedImage``'s data), a decoded image (what
            :func:`tinyplaces.datasets.rosimage.message_frame` gives for a raw
            ``Image``), an (H, W) or (H, W, C) array (see :class:`TinyImages`) or a
            file.
        stamp : float, optional
            The frame's time (s), for ``max_gap`` and stamps going back.

        Returns
        -------
        Result
            ``posterior`` (n_classes,), ``decision``, ``accepted``, ``stamp``. A frame that
            cannot be decoded gives ``decision="skipped"``, no posterior and its
            ``error``, and leaves the filter as it was (as ``tinyplaces predict`` passes
            over it).
        """
        _check_frame(frame)
        if stamp is not None and (isinstance(stamp, bool) or not isinstance(
                stamp, numbers.Real) or not math.isfinite(stamp)):
            raise InputError(f"stamp must be the frame's time in seconds (a finite number) "
                             f"or None; got {stamp!r}.")
        try:
            tiny = _tiny(frame)[None]  # (1, 24, 32) uint8
        except Exception as exc:  # noqa: BLE001 (a decoder handed untrusted bytes)
            return self._skipped(stamp, exc)  # before any reset: the filter stays as it was
        if stamp is not None and self._last_stamp is not None and (
                stamp < self._last_stamp
                or (self.max_gap is not None and stamp - self._last_stamp > self.max_gap)):
            self.reset()
        if stamp is not None:
            self._last_stamp = stamp
        p, novel = self._proba_and_novel(tiny)  # (n_classes,), bool
        posterior = self._hmm.update(p, novel=novel) if self._hmm is not None else p
        self.n_frames_ += 1
        decision = str(decide(posterior[None], self.classes_, threshold=self.threshold,
                              unknown_label=self.model.unknown_label)[0])
        if novel:
            decision = self.model.novelty_label
        # a novel frame is no room, whatever its probabilities (as ``predict_frames``)
        accepted = not novel and (self.threshold is None
                                  or bool(posterior.max() >= self.threshold))
        return Result(self.classes_.tolist(), posterior, decision, accepted, stamp)

    def _skipped(self, stamp, exc):
        from tinyplaces.preprocessing.tiny import _reason

        error = (str(exc).rstrip(".") if isinstance(exc, InputError)   # decoded, too small
                 else f"cannot decode: {type(exc).__name__}: {_reason(exc)}")
        return Result(self.classes_.tolist(), None, "skipped", False, stamp, error=error)


def _onnx_session(model, novelty):
    """The model's ONNX graph in an ONNX Runtime session on one thread: a robot's other
    processes share the cores, and a product split over two threads then waits for a
    time slice (as :mod:`tinyplaces._threads` keeps OpenBLAS on one for a frame)."""
    try:
        import onnxruntime as ort

        from tinyplaces.export import to_onnx
    except ImportError as exc:
        raise InputError("engine='onnxruntime' needs onnx and onnxruntime: pip install "
                         "'tinyplaces[onnx]'") from exc
    graph = to_onnx(model, novelty=novelty)          # an InputError for a CNN model
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    return ort.InferenceSession(graph.SerializeToString(), options,
                                providers=["CPUExecutionProvider"])


class LatestFrame:
    """A queue of one: :meth:`put` replaces the item waiting (counting it as dropped),
    :meth:`get` takes the newest. Thread-safe."""

    def __init__(self):
        self._cond = threading.Condition()
        self._item = None
        self._closed = False
        self.put_count = 0
        self.dropped = 0

    def put(self, item):
        """Offer ``item``; returns True when it replaced one that was never taken."""
        with self._cond:
            replaced = self._item is not None
            self.dropped += replaced
            self.put_count += 1
            self._item = item
            self._cond.notify()
            return replaced

    def get(self, timeout=None):
        """The newest item, waiting up to ``timeout`` s; None on time-out or when closed."""
        with self._cond:
            if self._item is None and not self._closed:
                self._cond.wait(timeout)
            item, self._item = self._item, None
            return item

    def close(self):
        with self._cond:
            self._closed = True
            self._cond.notify_all()


class FrameWorker:
    """Runs an :class:`OnlineRecognizer` on its own thread behind a :class:`LatestFrame`.

    Parameters
    ----------
    recognizer : OnlineRecognizer
    publish : callable
        ``publish(result)`` for every frame processed (on the worker's thread);
        ``result.latency`` is set after it returns.
    convert : callable, optional
        Message -> frame, on the worker's thread (default
        :func:`tinyplaces.datasets.rosimage.message_frame`: a ROS image message's bytes
        or decoded image). An exception there makes the frame ``"skipped"``.

    Attributes
    ----------
    latencies : list of float
        Seconds from :meth:`submit` to the end of ``publish``, per frame processed.
    service_times : list of float
        Seconds from taking the frame to the end of ``publish`` (the latency less the
        wait behind the frame before it), per frame processed.
    """

    def __init__(self, recognizer, publish, convert=None):
        if convert is None:
            from tinyplaces.datasets.rosimage import message_frame as convert
        self.recognizer = recognizer
        self.publish = publish
        self.convert = convert
        self.slot = LatestFrame()
        self.latencies = []
        self.service_times = []
        self.processed = 0
        self.skipped = 0   # of the processed: frames not decoded, or too small
        self._thread = None
        self._stop = threading.Event()
        self.error = None

    def submit(self, message, stamp=None):
        """Hand a camera message over (from the middleware's callback; returns at once).
        Returns True when it replaced a frame still waiting (that frame is dropped)."""
        return self.slot.put((time.perf_counter(), message, stamp))

    def start(self):
        self._thread = threading.Thread(target=self._run, name="tinyplaces-frames",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout=5.0):
        """Stop after the frame in progress; frames still waiting are not processed."""
        self._stop.set()
        self.slot.close()
        if self._thread is not None:
            self._thread.join(timeout)

    def _run(self):
        while not self._stop.is_set():
            item = self.slot.get(timeout=0.1)
            if item is None:
                continue
            t_in, message, stamp = item
            t_taken = time.perf_counter()
            try:
                try:
                    frame = self.convert(message)
                except Exception as exc:  # noqa: BLE001 (a malformed message: skipped)
                    result = self.recognizer._skipped(stamp, exc)
                else:
                    result = self.recognizer.step(frame, stamp)
                self.publish(result)
            except Exception as exc:  # noqa: BLE001 (kept for whoever stops the worker)
                self.error = exc
                self._stop.set()
                return
            t_out = time.perf_counter()
            result.latency = t_out - t_in
            self.latencies.append(result.latency)
            self.service_times.append(t_out - t_taken)
            self.processed += 1
            self.skipped += result.decision == "skipped"

    def stats(self):
        """``{"received", "processed", "skipped", "dropped", "latency_median_ms",
        "latency_p99_ms", "service_median_ms", "service_p99_ms", "service_max_ms"}`` so far
        (``skipped``: processed frames that could not be decoded or were too small to
        recognize; times None before any frame)."""
        out = {"received": self.slot.put_count, "processed": self.processed,
               "skipped": self.skipped, "dropped": self.slot.dropped}
        for name, times in (("latency", self.latencies), ("service", self.service_times)):
            t = np.asarray(times) * 1e3
            out[f"{name}_median_ms"] = float(np.median(t)) if t.size else None
            out[f"{name}_p99_ms"] = float(np.percentile(t, 99)) if t.size else None
        out["service_max_ms"] = float(np.max(self.service_times) * 1e3) \
            if self.service_times else None
        return out
