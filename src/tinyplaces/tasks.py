"""What the ``train``, ``evaluate`` and ``predict`` commands do, as library functions that
return data (the CLI only parses options and prints).

    train_model(data, model_path)      fit a PlaceRecognizer on a data set and save it
    evaluate_model(model_path, data)   the Table 1 measures of a saved model on a data set
    predict_frames(model_path, inputs) one decision per frame of files, folders, tars, bags

DATA is read by :func:`tinyplaces.preprocessing.cache.load_tiny` (decoded once into the
cache), INPUT by :func:`tinyplaces.datasets.inputs.load_inputs`.
"""

import math
import time
import warnings
from pathlib import Path

import numpy as np

from tinyplaces._atomic import check_output
from tinyplaces.datasets import load_inputs, run_lengths
from tinyplaces.datasets.inputs import NOT_READ
from tinyplaces.exceptions import InputError, InputNotFoundError
from tinyplaces.preprocessing.cache import load_tiny
from tinyplaces.recognition.decision import (
    accuracy,
    check_threshold,
    decide,
    mark_novel,
    threshold_scores,
)

__all__ = ["evaluate_model", "load_recognizer", "predict_frames", "train_model"]


def load_recognizer(model_path):
    """The PlaceRecognizer saved at ``model_path`` (an InputError for anything else)."""
    from tinyplaces.persistence import load
    from tinyplaces.recognition.recognizer import PlaceRecognizer

    rec = load(model_path)
    if not isinstance(rec, PlaceRecognizer):
        raise InputError(f"{model_path} holds a {type(rec).__name__}, not a PlaceRecognizer "
                         "(make one with tinyplaces train).")
    return rec


def _split(path, which):
    """A folder with train/ and eval/ (or test/, val/) trains on train/ (``which=0``) and
    is evaluated on the other (``which=1``); any other data path is itself."""
    from tinyplaces.datasets.folders import split_folders

    splits = split_folders(path)
    return Path(path).expanduser() if splits is None else splits[which]


def train_model(data, model_path, *, labs=None, parts=None, sequences=None, conditions=None,
                features="dbn", head="softmax", hidden_layer_sizes=(512, 128), n_iter=100,
                C=None, cnn_params=None, max_frames=None, backend="numpy", device="cpu",
                calibration="none", fine_tune="auto", augment="flip", random_state=0,
                cache=None, topic=None, labels=None):
    """Fit a PlaceRecognizer on a data set (its ``train/`` if it has one) and save it.

    ``topic`` and ``labels`` apply to ROS bags (:func:`tinyplaces.datasets.load_rosbag`).
    ``features`` and ``cnn_params`` are the recognizer's (``"cnn"``: a TinyCNN, its
    ``device`` set from ``device``); ``device`` is the DBN's otherwise (with the
    recommended layer settings, ``recognizer.default_dbn_params``). ``fine_tune``: the
    recognizer's (back-propagation through the DBN and the softmax); ``augment``: the
    recognizer's (``"flip"``: mirror images join the training frames).

    Returns a dict: model path, frames used, whether fine-tuned, rooms, training
    accuracy, seconds.
    """
    from tinyplaces.persistence import save
    from tinyplaces.recognition.recognizer import PlaceRecognizer, default_dbn_params

    t0 = time.perf_counter()
    if Path(model_path).expanduser().is_dir():
        raise InputError(f"Cannot save the model to {model_path}: it is a folder; "
                                "give a file name, e.g. places.safetensors.")
    folder = Path(model_path).expanduser().parent
    if not folder.is_dir():  # say so now, not after training
        raise InputNotFoundError(f"Cannot save the model to {model_path}: the folder "
                                f"{folder} does not exist.")
    on_device = {} if device == "cpu" else {"device": device}
    dbn_params = None if features == "cnn" or not on_device else {
        **default_dbn_params(len(hidden_layer_sizes)), **on_device}
    if features == "cnn":
        cnn_params = {**(cnn_params or {}), **on_device} or None
    rec = PlaceRecognizer(features=features, head=head,
                          hidden_layer_sizes=tuple(hidden_layer_sizes),
                          n_iter=n_iter, C=C, backend=backend, dbn_params=dbn_params,
                          cnn_params=cnn_params, calibration=calibration,
                          fine_tune=fine_tune, augment=augment, random_state=random_state)
    rec._validate()   # a bad setting or a missing extra (torch), before the decoding
    tiny, index, _ = load_tiny(_split(data, 0), labs=labs, parts=parts,
                               sequences=sequences, conditions=conditions, cache=cache,
                               topic=topic, labels=labels)
    labels = _labels(index)
    rows = np.arange(len(index))
    if max_frames is not None and len(rows) > max_frames:
        rows = rows[np.linspace(0, len(rows) - 1, max_frames).round().astype(int)]
        lost = sorted(set(labels.tolist()) - set(labels[rows].tolist()))
        if lost:   # before training: the filter below counts every room's transitions
            raise InputError(f"--max-frames {max_frames} keeps no frame of the room(s) "
                             f"{lost} ({len(index)} frames, evenly spaced): raise it, or "
                             "leave those rooms out of the data.")
    seq = np.asarray(index["sequence_id"])[rows]
    rec.fit(tiny[rows], labels[rows], lengths=run_lengths(seq))
    if len(rows) < len(index) and head == "softmax":
        # the filter runs at every frame: count its transitions between consecutive frames
        # of the whole training data, not between the frames kept for the classifier
        from tinyplaces.recognition.temporal import HMMFilter

        rec.hmm_ = HMMFilter(smoothing=rec.temporal_smoothing, classes=rec.classes_).fit(
            labels, run_lengths(np.asarray(index["sequence_id"])))
    save(rec, model_path)
    return {"model": str(model_path), "n_frames": int(len(rows)),
            "fine_tuned": bool(rec.fine_tuned_),
            "rooms": rec.classes_.tolist(), "train_accuracy": rec.score(tiny[rows],
                                                                         labels[rows]),
            "seconds": time.perf_counter() - t0}


