"""Novelty: is a frame like the frames the recognizer was trained on at all?

The confidence threshold rejects frames whose softmax is uncertain; it cannot reject a
frame the classifier is wrongly sure about (a white frame, a covered lens, a room of a
kind never seen). The DBN is a generative model of the training frames, so it can say
how unlike them a frame is; what whitening throws away (the frame's brightness and
contrast, how sharp it is) the frame's own statistics say.

Per frame, from its tiny image ``t`` (24 x 32, values in [0, 1]) and its whitened image
``v = W (t - mean)``, :func:`novelty_statistics` measures

    free_energy      F_1(v) of the DBN's first (Gaussian-Bernoulli) RBM: low for the
                     frames it models well, high for structure it has never seen
    upside_down      F_1(v) - F_1(v'), v' the whitened frame rotated by 180 degrees: the
                     log-likelihood ratio of "the frame is upside down" (high when the
                     DBN finds the rotated frame more plausible than the frame)
    mean             mean(t)                                        (brightness)
    contrast         log std(t)
    roughness_x      log mean_ij (t[i, j+1] - t[i, j])^2 - log mean_ij (t[i, j+2] - t[i, j])^2
    roughness_y      the same along columns
    upright          (mean(top half) - mean(bottom half)) / std(t)
    orientation      f(x) - f(x'), x the standardised tiny image, x' x rotated: the
                     log-odds of "the frame is upside down" of a small network
                     (:class:`OrientationMLP`) trained to tell the training frames
                     from their rotated copies (0 without one)
    neighbour        the distance from the frame's DBN code (its top layer's hidden
                     probabilities, standardised, unit length) to the nearest code of
                     a bank of the alphabet's training frames (:class:`CodeNeighbours`;
                     0 without one): far from every frame the DBN learned from, as a
                     room never seen is (Sun et al. 2022)
    clipped          the share of the tiny image's pixels at full white (every camera
                     pixel of the cell saturated): over-exposure clips whole regions,
                     which the mean and contrast of a dark scene turned bright miss
    darkest          the tiny image's darkest pixel (low: novel): the camera's black
                     level and the scene's deepest shadow, which whitening, the mean and
                     the contrast do not keep; a frame of another camera (photographs
                     given to a model of the simulated world) shows blacks deeper than
                     any training frame, however ordinary its content

Roughness compares the detail at one pixel with the detail at two, whatever the contrast
and the content: a sharp edge gives about log(1/2), a ramp (an edge blurred over several
pixels) log(1/4), pixel noise log(1).

:class:`NoveltyDetector` standardises each statistic against its training distribution,
on the side(s) where it signals novelty, so that 1 is as unusual as the ``1 -
reference_quantile`` most unusual training frames by that statistic (a two-sided one
gives half of that share to each side, so that every statistic flags as many training
frames at 1)::

    z_k = (s_k - median_k) / (q_k - median_k)     q_k its reference quantile on that side

and decides by a frame's most unusual statistic: the frame is novel when ``m = max_k
z_k`` exceeds the cut ``novelty_threshold_ = tau``, the ``quantile`` of the training
frames' ``m``: about ``1 - quantile`` of frames like the training frames are called
novel, and a camera fault that drives any one statistic far out is caught by it. The
score is ``m`` for those frames; the frames under the cut are ranked (``below_cut``) by
the evidence of several statistics at once, ``t = sum_k z_k`` (each ``z_k >= 0``) over
the statistics of the models learned from the training frames' content
(:data:`MODEL_STATISTICS`: the DBN's free energy, its upside-down ratio, the
orientation network, the code neighbours; ``"models"``, the default) or over all of
them (``"all"``), squashed under the cut::

    score = m                        if m > tau       (novel)
            tau * t / (t + t_50)     otherwise        (< tau: never novel)

(``t_50`` the median of the training frames' ``t`` above 0: a typical frame scores
about half the cut), so
that the decisions are the max rule's whatever the ranking, while a room never seen,
which moves the models' statistics together a little rather than one a lot, ranks above
the known frames that are unusual by one statistic only, such as another
illumination's brightness (the frame's own statistics, for the camera's faults, still
decide through ``m``). Leaving one room out on the development worlds (seeds 1 and 2),
AUROC 0.837 / 0.828 for ``"models"``, 0.801 / 0.784 for ``"all"``, 0.761 / 0.743 for
``m``; see DEVELOPERS.md. ``below_cut="max"`` scores ``m`` throughout. It needs no
labels and no classifier: the DBN serves as the density model of normal frames whatever
classifies them.

References
----------
G. E. Hinton, "A practical guide to training restricted Boltzmann machines", UTML TR
2010-003, 2010 (free energy). A. Hasasneh, E. Frenoux, P. Tarroux, ICINCO 2012.
D. Hendrycks, K. Gimpel, "A baseline for detecting misclassified and out-of-distribution
examples in neural networks", ICLR 2017 (the max-softmax score compared with).
Y. Sun, Y. Ming, X. Zhu, Y. Li, "Out-of-distribution detection with deep nearest
neighbors", ICML 2022 (the neighbour statistic).
K. Lee, K. Lee, H. Lee, J. Shin, "A simple unified framework for detecting
out-of-distribution samples and adversarial attacks", NeurIPS 2018
(:class:`ClassMahalanobis`). W. Liu, X. Wang, J. Owens, Y. Li, "Energy-based
out-of-distribution detection", NeurIPS 2020 (:func:`energy_score`).
"""

import functools
from numbers import Integral, Real

import numpy as np
from scipy.special import expit, logsumexp
from sklearn.base import BaseEstimator
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted
from threadpoolctl import threadpool_limits

from tinyplaces._validation import (
    Interval,
    StrOptions,
    check_fitted,
    validate_parameter_constraints,
)
from tinyplaces.exceptions import InputError
from tinyplaces.recognition._lbfgs import minimize_lbfgs

