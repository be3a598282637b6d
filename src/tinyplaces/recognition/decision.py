"""The decision (confidence threshold) and the measures of the paper's Table 1.

A frame is *accepted* when its top class probability reaches the threshold (the paper
uses 0.55); otherwise the answer is an explicit unknown label. What is measured:

    acceptance          = #accepted / #frames
    accuracy (accepted) = #(accepted and correct) / #accepted        (NaN if none accepted)

The accuracy-coverage curve sweeps the threshold over every distinct confidence: with the
frames sorted by decreasing confidence ``c_(1) >= ... >= c_(n)``, keeping those with
``c >= c_(k)`` gives coverage ``k / n`` and accuracy ``(correct_(1) + ... + correct_(k)) / k``
(ties at ``c_(k)`` are kept together, as a threshold cannot split them).

Reference: A. Hasasneh, E. Frenoux, P. Tarroux, "Semantic Place Recognition based on Deep
Belief Networks and Tiny Images", ICINCO 2012, section 4 (threshold 0.55).
"""

import numbers

import numpy as np

from tinyplaces.exceptions import InputError

__all__ = ["DEFAULT_THRESHOLD", "accuracy", "accuracy_coverage_curve", "check_threshold",
           "curve_from_confidence", "decide", "mark_novel", "threshold_scores"]

# The paper's confidence threshold (section 4): frames whose top probability is below it
# are answered "unknown".
DEFAULT_THRESHOLD = 0.55


def _check_proba(proba, classes=None, allow_empty=False):
    proba = np.asarray(proba, dtype=np.float64)
    if proba.ndim != 2 or (proba.shape[0] == 0 and not allow_empty):
        raise InputError(f"probabilities must be a non-empty 2-D array (n_frames, n_classes);"
                         f" got shape {proba.shape}.")
    if classes is not None and len(classes) != proba.shape[1]:
        raise InputError(f"probabilities have {proba.shape[1]} columns but there are "
                         f"{len(classes)} classes.")
    if not np.isfinite(proba).all():   # a NaN row's max is below no threshold: "unknown"
        row = int(np.flatnonzero(~np.isfinite(proba).all(axis=1))[0])
        raise InputError(f"probabilities must be finite; frame {row} holds "
                         f"{proba[row].tolist()}.")
    return proba


def check_threshold(threshold, name="threshold"):
    """``threshold`` as a float in [0, 1], or None (accept every frame).

    Raises :class:`~tinyplaces.exceptions.InputError` naming ``name`` for anything else:
    a number outside [0, 1], NaN, a boolean, a string.
    """
    if threshold is None:
        return None
    if isinstance(threshold, bool) or not isinstance(threshold, numbers.Real) \
            or not 0 <= threshold <= 1:
        raise InputError(f"{name} must be a probability in [0, 1] or None; got "
                         f"{threshold!r}.")
    return float(threshold)


def decide(proba, classes, threshold=DEFAULT_THRESHOLD, unknown_label="unknown"):
    """Top class of each frame, or ``unknown_label`` when its probability is below threshold.

    Parameters
    ----------
    proba : array-like of shape (n_frames, n_classes)
    classes : array-like of shape (n_classes,)
        Labels of the columns.
    threshold : float in [0, 1] or None, default=0.55
        A frame is accepted when ``max(proba) >= threshold``; None accepts all.
    unknown_label : str, default="unknown"

    Returns
    -------
    ndarray of shape (n_frames,)
        String labels when the classes are strings; otherwise an object array, or the
        classes' own dtype when ``threshold`` is None (no unknown label can appear).

    Examples
    --------
    >>> decide([[0.9, 0.1], [0.5, 0.5]], ["CR", "KT"]).tolist()
    ['CR', 'unknown']
    """
    classes = np.asarray(classes)
    proba = _check_proba(proba, classes, allow_empty=True)   # no frames: no decisions
    threshold = check_threshold(threshold)
    labels = classes[proba.argmax(axis=1)] if len(proba) else classes[:0]
    if threshold is None:
        return labels
    if classes.dtype.kind not in "US":   # numbers and the unknown label side by side
        labels = labels.astype(object)
    accepted = proba.max(axis=1) >= threshold
    if labels.dtype.kind == "U":
        labels = labels.astype(np.result_type(labels.dtype, np.asarray(unknown_label).dtype))
    labels[~accepted] = unknown_label
    return labels