def _labels(index):
    labels = np.asarray(index["category"])
    return np.where(labels == "", np.asarray(index["label"]), labels)


def evaluate_model(model_path, data, *, threshold=None, labs=None, parts=None,
                   sequences=None, conditions=None, cache=None, topic=None, labels=None,
                   plots=None, max_runs=12):
    """The Table 1 measures of a saved model on a labelled data set (its ``eval/`` when
    it has ``train/`` and ``eval/``, or ``test/``, ``val/``), optionally a selection of
    COLD runs; ``topic`` and ``labels`` apply to ROS bags.

    Frames of rooms the model does not know count as errors, with a warning naming those
    rooms; when the data shares no room with the model it is an error. Rates that cannot
    be measured (nothing accepted) are None. ``false_novel`` is the share of the frames of
    known rooms that the model calls novel (``novel_unknown_rooms`` the share of the
    others); ``ece`` the expected calibration error of the softmax (15 bins).

    With ``plots`` (a folder), the figures of each run (sequence in time order, at most
    ``max_runs``) are written there (:func:`tinyplaces.experiments.run_figures.plot_runs`):
    its path on the floor where the frames have poses, and its room probabilities over
    time. The result then also has ``plots`` (the files) and ``plots_notes`` (what was
    not drawn, and why).
    """
    check_threshold(threshold, "--threshold")
    rec = load_recognizer(model_path)
    if rec.head == "svm" and threshold is not None:
        raise InputError(f"{model_path} has an SVM head, which gives margins, not "
                         "probabilities: --threshold does not apply to it.")
    if plots is not None:  # say so now, not after reading the data
        if rec.head == "svm":
            raise InputError(f"{model_path} has an SVM head, which gives no probabilities "
                             "to plot: --plots needs a softmax model.")
        check_output(plots, "--plots", folder=True, needs="the figures need")
    threshold = rec.threshold if threshold is None else threshold
    path = _split(data, 1)
    tiny, index, kind = load_tiny(path, labs=labs, parts=parts, sequences=sequences,
                                  conditions=conditions, cache=cache, topic=topic,
                                  labels=labels)
    y = _labels(index)
    if not len(y):
        first = f", e.g. {index.skipped[0]['reason']}" if index.skipped else ""
        raise InputError(f"{path} has no frame to evaluate ({len(index.skipped)} skipped"
                         f"{first}).")
    known = np.isin(y, rec.classes_)
    if not known.any():
        raise InputError(f"{path} shares no room with the model: the data has "
                         f"{', '.join(sorted(set(y.tolist())))}; the model knows "
                         f"{', '.join(map(str, rec.classes_))}.")
    strangers = sorted(set(y[~known].tolist()))
    if strangers:
        warnings.warn(f"{int((~known).sum())} of {len(y)} frames are of rooms the model "
                      f"does not know ({', '.join(strangers)}); they count as errors.",
                      UserWarning, stacklevel=2)
    out = {"model": str(model_path), "data": str(path), "n_frames": int(len(y)),
           "n_skipped": len(index.skipped), "rooms_unknown_to_model": strangers}
    if hasattr(rec, "novelty_") and len(y):
        novel = rec.is_novel(tiny)
        out["false_novel"] = float(novel[known].mean()) if known.any() else None
        out["novel_unknown_rooms"] = float(novel[~known].mean()) if strangers else None
    if rec.head == "svm":
        out["no_threshold"] = accuracy(y, rec.predict(tiny))
    else:
        from tinyplaces.recognition.calibration import expected_calibration_error

        P = rec.predict_proba(tiny)
        out["no_threshold"] = accuracy(y, rec.classes_[P.argmax(1)])
        out["ece"] = expected_calibration_error(P.max(1), rec.classes_[P.argmax(1)] == y)
        out["threshold"], out["acceptance"] = threshold_scores(y, P, rec.classes_, threshold)
        lengths = run_lengths(np.asarray(index["sequence_id"]))
        H = None
        if kind in ("cold", "idol", "rosbag") or (kind in ("manifest", "index")
                                         and (lengths > 1).any()):  # time order
            H = rec.hmm_.predict_proba(P, lengths)
            out["temporal"] = accuracy(y, rec.classes_[H.argmax(1)])
            out["temporal_threshold"], out["temporal_acceptance"] = threshold_scores(
                y, H, rec.classes_, threshold)
        if plots is not None:
            out["plots"], out["plots_notes"] = _plot_runs(
                index, y, rec, P, H, threshold, plots, Path(model_path).name, max_runs)
    return {k: None if isinstance(v, float) and not np.isfinite(v) else v
            for k, v in out.items()}


