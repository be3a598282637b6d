"""Calibration of class probabilities: temperature scaling, ECE, reliability diagrams.

A classifier is *calibrated* when, among the frames it answers with top probability
``c``, a fraction ``c`` is right. The paper's confidence threshold (0.55) reads the top
probability as such a chance, so it only means what it says on calibrated probabilities.

Temperature scaling (Guo et al. 2017) divides the logits ``z`` (n, k) by one scalar
``T > 0`` fitted by minimising the log-loss of held-out frames::

    p_T(j | x) = exp(z_j / T) / sum_l exp(z_l / T)
    NLL(T)     = mean_i [ logsumexp(z_i / T) - z_{i, y_i} / T ]

``NLL`` is convex in ``1 / T``, so the bounded one-dimensional search finds its minimum.
It never changes the top class, only how sure the answer is; ``T > 1`` softens
over-confident probabilities, ``T < 1`` sharpens under-confident ones.

Expected calibration error with ``M`` equal-width bins of the top probability (bin ``m``
holds the frames with confidence in ``(m / M, (m + 1) / M]``, bin 0 also 0 itself)::

    ECE = sum_m (|B_m| / n) | accuracy(B_m) - mean confidence(B_m) |

References
----------
C. Guo, G. Pleiss, Y. Sun, K. Q. Weinberger, "On calibration of modern neural
networks", ICML 2017 (temperature scaling; ECE with 15 bins).
M. P. Naeini, G. F. Cooper, M. Hauskrecht, "Obtaining well calibrated probabilities
using Bayesian binning", AAAI 2015 (ECE).
"""

from numbers import Integral

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.special import logsumexp, softmax
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted

from tinyplaces._validation import validate_parameter_constraints
from tinyplaces.exceptions import InputError

__all__ = ["N_BINS", "TemperatureScaling", "expected_calibration_error",
           "reliability_diagram"]

# Guo et al. (2017) report ECE with 15 equal-width bins; so does the target.
N_BINS = 15

# The search range of T. Outside it the held-out frames are either all right with
# growing margins (T -> 0) or carry no information (T -> inf); both ends are clamped.
_LOG_T_BOUNDS = (np.log(1e-2), np.log(1e2))


def _check_logits(logits):
    z = np.asarray(logits, dtype=np.float64)
    if z.ndim != 2 or z.shape[0] == 0 or z.shape[1] < 2:
        raise InputError(f"logits must be a non-empty 2-D array (n_frames, n_classes >= 2);"
                         f" got shape {z.shape}.")
    if not np.isfinite(z).all():
        raise InputError("logits must be finite.")
    return z


def _nll(inverse_temperature, z, y):
    """``mean_i [logsumexp(b z_i) - b z_{i, y_i}]`` with ``b = 1 / T``."""
    bz = inverse_temperature * z
    return float(np.mean(logsumexp(bz, axis=1) - bz[np.arange(len(y)), y]))


class TemperatureScaling(BaseEstimator):
    """One temperature for the logits, fitted by minimising the held-out log-loss.

    Fit it on frames the classifier was not trained on (a classifier is over-confident
    on its own training frames) and, for robot runs, on a time-contiguous block rather
    than a random subset: adjacent frames are near-duplicates of training frames.

    Attributes
    ----------
    temperature_ : float
        ``T``, in [0.01, 100] (the search is bounded there).
    n_classes_ : int

    References
    ----------
    Guo, Pleiss, Sun & Weinberger, "On calibration of modern neural networks", ICML 2017.

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.special import softmax
    >>> rng = np.random.default_rng(0)
    >>> z = rng.standard_normal((20000, 3))               # calibrated logits: the labels
    >>> y = (softmax(z, axis=1).cumsum(1) < rng.random((20000, 1))).sum(1)  # follow them
    >>> ts = TemperatureScaling().fit(4 * z, y)            # logits 4x too large
    >>> round(ts.temperature_)
    4
    """

    _parameter_constraints: dict = {}

    def fit(self, logits, y):
        """Fit ``temperature_`` on held-out ``logits`` (n, k) and true columns ``y`` (n,).

        ``y`` holds column indices in ``0 .. k-1`` (the class order of the logits).
        """
        validate_parameter_constraints(self._parameter_constraints, self.get_params(),
                                       caller_name=type(self).__name__)
        z = _check_logits(logits)
        y = np.asarray(y)
        if y.shape != (z.shape[0],) or y.dtype.kind not in "iu" or \
                (y < 0).any() or (y >= z.shape[1]).any():
            raise InputError(f"y must hold one column index in 0..{z.shape[1] - 1} per "
                             f"frame ({z.shape[0]} frames); got {y!r}.")
        res = minimize_scalar(lambda log_t: _nll(np.exp(-log_t), z, y),
                              bounds=_LOG_T_BOUNDS, method="bounded",
                              options={"xatol": 1e-6})
        self.temperature_ = float(np.exp(res.x))
        self.n_classes_ = int(z.shape[1])
        return self

    def predict_proba(self, logits):
        """``softmax(logits / temperature_)``, shape (n, k)."""
        check_is_fitted(self, "temperature_")
        z = _check_logits(logits)
        if z.shape[1] != self.n_classes_:
            raise InputError(f"logits have {z.shape[1]} columns; the temperature was "
                             f"fitted on {self.n_classes_}.")
        return softmax(z / self.temperature_, axis=1)

    def log_loss(self, logits, y, temperature=None):
        """The mean log-loss ``NLL(T)`` of ``(logits, y)`` at ``temperature`` (default:
        ``temperature_``); ``temperature=1`` gives the raw probabilities' log-loss."""
        t = self.temperature_ if temperature is None else float(temperature)
        return _nll(1.0 / t, _check_logits(logits), np.asarray(y))