def mark_novel(decisions, novel, novelty_label="novel"):
    """``decisions`` with ``novelty_label`` where ``novel`` is True (a copy; the string
    dtype is widened so that the label is never cut).

    Examples
    --------
    >>> mark_novel(np.array(["CR", "unknown", "KT"]), [True, False, False]).tolist()
    ['novel', 'unknown', 'KT']
    """
    out = np.asarray(decisions)
    novel = np.asarray(novel, dtype=bool)
    if novel.shape != out.shape:
        raise InputError(f"novel must hold one flag per decision: {novel.shape} vs "
                         f"{out.shape}.")
    if out.dtype.kind in "US":
        out = out.astype(np.result_type(out.dtype, np.asarray(novelty_label).dtype))
    else:
        out = out.astype(object)
    out[novel] = novelty_label
    return out


def accuracy(y_true, y_pred):
    """Fraction of frames with ``y_pred == y_true`` (NaN for no frames)."""
    y_true, y_pred = np.asarray(y_true), np.asarray(y_pred)
    if y_true.shape != y_pred.shape:
        raise InputError(f"y_true and y_pred differ in shape: {y_true.shape} vs "
                         f"{y_pred.shape}.")
    return float(np.mean(y_true == y_pred)) if y_true.size else float("nan")


def threshold_scores(y_true, proba, classes, threshold=DEFAULT_THRESHOLD):
    """Accuracy on the accepted frames and the acceptance rate.

    Parameters
    ----------
    y_true : array-like of shape (n_frames,)
    proba : array-like of shape (n_frames, n_classes)
    classes : array-like of shape (n_classes,)
    threshold : float in [0, 1], default=0.55

    Returns
    -------
    accuracy : float
        ``#(accepted and correct) / #accepted``; NaN when nothing is accepted.
    acceptance : float
        ``#accepted / #frames``.
    """
    classes = np.asarray(classes)
    proba = _check_proba(proba, classes)
    y_true = np.asarray(y_true)
    if y_true.shape != (len(proba),):   # a shorter y_true would broadcast, silently
        raise InputError(f"y_true must hold one label per row of proba: got shape "
                         f"{y_true.shape} for {len(proba)} rows.")
    threshold = check_threshold(threshold)
    accepted = proba.max(axis=1) >= (threshold if threshold is not None else -np.inf)
    correct = classes[proba.argmax(axis=1)] == y_true
    n_acc = int(accepted.sum())
    acc = float(correct[accepted].sum() / n_acc) if n_acc else float("nan")
    return acc, n_acc / len(y_true)


def accuracy_coverage_curve(y_true, proba, classes):
    """Accuracy on accepted frames against coverage, for every threshold.

    Parameters
    ----------
    y_true : array-like of shape (n_frames,)
    proba : array-like of shape (n_frames, n_classes)
    classes : array-like of shape (n_classes,)

    Returns
    -------
    dict with keys
        ``thresholds`` : (m,) the distinct confidences, decreasing;
        ``coverage`` : (m,) fraction of frames with confidence >= threshold;
        ``accuracy`` : (m,) accuracy on those frames.
    """
    classes = np.asarray(classes)
    proba = _check_proba(proba, classes)
    correct = classes[proba.argmax(axis=1)] == np.asarray(y_true)
    return curve_from_confidence(proba.max(axis=1), correct)


def curve_from_confidence(confidence, correct):
    """:func:`accuracy_coverage_curve` from each frame's top probability and whether its
    top class is right (lets curves of several classifiers be pooled)."""
    conf = np.asarray(confidence, dtype=np.float64).ravel()
    correct = np.asarray(correct, dtype=np.float64).ravel()
    if conf.shape != correct.shape or conf.size == 0:
        raise InputError(f"confidence and correct must be non-empty and of one length; got "
                         f"{conf.shape} and {correct.shape}.")
    order = np.argsort(-conf, kind="stable")
    conf, correct = conf[order], correct[order]
    cum = np.cumsum(correct)
    # last index of each run of equal confidences: a threshold keeps ties together
    last = np.flatnonzero(np.r_[conf[1:] != conf[:-1], True])
    k = last + 1
    return {"thresholds": conf[last], "coverage": k / conf.size, "accuracy": cum[last] / k}