def _plot_runs(index, y, rec, P, H, threshold, folder, model, max_runs):
    """The figures of each run for ``evaluate --plots``: ``(files, notes)``."""
    from tinyplaces.experiments.run_figures import plot_runs
    from tinyplaces.experiments.runs import run_outputs

    if H is None:  # no time order: neither paths nor timelines
        Path(folder).expanduser().mkdir(parents=True, exist_ok=True)
        return [], ["no run figures: the frames have no time order (an image folder, or "
                    "a manifest without sequences)"]
    runs = run_outputs(index, y, rec.classes_, P, H, threshold=threshold,
                       unknown_label=rec.unknown_label)
    figures, notes = plot_runs(runs, Path(folder).expanduser(), model=model,
                               max_runs=max_runs)
    return [f for fig in figures for f in (fig["path"], fig["timeline"]) if f], notes


def split_at_gaps(runs, stamps, max_gap):
    """Run labels of frames in order: a new run where ``runs`` changes, and where a
    frame's stamp is more than ``max_gap`` seconds after the one before it or before it
    (stamps going back: a bag played again), as :class:`OnlineRecognizer` resets. NaN
    stamps (frames without a time) split nothing."""
    runs = np.asarray(runs)
    stamps = np.asarray(stamps, dtype=float)
    new = np.ones(len(runs), dtype=bool)
    if len(runs) > 1:
        gap = np.diff(stamps)
        new[1:] = (runs[1:] != runs[:-1]) | (gap > max_gap) | (gap < 0)
    return np.cumsum(new)