__all__ = ["DEFAULT_QUANTILE", "MODEL_STATISTICS", "NEIGHBOUR_BANK", "ORIENTATION_ALPHA",
           "ORIENTATION_HIDDEN", "ORIENTATION_STRIP_STRIDE", "ORIENTATION_STRIP_WIDTH",
           "STATISTICS", "ClassMahalanobis", "CodeNeighbours",
           "NoveltyDetector", "OrientationMLP", "energy_score", "layer_codes",
           "novelty_statistics", "rotated_frames", "top_codes"]

# The share of training frames kept as normal; chosen on the development world and the
# photographs' train split (see DEVELOPERS.md).
DEFAULT_QUANTILE = 0.99

# Statistic -> the side on which it signals a novel frame ("high", "low" or "both").
STATISTICS = {
    "free_energy": "high",
    "upside_down": "high",
    "mean": "both",
    "contrast": "both",
    "roughness_x": "both",
    "roughness_y": "both",
    "upright": "low",
    "orientation": "high",
    "neighbour": "high",
    "clipped": "high",
    "darkest": "low",
}

# Each statistic's column in the matrix of novelty_statistics
_COLUMN = {name: k for k, name in enumerate(STATISTICS)}

# The statistics of models learned from the training frames' content, whose z are summed
# to rank the frames under the cut (NoveltyDetector(below_cut="models")); the others are
# the frame's own image statistics, for the camera's faults. Chosen on the development
# worlds against the sum of all ten (see DEVELOPERS.md).
MODEL_STATISTICS = ("free_energy", "upside_down", "orientation", "neighbour")

# A tiny-image pixel counts as clipped at or above this (its cell's camera pixels all at
# 255 of 8 bits, within half a level)
_CLIPPED = 1 - 0.5 / 255

# The least distance from the median to the reference quantile of some statistics: a
# frame is not novel for clipping less than 5 % of its pixels (38 of 768) beyond what the
# training frames clip. Over-exposed frames clip 19-31 % and more (1 % quantiles on the
# photographs and the development world); normal simulated frames at most 1.3 % (99.9 %),
# and at the 1 % floor first tried their sunny windows raised the cut for every other
# fault (development world: upside-down 99.3 -> 98.4 %, motion smear 99.8 -> 98.7 %).
# The darkest pixel: its scale (the median's distance to the training frames' 1 %
# quantile) is at least 5 gray levels (of 255), which the camera's noise and the JPEG
# move, so that a frame is novel by it only some 5 x tau levels under the median (the
# simulated frames' scale is 0.08, 20 levels; the floor is for training frames whose
# darkest pixels all sit at one level).
_MIN_SCALE = {"clipped": 0.05, "darkest": 5 / 255}

# Hidden units and L2 penalty of the orientation network (OrientationMLP); chosen on the
# development worlds (see DEVELOPERS.md): 32 units in the third session (seed 1), 64 in
# the seventh (seeds 1 / 2 / 3, with the shifted copies and at the iterations below), 32
# again in the ninth, with the strips below.
ORIENTATION_HIDDEN = 32
ORIENTATION_ALPHA = 1e-4
# Its training frames joined by copies shifted by up to this many pixels each way, and its
# L-BFGS iterations at most; chosen on the development worlds (benchmarks/
# study_orientation.py, DEVELOPERS.md). Sixth session, 32 units, seeds 1 and 2:
# upside-down frames answered novel or unknown 99.1 / 97.8 % without the copies (300
# iterations), 99.4 / 99.0 % with them (300), 99.5 / 99.1 % (150: half the fit's time).
# Seventh session, seeds 1 / 2 / 3: 32 units at 150 iterations 98.9 / 98.4 / 92.3 %, 64 at
# 150 99.2 / 98.9 / 95.3 % (twice the fit), 64 at 75 99.2 / 98.9 / 94.3 % (the fit of 32
# at 150, taken then; these with SciPy's optimizer, 99.2 / 98.7 / 94.6 % with tinyplaces');
# the false-novel rate within 0.3 point. Ninth session: 32 units at 150 iterations again,
# with the strips below (64 at 75 gave 98.8 / 99.6 / 98.7 % with them).
ORIENTATION_SHIFT = 2
ORIENTATION_MAX_ITER = 150
# Its strips: 8 columns every 4 (7 strips of 24 x 8); chosen on the development worlds in
# the ninth session, with the units and iterations above by the held-out pair log-loss
# (benchmarks/study_orientation.py, DEVELOPERS.md): upside-down frames answered novel or
# unknown 99.2 / 98.7 / 94.6 % with one strip of the whole frame (64 units, 75
# iterations; seeds 1 / 2 / 3), 99.6 / 99.5 / 99.9 % with these strips (32 units, 150
# iterations), the false-novel rate within 1 point (2.34 / 2.60 / 1.87 %).
ORIENTATION_STRIP_WIDTH = 8
ORIENTATION_STRIP_STRIDE = 4

# Codes in the neighbour statistic's bank (CodeNeighbours): at most this many of the
# alphabet's frames, evenly spaced; chosen on the development world (see DEVELOPERS.md).
NEIGHBOUR_BANK = 2000

# Floors: a uniform frame has zero variance and no detail, and its log contrast and
# roughness must still be finite (it scores as novel on contrast).
_VAR_FLOOR = 1e-6
_DETAIL_FLOOR = 1e-9

# mean(top half) - mean(bottom half) of a flat tiny image, as one product
_TOP_MINUS_BOTTOM = np.r_[np.full(384, 1 / 384), np.full(384, -1 / 384)]


def _rot(M):
    """Rows of 768 (24 x 32 images) rotated by 180 degrees: the reversed rows."""
    return M[:, ::-1]


def rotated_frames(tiny):
    """Tiny images rotated by 180 degrees, (n, 768) float32 (the upside-down hypothesis)."""
    T = np.asarray(tiny, dtype=np.float32)
    return np.ascontiguousarray(_rot(T.reshape(len(T), 768)))


def _both_orientations(flat, whiten, whitened):
    """The whitened frames followed by their rotated copies, (2n, 768)."""
    n = len(flat)
    if whitened is None:
        return np.concatenate([whiten(flat), whiten(rotated_frames(flat))])
    if len(whitened) == n:
        return np.concatenate([whitened, whiten(rotated_frames(flat))])
    return whitened