def _check_confidence(confidence, correct, n_bins):
    conf = np.asarray(confidence, dtype=np.float64).ravel()
    correct = np.asarray(correct, dtype=np.float64).ravel()
    if conf.shape != correct.shape or conf.size == 0:
        raise InputError(f"confidence and correct must be non-empty and of one length; got "
                         f"{conf.shape} and {correct.shape}.")
    if not ((conf >= 0) & (conf <= 1)).all():
        raise InputError("confidence must be probabilities in [0, 1].")
    if not isinstance(n_bins, Integral) or isinstance(n_bins, bool) or n_bins < 1:
        raise InputError(f"n_bins must be a positive integer; got {n_bins!r}.")
    return conf, correct


def reliability_diagram(confidence, correct, n_bins=N_BINS):
    """The reliability diagram's data: per equal-width bin of the top probability, how
    many frames, their mean confidence and their accuracy.

    Parameters
    ----------
    confidence : array-like of shape (n,)
        Top probability of each frame.
    correct : array-like of shape (n,)
        Whether each frame's top class is right (bool or 0/1).
    n_bins : int, default=15

    Returns
    -------
    dict with keys
        ``edges`` (n_bins + 1,), ``count`` (n_bins,) ints, ``confidence`` and
        ``accuracy`` (n_bins,), NaN for an empty bin. Bin ``m`` holds the confidences in
        ``(edges[m], edges[m + 1]]`` (bin 0 also ``0``).
    """
    conf, correct = _check_confidence(confidence, correct, n_bins)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    which = np.digitize(conf, edges[1:-1], right=True)     # (n,) in 0 .. n_bins-1
    count = np.bincount(which, minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_conf = np.bincount(which, conf, minlength=n_bins) / count
        acc = np.bincount(which, correct, minlength=n_bins) / count
    return {"edges": edges, "count": count, "confidence": mean_conf, "accuracy": acc}


def expected_calibration_error(confidence, correct, n_bins=N_BINS):
    """ECE: the frame-weighted mean gap between accuracy and confidence over the bins of
    :func:`reliability_diagram` (empty bins weigh nothing). In [0, 1]."""
    d = reliability_diagram(confidence, correct, n_bins)
    full = d["count"] > 0
    w = d["count"][full] / d["count"].sum()
    return float(np.sum(w * np.abs(d["accuracy"][full] - d["confidence"][full])))


def held_out_blocks(lengths, fraction=0.2, n_blocks=20, gap=0):
    """Which frames to hold out of the classifier's training to fit the temperature.

    Adjacent frames of a robot run are near-duplicates, so a random subset of a run would
    be calibrated on copies of training frames. Each sequence is cut into ``n_blocks``
    equal spans and the middle ``fraction`` of each span is held out: ``n_blocks``
    time-contiguous blocks, spread over the run so that they see most of its rooms.
    ``gap`` frames on either side of each block are left out of both parts. Sequences
    of one frame (photographs without time order) are held out every
    ``round(1 / fraction)``-th.

    Parameters
    ----------
    lengths : array-like of int
        Sequence lengths (hmmlearn's ``lengths``), in the order of the frames.
    fraction : float in (0, 1), default=0.2
    n_blocks : int, default=20
    gap : int, default=0

    Returns
    -------
    held_out, kept : ndarray of bool, shape (sum(lengths),)
        The frames to fit the temperature on, and those to train the classifier on.
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    if not 0 < fraction < 1:
        raise InputError(f"fraction must be in (0, 1); got {fraction!r}.")
    n = int(lengths.sum())
    held, dropped = np.zeros(n, bool), np.zeros(n, bool)
    singles = []
    start = 0
    for m in lengths:
        if m == 1:
            singles.append(start)
        for b in range(n_blocks if m > 1 else 0):
            lo, hi = start + b * m // n_blocks, start + (b + 1) * m // n_blocks
            size = int(round(fraction * (hi - lo)))
            a = lo + (hi - lo - size) // 2
            held[a:a + size] = True
            dropped[max(lo, a - gap):a] = True
            dropped[a + size:min(hi, a + size + gap)] = True
        start += m
    step = max(1, int(round(1 / fraction)))
    held[np.asarray(singles, dtype=np.int64)[step // 2::step]] = True
    return held, ~(held | dropped)


def block_folds(lengths, n_folds=5, n_blocks=20):
    """Cross-fitting folds of time-contiguous blocks: the fold of every frame.

    Each sequence is cut into ``n_blocks`` equal spans (fewer in a sequence shorter than
    ``n_blocks * n_folds`` frames, so that a span has a frame for every fold) and each
    span into ``n_folds`` equal parts; the ``k``-th part of every span is in fold ``k``,
    so that each fold is ``n_blocks`` contiguous blocks spread over the run (as
    :func:`held_out_blocks`), and the folds partition the frames. Frames of sequences
    shorter than ``n_folds`` (photographs: sequences of one frame) go to the folds in
    turn.

    Parameters
    ----------
    lengths : array-like of int
        Sequence lengths, in the order of the frames.
    n_folds : int, default=5
    n_blocks : int, default=20

    Returns
    -------
    ndarray of int64, shape (sum(lengths),)
        Fold of each frame, in ``0 .. n_folds - 1``.
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    fold = np.empty(int(lengths.sum()), dtype=np.int64)
    start, single = 0, 0
    for m in lengths:
        if m < n_folds:
            fold[start:start + m] = (single + np.arange(m)) % n_folds
            single += m
        else:
            blocks = min(n_blocks, m // n_folds)
            p = np.arange(m)
            bounds = np.arange(blocks + 1) * m // blocks            # the spans' starts
            span = np.searchsorted(bounds, p, side="right") - 1     # span of each frame
            lo, hi = bounds[span], bounds[span + 1]
            fold[start:start + m] = (p - lo) * n_folds // (hi - lo)
        start += m
    return fold


def head_logits(head, F):
    """The logits of a fitted softmax head (scikit-learn ``LogisticRegression``) on
    features ``F``, (n, n_classes): for two classes, whose model has one logit ``z``,
    ``[0, z]`` (its softmax is ``[1 - expit(z), expit(z)]``)."""
    z = np.asarray(head.decision_function(F), dtype=np.float64).reshape(len(F), -1)
    return np.column_stack([np.zeros(len(z)), z[:, 0]]) if z.shape[1] == 1 else z


def fit_with_temperature(head, F, y, lengths, mirrored=None):
    """Fit ``head`` on the frames kept by :func:`held_out_blocks` and one temperature on
    the held-out blocks (frames of rooms the kept part lacks stay in training, so that
    the head knows every room).

    Parameters
    ----------
    head : unfitted scikit-learn classifier with ``decision_function`` (softmax)
    F : ndarray of shape (n, d)
        Features of the training frames, in time order within each sequence.
    y : ndarray of shape (n,)
    lengths : array-like of int
        Sequence lengths of the frames (ones for photographs without time order).
    mirrored : ndarray of shape (n, d) or None
        Features of the frames' mirror images (``PlaceRecognizer(augment="flip")``): the
        head learns those of the kept frames too; the temperature sees the held-out
        frames only.

    Returns
    -------
    head : the fitted head
    temperature : float
        1.0 when no frame could be held out.
    """
    held, kept = held_out_blocks(lengths)
    held &= np.isin(y, y[kept])
    if mirrored is None:
        head.fit(F[~held], y[~held])
    else:
        head.fit(np.concatenate([F[~held], mirrored[~held]]), np.tile(y[~held], 2))
    if not held.any():
        return head, 1.0
    ts = TemperatureScaling().fit(head_logits(head, F[held]),
                                  np.searchsorted(head.classes_, y[held]))
    return head, ts.temperature_
