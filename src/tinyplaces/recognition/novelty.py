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
    orientation      w . (h(v) - h(v')), h the first RBM's hidden probabilities: the
                     log-odds of "the frame is upside down" of a logistic regression
                     trained (:func:`fit_orientation`) to tell the training frames from
                     their rotated copies (0 without one)

Roughness compares the detail at one pixel with the detail at two, whatever the contrast
and the content: a sharp edge gives about log(1/2), a ramp (an edge blurred over several
pixels) log(1/4), pixel noise log(1).

:class:`NoveltyDetector` standardises each statistic against its training distribution,
on the side(s) where it signals novelty, so that 1 is as unusual as the ``1 -
reference_quantile`` most unusual training frames by that statistic (a two-sided one
gives half of that share to each side, so that every statistic flags as many training
frames at 1)::

    z_k = (s_k - median_k) / (q_k - median_k)     q_k its reference quantile on that side

and scores a frame by its most unusual statistic, ``score = max_k z_k``. The cut
``novelty_threshold_`` is the ``quantile`` of the training frames' scores: about ``1 -
quantile`` of frames like the training frames are called novel. It needs no labels and
no classifier: the DBN serves as the density model of normal frames whatever classifies
them.

References
----------
G. E. Hinton, "A practical guide to training restricted Boltzmann machines", UTML TR
2010-003, 2010 (free energy). A. Hasasneh, E. Frenoux, P. Tarroux, ICINCO 2012.
D. Hendrycks, K. Gimpel, "A baseline for detecting misclassified and out-of-distribution
examples in neural networks", ICLR 2017 (the max-softmax score compared with).
K. Lee, K. Lee, H. Lee, J. Shin, "A simple unified framework for detecting
out-of-distribution samples and adversarial attacks", NeurIPS 2018
(:class:`ClassMahalanobis`). W. Liu, X. Wang, J. Owens, Y. Li, "Energy-based
out-of-distribution detection", NeurIPS 2020 (:func:`energy_score`).
"""

from numbers import Real

import numpy as np
from scipy.special import expit, logsumexp
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted

from tinyplaces._validation import Interval, validate_parameter_constraints
from tinyplaces.exceptions import InputError

__all__ = ["DEFAULT_QUANTILE", "ORIENTATION_C", "STATISTICS", "ClassMahalanobis",
           "NoveltyDetector", "energy_score", "fit_orientation", "novelty_statistics",
           "rotated_frames"]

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
}

# L2 penalty of the orientation regression (scikit-learn's C); chosen on the development
# world (see DEVELOPERS.md).
ORIENTATION_C = 0.1

# Floors: a uniform frame has zero variance and no detail, and its log contrast and
# roughness must still be finite (it scores as novel on contrast).
_VAR_FLOOR = 1e-6
_DETAIL_FLOOR = 1e-9

# mean(top half) - mean(bottom half) of a flat tiny image, as one product
_TOP_MINUS_BOTTOM = np.r_[np.full(384, 1 / 384), np.full(384, -1 / 384)]


def rotated_frames(tiny):
    """Tiny images rotated by 180 degrees, (n, 768) float32 (the upside-down hypothesis)."""
    T = np.asarray(tiny, dtype=np.float32)
    return np.ascontiguousarray(T.reshape(len(T), 24, 32)[:, ::-1, ::-1]).reshape(-1, 768)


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
    and of its rotated copy), (n, n_hidden), and the free energies of both, (2n,)."""
    layer = _first_layer(dbn)
    V = np.asarray(_both_orientations(flat, whiten, whitened), dtype=layer.components_.dtype)
    X = layer._hidden_input(V)                                         # (2n, n_hidden)
    F = layer._free_energy(V, hidden_input=X)                          # (2n,)
    H = expit(X, out=X)
    n = len(flat)
    return H[:n] - H[n:], F


def fit_orientation(tiny, whiten, dbn, C=ORIENTATION_C):
    """Weights of the ``orientation`` statistic, learned from upright training frames.

    A logistic regression without intercept tells each frame ``x`` from its rotated copy
    by ``P(x is upside down) = sigmoid(w . (h(x) - h(x')))``, ``x'`` the rotated ``x``
    and ``h`` the first RBM's hidden probabilities of the whitened frame: trained on the
    frames (label 0) and their rotated copies (label 1), whose pair differences are each
    other's negatives. Self-supervised: no labels, the rotation makes them. The rooms'
    up/down structure (floor below, ceiling lights above) is what it learns.

    Parameters
    ----------
    tiny : ndarray of shape (n, 768) or (n, 24, 32)
        Upright training frames, float in [0, 1].
    whiten, dbn
        As for :func:`novelty_statistics`.
    C : float, default=ORIENTATION_C
        Inverse L2 penalty (scikit-learn's ``C``).

    Returns
    -------
    ndarray of shape (n_hidden,), float64
    """
    from sklearn.linear_model import LogisticRegression

    flat = np.asarray(tiny, dtype=np.float32).reshape(-1, 768)
    D = _orientation_pairs(flat, whiten, dbn)[0].astype(np.float64)       # (n, n_hidden)
    y = np.r_[np.zeros(len(D)), np.ones(len(D))]
    model = LogisticRegression(C=C, fit_intercept=False, max_iter=1000)
    return model.fit(np.concatenate([D, -D]), y).coef_[0].copy()


def novelty_statistics(tiny, whiten, dbn, whitened=None, orientation=None):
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
    orientation : ndarray of shape (n_hidden,) or None
        The weights of :func:`fit_orientation`; None: the ``orientation`` column is 0.

    Returns
    -------
    ndarray of shape (n, 8), float64
    """
    flat = np.asarray(tiny, dtype=np.float32).reshape(-1, 768)            # (n, 768)
    n = len(flat)
    D, F = _orientation_pairs(flat, whiten, dbn, whitened)
    f1, upside = F[:n], F[:n] - F[n:]
    orient = np.zeros(n) if orientation is None else D.astype(np.float64) @ orientation
    # the frame's own statistics, in few calls (a robot classifies one frame at a time)
    x = flat.astype(np.float64)
    mean = x.sum(axis=1) / 768
    var = np.maximum(np.einsum("ni,ni->n", x, x) / 768 - mean**2, _VAR_FLOOR)
    T = x.reshape(n, 24, 32)

    def detail(d):  # mean squared difference, floored
        return np.einsum("nij,nij->n", d, d) / (d.shape[1] * d.shape[2]) + _DETAIL_FLOOR

    rough_x = np.log(detail(T[:, :, 1:] - T[:, :, :-1]) / detail(T[:, :, 2:] - T[:, :, :-2]))
    rough_y = np.log(detail(T[:, 1:] - T[:, :-1]) / detail(T[:, 2:] - T[:, :-2]))
    upright = (x @ _TOP_MINUS_BOTTOM) / np.sqrt(var)
    return np.column_stack([f1, upside, mean, 0.5 * np.log(var), rough_x, rough_y, upright,
                            orient])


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

    Attributes
    ----------
    center_ : ndarray of shape (n_statistics,)
        Training median of each statistic (all of :data:`STATISTICS`).
    scale_high_, scale_low_ : ndarray of shape (n_statistics,)
        Distance from the median to the upper / lower reference quantile (inf where that
        side does not count, or is not used).
    novelty_threshold_ : float
        Frames scoring above it are novel.
    statistic_names_ : list of str
        The names of the columns of the statistics matrix.

    Examples
    --------
    >>> import numpy as np
    >>> S = np.random.default_rng(0).standard_normal((1000, len(STATISTICS)))
    >>> det = NoveltyDetector().fit(S)
    >>> float(det.predict(S).mean())             # novel training frames: 1 - quantile
    0.01
    >>> bool(det.predict(S[:1] + [[9, 0, 0, 0, 0, 0, 0, 0]])[0])   # a huge free energy
    True
    """

    _parameter_constraints = {
        "quantile": [Interval(Real, 0, 1, closed="neither")],
        "reference_quantile": [Interval(Real, 0.5, 1, closed="neither")],
        "statistics": [list, tuple, None],
    }

    def __init__(self, quantile=DEFAULT_QUANTILE, reference_quantile=0.99, statistics=None):
        self.quantile = quantile
        self.reference_quantile = reference_quantile
        self.statistics = statistics

    def _check(self, S, fitted=True):
        S = np.asarray(S, dtype=np.float64)
        if S.ndim != 2 or S.shape[1] != len(STATISTICS) or S.shape[0] == 0:
            raise InputError(f"novelty statistics must be a non-empty array (n_frames, "
                             f"{len(STATISTICS)}) from novelty_statistics; got shape "
                             f"{S.shape}.")
        if fitted:
            check_is_fitted(self, "novelty_threshold_")
            # a detector saved before the later statistics existed scores the first ones
            S = S[:, :len(self.center_)]
        return S

    def fit(self, S, y=None):
        """Fit the standardisation and the cut on training statistics ``S`` (n, 8)."""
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
        hi, lo = np.maximum(hi, spread), np.maximum(lo, spread)
        for k, name in enumerate(names):
            side = STATISTICS[name] if name in used else "none"
            if side not in ("high", "both"):
                hi[k] = np.inf
            if side not in ("low", "both"):
                lo[k] = np.inf
        self.center_, self.scale_high_, self.scale_low_ = center, hi, lo
        self.statistic_names_ = names
        self.novelty_threshold_ = float(np.quantile(self._score(S), self.quantile))
        return self

    def _z(self, S):
        """Per statistic, how far beyond normal on its novel side(s); (n, 8)."""
        d = S - self.center_
        return np.maximum(d / self.scale_high_, -d / self.scale_low_)

    def _score(self, S):
        return self._z(S).max(axis=1)

    def score_samples(self, S):
        """Novelty score of each frame, ``max_k z_k`` (higher: less like the training
        frames); shape (n,)."""
        return self._score(self._check(S))

    def predict(self, S):
        """True for the frames scoring above ``novelty_threshold_``; shape (n,)."""
        return self.score_samples(S) > self.novelty_threshold_

    def explain(self, S):
        """The name of each frame's most unusual statistic; shape (n,)."""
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