def _first_layer(dbn):
    return getattr(dbn, "layers_", dbn)[0]


def _orientation_pairs(flat, whiten, dbn, whitened=None):
    """``h(v) - h(v')`` of each frame (hidden probabilities of the first RBM of the frame
    and of its rotated copy), (n, n_hidden), the free energies of both, (2n,), and
    ``h(v)``, (n, n_hidden)."""
    layer = _first_layer(dbn)
    V = np.asarray(_both_orientations(flat, whiten, whitened), dtype=layer.components_.dtype)
    X = layer._hidden_input(V)                                         # (2n, n_hidden)
    F = layer._free_energy(V, hidden_input=X)                          # (2n,)
    H = expit(X, out=X)
    n = len(flat)
    return H[:n] - H[n:], F, H[:n]


def layer_codes(dbn, first):
    """Every layer's hidden probabilities of a DBN (or a list of its layers), given the
    first layer's ``first`` (n, n_1): a list ``[first, ..., top]``."""
    codes = [first]
    for layer in getattr(dbn, "layers_", dbn)[1:]:
        codes.append(layer._mean_hiddens(codes[-1]))
    return codes


def top_codes(dbn, first):
    """The top layer's hidden probabilities of a DBN (or a list of its layers), given the
    first layer's ``first`` (n, n_1); (n, n_top)."""
    return layer_codes(dbn, first)[-1]


class CodeNeighbours(BaseEstimator):
    """How far a frame's DBN code is from every code of the frames the DBN learned from.

    Fitted on the top-layer codes ``c`` (hidden probabilities) of the alphabet's training
    frames: each code is standardised (the mean and standard deviation per unit of all
    those frames' codes)
    and scaled to unit length, ``u = z / |z|``; at most ``max_frames`` of them, evenly
    spaced, are kept as the bank ``B``. A frame's statistic is the Euclidean distance from
    its ``u`` to the nearest ``b`` of the bank, ``sqrt(2 - 2 max_b u . b)`` (0: a code of
    the bank; 2: the opposite direction): the nearest-neighbour score of Sun et al.
    (2022), on the generative DBN's codes and without labels, so that it serves whatever
    classifies the frames.

    Parameters
    ----------
    max_frames : int, default=NEIGHBOUR_BANK
        Codes kept in the bank at most.

    Attributes
    ----------
    mean_, scale_ : ndarray of shape (n_units,)
        The standardisation (the scale floored at 1e-3 of the largest, so that a unit
        that hardly varies does not dominate the direction).
    bank_ : ndarray of shape (n_bank, n_units), float32
        The unit-length codes.
    """

    _parameter_constraints = {"max_frames": [Interval(Integral, 1, None, closed="left")]}

    def __init__(self, max_frames=NEIGHBOUR_BANK):
        self.max_frames = max_frames

    def fit(self, codes, y=None):
        """Fit on the top-layer codes (n, n_units) of the alphabet's training frames."""
        validate_parameter_constraints(self._parameter_constraints, self.get_params(),
                                       caller_name=type(self).__name__)
        C = np.asarray(codes, dtype=np.float64)
        if C.ndim != 2 or len(C) == 0:
            raise InputError(f"CodeNeighbours needs the codes of at least one frame, (n, "
                             f"n_units); got shape {C.shape}.")
        self.mean_ = C.mean(axis=0)
        std = C.std(axis=0)
        self.scale_ = np.maximum(std, 1e-3 * max(std.max(), 1e-12))
        if len(C) > self.max_frames:
            C = C[np.linspace(0, len(C) - 1, self.max_frames).round().astype(int)]
        self.bank_ = self._unit(C).astype(np.float32)
        return self

    def _unit(self, C):
        Z = (np.asarray(C, dtype=np.float64) - self.mean_) / self.scale_
        norm = np.sqrt(np.einsum("ni,ni->n", Z, Z))
        Z /= np.maximum(norm, 1e-12)[:, None]
        return Z

    def distance(self, codes):
        """Distance from each code (n, n_units) to the nearest code of the bank; (n,)."""
        check_fitted(self, "bank_")
        U = self._unit(codes).astype(np.float32)
        out = np.empty(len(U))
        for s in range(0, len(U), 2048):          # (2048, n_bank) similarities at a time
            best = (U[s:s + 2048] @ self.bank_.T).max(axis=1).astype(np.float64)
            out[s:s + 2048] = np.sqrt(np.maximum(2 - 2 * best, 0))
        return out


def _standardised(flat):
    """Each frame less its mean, over its standard deviation (floored), (n, 768)."""
    x = np.asarray(flat, dtype=np.float64)
    d = x - x.sum(axis=1, keepdims=True) / x.shape[1]      # np.mean costs 2x this
    # the variance as one product (np.var makes five passes; this is on every frame)
    var = np.maximum(np.einsum("ni,ni->n", d, d) / x.shape[1], _VAR_FLOOR)
    d /= np.sqrt(var)[:, None]
    return d