def predict_frames(model_path, inputs, *, threshold=None, temporal=False, novelty=True,
                   topic=None, max_gap=None):
    """One decision per frame, in input order: dicts with ``frame``, ``probabilities``
    (room -> p), ``novelty`` (the novelty score), ``decision`` and ``accepted``.
    ``topic``: the camera topic of ROS bags that have several; ``max_gap`` (with
    ``temporal``): seconds between the stamps of two frames read (a bag's, a COLD or IDOL
    name's) that start a new run of the filter, as the node's ``--max-gap`` does (a frame
    that cannot be decoded is no run's end or start).

    With ``novelty`` (and a model that has a novelty model), frames unlike the training
    frames are answered ``"novel"`` (not accepted; the temporal filter passes over them
    without updating); ``novelty`` is None for a model saved without one.

    A frame that cannot be read or decoded is not a crash: it warns
    (``FrameSkippedWarning``) and yields ``decision="skipped"``, None probabilities,
    ``accepted=False`` and its ``error``; the temporal filter passes over it. So does a
    tar in a folder that cannot be read at all (first, one row for the tar). With an SVM
    model the probabilities are None and every frame is accepted (``threshold`` and
    ``temporal`` are errors).
    """
    from tinyplaces.preprocessing import TinyImages

    check_threshold(threshold, "--threshold")
    if max_gap is not None:
        if isinstance(max_gap, bool) or not isinstance(max_gap, (int, float)) or not (
                math.isfinite(max_gap) and max_gap > 0):
            raise InputError(f"--max-gap must be a positive number of seconds; got "
                             f"{max_gap!r}.")
        if not temporal:
            raise InputError("--max-gap starts new runs of the temporal filter: give "
                             "--temporal too.")
    rec = load_recognizer(model_path)
    svm = rec.head != "softmax"
    if svm and (threshold is not None or temporal):
        raise InputError(f"{model_path} has an SVM head, which gives margins, not "
                         "probabilities: --threshold and --temporal need a softmax model "
                         "(train with --head softmax).")
    threshold = rec.threshold if threshold is None else threshold
    if novelty and not hasattr(rec, "novelty_"):
        warnings.warn(f"{model_path} has no novelty model (saved by an older tinyplaces): "
                      "no frame is called novel; train it again to have one.", UserWarning,
                      stacklevel=2)
    novelty = novelty and hasattr(rec, "novelty_")
    index = load_inputs(inputs, topic=topic)
    reader = TinyImages(on_error="skip")
    X = reader.transform(index)
    bad = {rec_["position"]: rec_["reason"] for rec_ in reader.skipped_}
    good = np.array([i for i in range(len(index)) if i not in bad], dtype=np.intp)
    classes = rec.classes_.tolist()
    n_good = len(good)
    scores, P = np.full(n_good, np.nan), np.zeros((0, len(classes)))
    if n_good and novelty and not svm:
        # one pass for both, as predict(novelty=True) and the node: their probabilities
        # (equal to predict_proba's to float32 rounding)
        P, scores = rec._proba_and_scores(X)
    elif n_good:
        scores = rec.novelty_score(X) if novelty else scores
        P = P if svm else rec.predict_proba(X)
    novel = scores > rec.novelty_threshold_ if novelty else np.zeros(n_good, dtype=bool)
    if svm:  # one decision a frame, no probabilities, nothing rejected
        decisions = rec.predict(X) if n_good else []
    else:
        if temporal and n_good:
            runs = np.asarray(index["sequence_id"])[good]
            if max_gap is not None:
                runs = split_at_gaps(runs, np.asarray(index["timestamp"], float)[good],
                                     max_gap)
            P = rec.hmm_.predict_proba(P, run_lengths(runs), novel=novel)
        decisions = decide(P, rec.classes_, threshold=threshold,
                           unknown_label=rec.unknown_label) if n_good else []
    if n_good:
        decisions = mark_novel(decisions, novel, rec.novelty_label)
    row_of = {int(i): k for k, i in enumerate(good)}
    for skip in index.skipped:   # a whole file not read (a tar): no frame row of its own
        if not skip.get("member") and skip["reason"].endswith(NOT_READ):
            yield {"frame": str(skip["source"]), "probabilities": dict.fromkeys(classes),
                   "novelty": None, "decision": "skipped", "accepted": False,
                   "error": skip["reason"]}
    for i, (src, mem) in enumerate(zip(index["source"], index["member"], strict=True)):
        name = f"{src}::{mem}" if mem else str(src)
        if i in bad:
            yield {"frame": name, "probabilities": dict.fromkeys(classes), "novelty": None,
                   "decision": "skipped", "accepted": False, "error": bad[i]}
            continue
        k = row_of[i]
        score = float(scores[k]) if novelty else None
        if svm:
            yield {"frame": name, "probabilities": dict.fromkeys(classes), "novelty": score,
                   "decision": str(decisions[k]), "accepted": not novel[k]}
            continue
        yield {"frame": name,
               "probabilities": dict(zip(classes, map(float, P[k]), strict=True)),
               "novelty": score, "decision": str(decisions[k]),
               "accepted": bool(P[k].max() >= threshold) and not novel[k]}