class OrientationMLP(BaseEstimator):
    """The log-odds that a frame is upside down, learned from upright frames alone.

    A small network, shared along the frame's width, scores how "upside down" a frame
    looks, and a frame is compared with its own rotated copy::

        f(x) = sum_j a . tanh(W x_j + b)      x = (t - mean t) / std t   (24 x 32)
        s(t) = f(x) - f(x')                   x' = x rotated by 180 degrees

    ``x_j`` is the ``j``-th full-height strip of ``x`` (``strip_width`` columns, every
    ``strip_stride`` columns: 7 strips of 24 x 8 by default), so that the cues to "up"
    (a lit ceiling, the floor, the walls' horizon) count wherever they stand across the
    frame; ``strip_width=32`` is one strip, the whole frame (the formula of the network
    until the ninth session; its fit now differs from that one's by float32 rounding).
    The strips' positions are symmetric, so the strips of ``x'`` are the rotated strips
    of ``x`` and ``s(rot t) = -s(t)`` exactly: a frame and its rotation get opposite
    scores, and ``sigmoid(s(t))`` is the probability that of the pair
    ``{t, rot t}`` it is ``t`` that is upside down. Fitted on upright frames only
    (self-supervised: the rotation makes the other class) by minimising the penalised
    logistic loss

        L = 1/n sum_i log(1 + exp(s(t_i))) + alpha (|W|^2 + |a|^2)

    (each rotated copy, labelled "upside down", has the score ``-s(t_i)`` and the same
    loss term: one sum covers both) with L-BFGS from a random start (``recognition.
    _lbfgs``; SciPy's L-BFGS-B until the seventh session), over the training
    frames and a copy of each shifted by a random whole-pixel offset of up to
    ``max_shift`` each way (the border repeated; a robot's camera frames a room a few
    pixels differently from run to run, and these copies teach the network that an
    upright room shifted is still upright). The input is the
    standardised tiny image, not the whitened one: whitening flattens the low spatial
    frequencies (bright ceiling, dark floor) that tell up from down, and the
    standardisation drops brightness and contrast, which tell nothing about it.

    Parameters
    ----------
    hidden : int, default=ORIENTATION_HIDDEN
        Hidden units ``k`` (shared by the strips).
    alpha : float, default=ORIENTATION_ALPHA
        L2 penalty of the weights (not of the hidden biases).
    max_iter : int, default=ORIENTATION_MAX_ITER
        L-BFGS iterations at most.
    max_frames : int or None, default=None
        Fit on at most this many frames, evenly spaced (adjacent frames of a run are
        near-duplicates; the fit's cost grows with the frames); None: all.
    max_shift : int, default=ORIENTATION_SHIFT
        Each training frame (of the ``max_frames``) is joined by a copy shifted by a
        random offset ``(dy, dx)``, each uniform in ``[-max_shift, max_shift]``
        (:func:`~tinyplaces.recognition.finetune.shifted_frames`); 0: the frames alone.
        Networks saved before this parameter existed were fitted without shifts (and
        for 300 iterations at most); loaded, they report the defaults, and score as
        they were fitted.
    strip_width : int, default=ORIENTATION_STRIP_WIDTH
        Columns of a strip, 1 to 32; 32: the whole frame.
    strip_stride : int, default=ORIENTATION_STRIP_STRIDE
        Columns from one strip to the next; it must divide ``32 - strip_width``. The
        network scores as it was fitted, by its fitted state: the width of its weights
        (``coef_hidden_`` has ``24 * strip_width`` columns) and ``strip_stride_``, so
        that a network saved before the strips (768 columns, one strip; loaded, it
        reports today's defaults) scores as it did, and parameters set after the fit
        change nothing until the next fit.
    random_state : int, RandomState instance or None, default=None
        The initial weights, then the shifts.

    Attributes
    ----------
    coef_hidden_ : ndarray of shape (hidden, 24 * strip_width)
        ``W``.
    intercept_hidden_ : ndarray of shape (hidden,)
        ``b``.
    coef_output_ : ndarray of shape (hidden,)
        ``a``.
    strip_stride_ : int
        The stride the strips were fitted with (1 for one strip; absent from networks
        saved before the strips, which are one strip, and from those of the first
        version with strips, whose saved ``strip_stride`` is the one fitted).
    n_iter_ : int
        L-BFGS iterations run.
    loss_ : float
        ``L`` at the end.
    """

    _parameter_constraints = {
        "hidden": [Interval(Integral, 1, None, closed="left")],
        "alpha": [Interval(Real, 0, None, closed="left")],
        "max_iter": [Interval(Integral, 1, None, closed="left")],
        "max_frames": [Interval(Integral, 1, None, closed="left"), None],
        "max_shift": [Interval(Integral, 0, None, closed="left")],
        "strip_width": [Interval(Integral, 1, 32, closed="both")],
        "strip_stride": [Interval(Integral, 1, None, closed="left")],
        "random_state": ["random_state"],
    }

    def __init__(self, hidden=ORIENTATION_HIDDEN, alpha=ORIENTATION_ALPHA,
                 max_iter=ORIENTATION_MAX_ITER, max_frames=None, max_shift=ORIENTATION_SHIFT,
                 strip_width=ORIENTATION_STRIP_WIDTH, strip_stride=ORIENTATION_STRIP_STRIDE,
                 random_state=None):
        self.hidden = hidden
        self.alpha = alpha
        self.max_iter = max_iter
        self.max_frames = max_frames
        self.max_shift = max_shift
        self.strip_width = strip_width
        self.strip_stride = strip_stride
        self.random_state = random_state

    def _loss(self, theta, X, n_strips=1):
        """``L`` and its gradient with respect to ``theta = (W, b, a)`` flattened; ``X``
        the strips of the standardised frames, (n * n_strips, d) float32, frame by frame
        (:func:`_strips`; the frames themselves for one strip). ``W x_j'`` is ``(rot W)
        x_j``, so that each pass is one product of ``X`` with ``[W; rot W]`` and one of
        the gradients ``[dA; dB]`` with ``X``. The products (the gradients' sums over
        frames among them) and the element-wise work on the (n * n_strips, 2k)
        activations are float32, the sums over strips and frames of the scores, the loss
        and the biases' gradients float64 (float64 activations made a fit of 7 strips of
        64 units 2.5x slower: 91 against 36 s for 75 iterations on 9,000 frames)."""
        k, d, J = self.hidden, X.shape[1], n_strips
        n = len(X) // J
        W, b, a = theta[:k * d].reshape(k, d), theta[k * d:k * (d + 1)], theta[-k:]
        f32 = np.float32
        AB = X @ np.concatenate([W, _rot(W)]).T.astype(f32)           # (nJ, 2k)
        AB += np.r_[b, b].astype(f32)
        np.tanh(AB, out=AB)
        D = AB[:, :k] - AB[:, k:]                                     # (nJ, k)
        D = D.reshape(n, J, k).sum(axis=1, dtype=np.float64)          # (n, k)
        s = D @ a                                                     # (n,)
        L = np.logaddexp(0, s).mean() + self.alpha * (np.vdot(W, W) + a @ a)
        g = expit(s) / len(s)                                         # dL/ds, (n,)
        # dL/d(W x_j + b), dL/d(W x_j' + b): each strip of a frame gets the frame's dL/ds
        G = np.square(AB, out=AB)
        np.subtract(f32(1), G, out=G)
        G *= np.r_[a, -a].astype(f32)
        G *= np.repeat(g.astype(f32), J)[:, None]
        P = (G.T @ X).astype(np.float64)                              # (2k, d)
        gW = P[:k] + _rot(P[k:]) + 2 * self.alpha * W
        gb = G.sum(axis=0, dtype=np.float64)
        ga = D.T @ g + 2 * self.alpha * a
        return L, np.concatenate([gW.ravel(), gb[:k] + gb[k:], ga])

    def fit(self, tiny, y=None):
        """Fit on upright tiny images ``tiny`` (n, 768) or (n, 24, 32), float in [0, 1]."""
        validate_parameter_constraints(self._parameter_constraints, self.get_params(),
                                       caller_name=type(self).__name__)
        if (32 - self.strip_width) % self.strip_stride:
            raise InputError(f"OrientationMLP: strip_stride={self.strip_stride} must divide "
                             f"32 - strip_width = {32 - self.strip_width}, so that the "
                             "strips of a rotated frame are the rotated strips.")
        flat = np.asarray(tiny, dtype=np.float32).reshape(-1, 768)
        if len(flat) == 0:
            raise InputError("OrientationMLP needs at least one training frame; got none.")
        if self.max_frames is not None and len(flat) > self.max_frames:
            flat = flat[np.linspace(0, len(flat) - 1, self.max_frames).round().astype(int)]
        k, d = self.hidden, 24 * self.strip_width
        J = _n_strips(self.strip_width, self.strip_stride)
        rng = check_random_state(self.random_state)
        # the output weights' start: the sum over J strips keeps f's scale
        theta = np.concatenate([rng.standard_normal(k * d) / np.sqrt(d), np.zeros(k),
                                rng.standard_normal(k) / np.sqrt(k * J)])
        if self.max_shift:
            from tinyplaces.recognition.finetune import shifted_frames

            shifts = np.random.default_rng(rng.randint(np.iinfo(np.int32).max))
            flat = np.concatenate([flat, shifted_frames(flat, shifts, self.max_shift)])
        X = _strips(_standardised(flat).astype(np.float32), self.strip_width,
                    self.strip_stride)
        # one BLAS thread: the products (n x 768 by 768 x 2k) are too small to share,
        # and with other work on the cores, threads that wait for each other made a fit
        # 7x slower (0.44 s against 3.2 s for 800 frames, 2 threads on a loaded 2-core
        # machine)
        with threadpool_limits(1):
            x, loss, n_iter = minimize_lbfgs(lambda t: self._loss(t, X, J), theta,
                                             max_iter=self.max_iter)
        self.coef_hidden_ = x[:k * d].reshape(k, d).copy()
        self.intercept_hidden_ = x[k * d:k * (d + 1)].copy()
        self.coef_output_ = x[-k:].copy()
        self.n_iter_, self.loss_ = int(n_iter), float(loss)
        self.strip_stride_ = int(self.strip_stride) if J > 1 else 1
        return self

    def _fitted_strips(self):
        """``(width, stride)`` of the strips the fitted weights score (see
        :meth:`decision_function`)."""
        columns = self.coef_hidden_.shape[1]
        width = columns // 24
        stride = getattr(self, "strip_stride_", self.strip_stride) if width < 32 else 1
        if width * 24 != columns or (32 - width) % stride:
            raise InputError(f"OrientationMLP: weights of {columns} columns and "
                             f"strip_stride_={stride} are no strips of a 24 x 32 frame.")
        return width, stride

    def decision_function(self, tiny):
        """``s(t)`` of each frame: the log-odds that it is the upside-down one of the
        pair {t, rot t}; shape (n,)."""
        check_fitted(self, "coef_output_")
        flat = np.asarray(tiny, dtype=np.float32).reshape(-1, 768)
        WW, bb, aa, width, stride = self._scoring()
        X = _standardised(flat)
        if width == 32:
            return np.tanh(X @ WW + bb) @ aa
        # each strip's score, then their sum frame by frame: (n J,) -> (n,)
        H = np.tanh(_strips(X, width, stride) @ WW + bb)             # (n J, 2k)
        return (H @ aa).reshape(len(flat), _n_strips(width, stride)).sum(axis=1)

    def _scoring(self):
        """``(WW, bb, aa, width, stride)``: the hidden layer's weights of the strips and of
        their rotated copies side by side, ``[W; rot W]^T`` (24 width, 2k), their biases,
        the read-out ``[a, -a]``, and the strips' width and stride; made once for the
        fitted arrays and kept."""
        # W x_j' = (W rotated) x_j: one product with both, computed once for these weights
        # and kept
        weights = (self.coef_hidden_, self.intercept_hidden_, self.coef_output_)
        cache = getattr(self, "_both", None)
        if cache is None or any(a is not b for a, b in zip(cache[0], weights, strict=True)):
            W = self.coef_hidden_
            # the fitted weights say how they score, not the parameters (which may have
            # been set since, and which a network saved before the strips reports as
            # today's defaults): their width, and the stride they were fitted with (one
            # strip for 768 columns; a file of the first strips version, without
            # strip_stride_, holds its fitted parameters). Weights are replaced, not
            # edited in place: the cache follows the arrays, not their contents.
            width, stride = self._fitted_strips()
            both = np.concatenate([W, _rot(W)])
            cache = self._both = (weights, np.ascontiguousarray(both.T),
                                  np.r_[self.intercept_hidden_, self.intercept_hidden_],
                                  np.r_[self.coef_output_, -self.coef_output_],
                                  width, stride)
        return cache[1:]


def _n_strips(width, stride):
    """Strips of ``width`` columns every ``stride`` columns across 32."""
    return (32 - width) // stride + 1


def _strips(X, width, stride):
    """The full-height strips of frames ``X`` (n, 768): ``width`` columns every
    ``stride`` columns, frame by frame, (n * J, 24 * width), each strip flattened row by
    row (so that its 180-degree rotation is its reversal); ``X`` itself for one strip
    of the whole width."""
    if width == 32:
        return X
    return np.take(X, _strip_index(width, stride), axis=1).reshape(
        len(X) * _n_strips(width, stride), 24 * width)


@functools.lru_cache(maxsize=8)
def _strip_index(width, stride):
    """The flat pixel indices of each strip, (J, 24 * width), row by row."""
    cols = np.arange(_n_strips(width, stride))[:, None, None] * stride + np.arange(width)
    index = (np.arange(24)[None, :, None] * 32 + cols).reshape(len(cols), -1)
    index.flags.writeable = False
    return index


def novelty_statistics(tiny, whiten, dbn, whitened=None, orientation=None,
                       neighbours=None):
    """The statistics of :data:`STATISTICS` for each frame, columns in that order.

    Parameters
    ----------
    tiny : ndarray of shape (n, 768) or (n, 24, 32)
        Tiny images, float in [0, 1].
    whiten : callable
        The fitted whitening, (n, 768) -> (n, 768) (e.g. ``ZCAWhitening.transform``).
    dbn : tinyplaces.DBN
        A fitted DBN (its first layer is read) or a list of fitted RBM layers.
    whitened : ndarray of shape (n, 768) or (2n, 768), or None
        What the caller has whitened already: ``whiten(tiny)``, or ``whiten`` of the
        frames followed by their :func:`rotated_frames` (saves the products).
    orientation : OrientationMLP, ndarray of shape (n_hidden,), or None
        The fitted orientation network (its :meth:`OrientationMLP.decision_function`);
        an array: the weights ``w`` of the linear read-out of models saved before it,
        ``w . (h(v) - h(v'))``, h the first RBM's hidden probabilities; None: the
        ``orientation`` column is 0.
    neighbours : CodeNeighbours or None
        The bank of the DBN's codes of the alphabet's frames; None: the ``neighbour``
        column is 0.

    Returns
    -------
    ndarray of shape (n, 11), float64
    """
    return _statistics_and_codes(tiny, whiten, dbn, whitened, orientation, neighbours)[0]


def _statistics_and_codes(tiny, whiten, dbn, whitened=None, orientation=None,
                          neighbours=None):
    """:func:`novelty_statistics`, and the DBN's :func:`layer_codes` of the frames, which
    the classifier reads when the novelty model's DBN is its own."""
    flat = np.asarray(tiny, dtype=np.float32).reshape(-1, 768)            # (n, 768)
    D, F, H1 = _orientation_pairs(flat, whiten, dbn, whitened)
    codes = layer_codes(dbn, H1)
    return _statistics_matrix(flat, F, D, codes[-1], orientation, neighbours), codes


def _statistics_matrix(flat, F, D, top, orientation=None, neighbours=None):
    """The statistics of :data:`STATISTICS` (n, 11) from what the DBN says of the frames
    ``flat`` (n, 768) float32: the first RBM's free energies ``F`` (2n,) of the frames
    followed by their rotated copies', ``D = h(v) - h(v')`` (n, n_hidden; read only by an
    ``orientation`` array) and the top layer's codes ``top`` (n, n_top); see
    :func:`novelty_statistics` for ``orientation`` and ``neighbours``. The recognizer's
    one-frame path has the same formulas for one frame (``tinyplaces.recognition._frame.
    _statistics``; a change here is one there too, which its tests check)."""
    n = len(flat)
    S = np.empty((n, len(STATISTICS)))
    S[:, _COLUMN["free_energy"]] = F[:n]
    S[:, _COLUMN["upside_down"]] = F[:n] - F[n:]
    if orientation is None:
        S[:, _COLUMN["orientation"]] = 0
    elif isinstance(orientation, np.ndarray):
        S[:, _COLUMN["orientation"]] = D.astype(np.float64) @ orientation
    else:
        S[:, _COLUMN["orientation"]] = orientation.decision_function(flat)
    S[:, _COLUMN["neighbour"]] = 0 if neighbours is None else neighbours.distance(top)
    _frame_statistics(flat, S)
    return S


def _frame_statistics(flat, S):
    """The frame's own statistics of ``flat`` (n, 768) float32 into their columns of
    ``S`` (n, 11): mean, contrast, roughness_x/y, upright, clipped, darkest."""
    n = len(flat)
    x = flat.astype(np.float64)
    mean = x.sum(axis=1) / 768
    var = np.maximum(np.einsum("ni,ni->n", x, x) / 768 - mean**2, _VAR_FLOOR)
    T = x.reshape(n, 24, 32)

    def detail(d):  # mean squared difference, floored
        return np.einsum("nij,nij->n", d, d) / (d.shape[1] * d.shape[2]) + _DETAIL_FLOOR

    S[:, _COLUMN["mean"]] = mean
    S[:, _COLUMN["contrast"]] = 0.5 * np.log(var)
    rough_x = detail(T[:, :, 1:] - T[:, :, :-1]) / detail(T[:, :, 2:] - T[:, :, :-2])
    rough_y = detail(T[:, 1:] - T[:, :-1]) / detail(T[:, 2:] - T[:, :-2])
    S[:, _COLUMN["roughness_x"]] = np.log(rough_x)
    S[:, _COLUMN["roughness_y"]] = np.log(rough_y)
    S[:, _COLUMN["upright"]] = (x @ _TOP_MINUS_BOTTOM) / np.sqrt(var)
    S[:, _COLUMN["clipped"]] = (flat >= _CLIPPED).sum(axis=1) / 768   # count_nonzero: 2x
    S[:, _COLUMN["darkest"]] = x.min(axis=1)


class NoveltyDetector(BaseEstimator):
    """Scores how unlike the training frames each frame is, and cuts at a quantile.

    Fitted on the matrix of :func:`novelty_statistics` of the training frames (no
    labels). See the module docstring for the score.

    Parameters
    ----------
    quantile : float in (0, 1), default=0.99
        ``novelty_threshold_`` is this quantile of the training frames' scores.
    reference_quantile : float in (0.5, 1), default=0.99
        Each statistic is scaled so that its ``reference_quantile`` (upper side) or
        ``1 - reference_quantile`` (lower side) on the training frames is 1; a two-sided
        statistic uses ``(1 + reference_quantile) / 2`` and its complement.
    statistics : list of str or None, default=None
        The statistics used, a subset of :data:`STATISTICS`; None: all of them.
    below_cut : {"models", "all", "max"}, default="models"
        How the frames under the cut are ranked (the decisions are the same either way):
        by ``tau * t / (t + t_50)``, ``t`` the sum of the ``z`` of the
        :data:`MODEL_STATISTICS` used (``"models"``; all statistics used where
        ``statistics`` names none of them) or of all statistics used (``"all"``), or by
        the most unusual statistic's ``z`` (``"max"``: the score before 2026-12-15's
        fourth session, and that of detectors saved before it). Only the score changes:
        a cut other than ``novelty_threshold_`` applied to the score is not the max rule.

    Attributes
    ----------
    center_ : ndarray of shape (n_statistics,)
        Training median of each statistic (all of :data:`STATISTICS`).
    scale_high_, scale_low_ : ndarray of shape (n_statistics,)
        Distance from the median to the upper / lower reference quantile (inf where that
        side does not count, or is not used).
    novelty_threshold_ : float
        Frames scoring above it are novel.
    below_cut_ : str
        ``below_cut`` as fitted (absent from detectors saved before it: they rank by
        the max).
    sum_median_ : float
        ``t_50``, the median of the training frames' ``t`` above 0 (floored at 1e-12);
        absent with ``below_cut="max"``.
    statistic_names_ : list of str
        The names of the columns of the statistics matrix.

    Examples
    --------
    >>> import numpy as np
    >>> S = np.random.default_rng(0).standard_normal((1000, len(STATISTICS)))
    >>> det = NoveltyDetector().fit(S)
    >>> float(det.predict(S).mean())             # novel training frames: 1 - quantile
    0.01
    >>> bool(det.predict(S[:1] + [[9] + [0] * 10])[0])   # a huge free energy
    True
    """

    _parameter_constraints = {
        "quantile": [Interval(Real, 0, 1, closed="neither")],
        "reference_quantile": [Interval(Real, 0.5, 1, closed="neither")],
        "statistics": [list, tuple, None],
        "below_cut": [StrOptions({"models", "all", "max"})],
    }

    def __init__(self, quantile=DEFAULT_QUANTILE, reference_quantile=0.99, statistics=None,
                 below_cut="models"):
        self.quantile = quantile
        self.reference_quantile = reference_quantile
        self.statistics = statistics
        self.below_cut = below_cut

    def _check_loaded(self):
        """What :func:`tinyplaces.load` asks of a detector read from a file: a cut that
        is a number (a NaN cut calls no frame novel)."""
        cut = getattr(self, "novelty_threshold_", None)
        if cut is not None and not (isinstance(cut, Real) and not np.isnan(cut)):
            raise InputError(f"NoveltyDetector.novelty_threshold_ must be a number; got "
                             f"{cut!r}.")

    def _check(self, S, fitted=True):
        S = np.asarray(S, dtype=np.float64)
        # a detector saved before the later statistics existed also scores the matrices
        # of its day (their first columns are today's)
        need = len(self.center_) if fitted and hasattr(self, "center_") else len(STATISTICS)
        if (S.ndim != 2 or (S.shape[0] == 0 and not fitted) or S.shape[1] < need
                or (S.shape[1] != len(STATISTICS) and S.shape[1] != need)):
            raise InputError(f"novelty statistics must be an array (n_frames, "
                             f"{len(STATISTICS)}) from novelty_statistics"
                             + ("" if fitted else " of at least one frame")
                             + f"; got shape {S.shape}.")
        if fitted:
            check_fitted(self, "novelty_threshold_")
            # a detector saved before the later statistics existed scores the first ones
            S = S[:, :len(self.center_)]
        return S

    def fit(self, S, y=None):
        """Fit the standardisation and the cut on training statistics ``S`` (n, 11)."""
        validate_parameter_constraints(self._parameter_constraints, self.get_params(),
                                       caller_name=type(self).__name__)
        names = list(STATISTICS)
        used = names if self.statistics is None else list(self.statistics)
        unknown = sorted(set(used) - set(names))
        if unknown or not used:
            raise InputError(f"statistics must be a non-empty subset of {names}; got "
                             f"{self.statistics!r}.")
        S = self._check(S, fitted=False)
        # the tail share of each side: a two-sided statistic splits it between its sides
        tail = np.array([(1 - self.reference_quantile) / (2 if STATISTICS[n] == "both" else 1)
                         for n in names])
        center = np.median(S, axis=0)
        hi = np.array([np.quantile(S[:, k], 1 - t) for k, t in enumerate(tail)]) - center
        lo = center - np.array([np.quantile(S[:, k], t) for k, t in enumerate(tail)])
        # a statistic constant on the training frames: any change is novel (tiny scale)
        spread = np.maximum(np.abs(center), 1.0) * 1e-6
        spread = np.maximum(spread, [_MIN_SCALE.get(n, 0.0) for n in names])
        hi, lo = np.maximum(hi, spread), np.maximum(lo, spread)
        for k, name in enumerate(names):
            side = STATISTICS[name] if name in used else "none"
            if side not in ("high", "both"):
                hi[k] = np.inf
            if side not in ("low", "both"):
                lo[k] = np.inf
        self.center_, self.scale_high_, self.scale_low_ = center, hi, lo
        self.statistic_names_ = names
        Z = self._z(S)
        self.novelty_threshold_ = float(np.quantile(Z.max(axis=1), self.quantile))
        self.below_cut_ = self.below_cut
        if self.below_cut != "max":
            # the median of the training frames' t above 0 (a frame at or below the
            # median of every summed statistic sums to 0: with one one-sided statistic,
            # half the frames; their 0 would make the squash a step)
            t = self._total(Z)
            t = t[t > 0]
            self.sum_median_ = max(float(np.median(t)) if len(t) else 0.0, 1e-12)
        return self

    def _z(self, S):
        """Per statistic, how far beyond normal on its novel side(s); (n, 11)."""
        d = S - self.center_
        return np.maximum(d / self.scale_high_, -d / self.scale_low_)

    def _score(self, S):
        Z = self._z(S)
        top = Z.max(axis=1)
        # a detector saved before below_cut existed ranks by the max, as it did
        if getattr(self, "below_cut_", "max") == "max":
            return top
        tau = self.novelty_threshold_
        if not np.isfinite(tau):   # a cut set to +-inf: nothing to squash under (m)
            return top
        under = ~(top > tau) & ~np.isnan(top)          # a NaN statistic stays NaN
        t = self._total(Z[under])
        top[under] = tau * (t / (t + self.sum_median_))  # never above tau, even near inf
        return top

    def _ranking_columns(self):
        """The columns whose ``z`` are summed under the cut: the statistics used (all
        of them with ``below_cut="all"``, the :data:`MODEL_STATISTICS` among them with
        ``"models"``, or all used where none of those is)."""
        names = self.statistic_names_[:len(self.center_)]
        used = np.flatnonzero(np.isfinite(self.scale_high_) | np.isfinite(self.scale_low_))
        if self.below_cut_ == "all":
            return used
        if self.below_cut_ != "models":
            raise InputError(f"NoveltyDetector.below_cut_ must be 'models', 'all' or "
                             f"'max'; got {self.below_cut_!r}.")
        models = [k for k in used if names[k] in MODEL_STATISTICS]
        return models or used

    def _ranked(self):
        """:meth:`_ranking_columns` as an index array, found once for the arrays and the
        ``below_cut_`` it depends on (a robot's every frame would find it again: 10 us)."""
        key = (self.below_cut_, len(self.center_), self.statistic_names_, self.scale_high_,
               self.scale_low_)
        kept = getattr(self, "_ranked_kept", None)
        if kept is None or any(a is not b for a, b in zip(kept[0], key, strict=True)):
            kept = self._ranked_kept = (key, np.asarray(self._ranking_columns(),
                                                        dtype=np.intp))
        return kept[1]

    def _total(self, Z):
        """``t``: the sum of the ``z`` (n, n_statistics) that rank the frames under the
        cut; (n,)."""
        return Z[:, self._ranked()].sum(axis=1)

    def score_samples(self, S):
        """Novelty score of each frame (higher: less like the training frames; above
        ``novelty_threshold_``: novel, by the most unusual statistic); see the module
        docstring. Shape (n,)."""
        return self._score(self._check(S))

    def predict(self, S):
        """True for the frames scoring above ``novelty_threshold_``; shape (n,)."""
        return self.score_samples(S) > self.novelty_threshold_

    def explain(self, S):
        """The name of each frame's most unusual statistic (the one that decides the
        cut; under it the score sums several); shape (n,)."""
        return np.asarray(self.statistic_names_)[self._z(self._check(S)).argmax(axis=1)]


def energy_score(logits, temperature=1.0):
    """The negative free energy of a classifier's logits as a novelty score (Liu et al.
    2020): ``-T log sum_k exp(z_k / T)``, higher for frames the classifier gives less
    evidence for any class; shape (n,).

    Parameters
    ----------
    logits : ndarray of shape (n, n_classes)
    temperature : float, default=1.0
    """
    z = np.asarray(logits, dtype=np.float64)
    return -temperature * logsumexp(z / temperature, axis=1)


class ClassMahalanobis(BaseEstimator):
    """Class-conditional Gaussians with one shared covariance (Lee et al. 2018): a frame's
    novelty is its squared Mahalanobis distance to the nearest class mean,

        score(f) = min_c (f - mu_c)^T S^{-1} (f - mu_c),
        S = 1/n sum_i (f_i - mu_{y_i}) (f_i - mu_{y_i})^T + ridge * I

    (the within-class scatter of the training features; ``ridge`` keeps it invertible).

    Parameters
    ----------
    ridge : float, default=1e-6

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
    means_ : ndarray of shape (n_classes, n_features)
    precision_ : ndarray of shape (n_features, n_features)
        ``S^{-1}``.
    """

    _parameter_constraints = {"ridge": [Interval(Real, 0, None, closed="left")]}

    def __init__(self, ridge=1e-6):
        self.ridge = ridge

    def fit(self, F, y):
        """Fit the class means and the shared covariance on features ``F`` (n, d) of the
        classes ``y`` (n,)."""
        validate_parameter_constraints(self._parameter_constraints, self.get_params(),
                                       caller_name=type(self).__name__)
        F = np.asarray(F, dtype=np.float64)
        y = np.asarray(y)
        if F.ndim != 2 or len(F) != len(y) or len(F) == 0:
            raise InputError(f"features must be (n_frames, n_features) with one label a "
                             f"frame; got shape {F.shape} and {len(y)} labels.")
        self.classes_, code = np.unique(y, return_inverse=True)
        self.means_ = np.stack([F[code == k].mean(axis=0) for k in range(len(self.classes_))])
        R = F - self.means_[code]
        S = R.T @ R / len(F) + self.ridge * np.eye(F.shape[1])
        self.precision_ = np.linalg.pinv(S, hermitian=True)
        return self

    def score_samples(self, F):
        """Squared Mahalanobis distance to the nearest class mean; shape (n,)."""
        check_is_fitted(self, "precision_")
        F = np.asarray(F, dtype=np.float64)
        FP = F @ self.precision_                                         # (n, d)
        MP = self.means_ @ self.precision_                               # (k, d)
        d = (np.einsum("nd,nd->n", FP, F)[:, None] - 2 * FP @ self.means_.T
             + np.einsum("kd,kd->k", MP, self.means_)[None])             # (n, k)
        return np.maximum(d.min(axis=1), 0)
