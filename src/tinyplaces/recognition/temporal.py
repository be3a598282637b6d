"""Temporal integration: a forward (filtering) HMM over a sequence of per-frame posteriors.

The robot moves slowly through rooms (5 frames a second in COLD), so the room at frame
``t`` is very likely the room at frame ``t - 1``. :class:`HMMFilter` treats the room as the
hidden state of a first-order Markov chain whose transition matrix is counted on the
training label sequences, and the classifier's per-frame output as the observation.

Emission model. A discriminative classifier gives ``P(room | frame)``, not the likelihood
``p(frame | room)`` an HMM needs. Two choices are offered:

- ``emission="scaled"`` (the hybrid HMM/ANN trick, Bourlard & Morgan 1994): by Bayes,
  ``p(frame | room) = P(room | frame) p(frame) / P(room)``; ``p(frame)`` is the same for
  every room and cancels in the normalised filter, so the *scaled likelihood*
  ``P(room | frame) / P(room)`` stands in for the likelihood, ``P(room)`` being
  ``class_prior_``, the label frequencies of the training sequences. Exact when the
  classifier is calibrated on the test data's distribution.
- ``emission="posterior"`` (the default): the posteriors are used unchanged, which counts
  the room prior twice (once in the classifier, once in the transitions). Under an
  illumination change the classifier is no longer calibrated, and dividing by the prior
  then inflates the rare rooms; on the simulated COLD world (quick mode, one lab) the
  scaled filter lowered accuracy below single frames in every setting tried, the
  posterior filter never did. Both are reported by the experiments.

Forward recursion (filtering, no look-ahead: usable online)::

    alpha_1(j) ∝ startprob_(j) e_1(j)
    alpha_t(j) ∝ [sum_i alpha_{t-1}(i) transmat_(i, j)] e_t(j),   sum_j alpha_t(j) = 1

``alpha_t`` is ``P(room_t | frames_1..t)``, the filtered posterior. A frame flagged as
novel (a covered lens, a room of a kind never seen: see
:mod:`tinyplaces.recognition.novelty`) carries no evidence about the room: its emission is
1 for every room, so the filter only predicts, ``alpha_t ∝ alpha_{t-1} @ transmat_``.

References
----------
L. Rabiner, "A tutorial on hidden Markov models and selected applications in speech
recognition", Proc. IEEE 77(2), 1989.
H. Bourlard, N. Morgan, "Connectionist Speech Recognition: A Hybrid Approach", 1994.
A. Hasasneh, E. Frenoux, P. Tarroux, "Semantic Place Recognition based on Deep Belief
Networks and Tiny Images", ICINCO 2012 (temporal integration proposed as future work).
"""

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted

from tinyplaces._validation import Interval, Real, StrOptions, validate_parameter_constraints
from tinyplaces.exceptions import InputError

__all__ = ["HMMFilter", "check_lengths"]

# Floor on emissions: a classifier that says exactly 0 for the true room would otherwise
# lock the filter out of that room for ever.
_EMISSION_FLOOR = 1e-12


def check_lengths(lengths, n_samples, *, name="lengths"):
    """Return ``lengths`` as an int array summing to ``n_samples`` (None -> one sequence).

    Raises ``ValueError`` naming the problem when a length is not a positive integer or the
    lengths do not add up to the number of frames.
    """
    if lengths is None:
        return np.array([n_samples], dtype=np.int64)
    arr = np.asarray(lengths)
    if arr.ndim != 1 or arr.size == 0 or arr.dtype.kind not in "iu":
        raise InputError(f"{name} must be a non-empty 1-D array of integers (hmmlearn's "
                         f"lengths); got {lengths!r}.")
    if (arr <= 0).any():
        raise InputError(f"{name} must all be positive; got {arr.tolist()}.")
    if int(arr.sum()) != n_samples:
        raise InputError(f"{name} sum to {int(arr.sum())}, but there are {n_samples} "
                         f"frames.")
    return arr.astype(np.int64)


class HMMFilter(BaseEstimator):
    """Forward HMM filter over sequences of per-frame class probabilities.

    Parameters
    ----------
    smoothing : float, default=1.0
        Additive (Laplace) count added to every transition, start and prior count before
        normalising, so that no transition seen zero times in training is impossible.
    emission : {"posterior", "scaled"}, default="posterior"
        How the classifier's posteriors enter as emissions: ``"posterior"`` uses them as
        they are; ``"scaled"`` divides them by ``class_prior_`` (scaled likelihoods). See
        the module docstring for why the default is ``"posterior"``.
    classes : array-like of shape (n_classes,), default=None
        The class order of the probability columns (the classifier's ``classes_``). None
        takes the sorted unique training labels.

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
        The states, in the order of the probability columns.
    transmat_ : ndarray of shape (n_classes, n_classes)
        ``transmat_[i, j] = P(room_t = j | room_{t-1} = i)``, rows sum to 1.
    startprob_ : ndarray of shape (n_classes,)
        Distribution of the first frame's room.
    class_prior_ : ndarray of shape (n_classes,)
        Label frequencies of the training frames (the divisor of scaled likelihoods),
        smoothed like the counts.

    Notes
    -----
    Filtering only (no smoothing pass), so the posterior at frame ``t`` never uses later
    frames and :meth:`update` gives exactly the rows of :meth:`predict_proba`. Emissions are
    floored at 1e-12. The threshold of :func:`tinyplaces.recognition.decide` applies to the
    filtered posterior like to any other.

    References
    ----------
    L. Rabiner, Proc. IEEE 77(2), 1989. H. Bourlard, N. Morgan, 1994. Hasasneh, Frenoux,
    Tarroux, ICINCO 2012.

    Examples
    --------
    >>> import numpy as np
    >>> from tinyplaces import HMMFilter
    >>> hmm = HMMFilter().fit(["CR"] * 20 + ["KT"] * 20)  # long stays: sticky transitions
    >>> P = np.array([[0.9, 0.1], [0.4, 0.6], [0.8, 0.2]])
    >>> hmm.predict(P).tolist()
    ['CR', 'CR', 'CR']
    >>> _ = hmm.reset()
    >>> hmm.update([0.9, 0.1]).round(2).tolist()  # online, one frame at a time
    [0.95, 0.05]
    """

    _parameter_constraints = {
        "smoothing": [Interval(Real, 0, None, closed="neither")],
        "emission": [StrOptions({"scaled", "posterior"})],
        "classes": ["array-like", None],
    }

    def __init__(self, smoothing=1.0, emission="posterior", classes=None):
        self.smoothing = smoothing
        self.emission = emission
        self.classes = classes

    def fit(self, y, lengths=None):
        """Count transitions, starts and priors on training label sequences.

        Parameters
        ----------
        y : array-like of shape (n_frames,)
            Room labels of the training frames, in time order within each sequence.
        lengths : array-like of int, default=None
            Lengths of the consecutive sequences in ``y`` (hmmlearn's ``lengths``); None is
            one sequence. No transition is counted across a sequence boundary.

        Returns
        -------
        self : HMMFilter
        """
        validate_parameter_constraints(self._parameter_constraints, self.get_params(),
                                       caller_name=type(self).__name__)
        y = np.asarray(y)
        if y.ndim != 1 or y.size == 0:
            raise InputError(f"y for HMMFilter.fit must be a non-empty 1-D array of labels; "
                             f"got shape {y.shape}.")
        lengths = check_lengths(lengths, y.size)
        classes = np.unique(y) if self.classes is None else np.asarray(self.classes)
        if len(np.unique(classes)) != len(classes):
            raise InputError(f"classes for HMMFilter must be distinct; got {classes.tolist()}.")
        order = np.argsort(classes, kind="stable")
        pos = np.searchsorted(classes[order], y)
        pos = np.clip(pos, 0, len(classes) - 1)
        states = order[pos]
        unknown = classes[states] != y
        if unknown.any():
            raise InputError(f"y holds labels not in classes: "
                             f"{sorted(set(y[unknown].tolist()))}; classes are "
                             f"{classes.tolist()}.")
        k = len(classes)
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        trans = np.zeros((k, k))
        inside = np.ones(y.size, dtype=bool)  # frame t has a predecessor in its sequence
        inside[starts] = False
        np.add.at(trans, (states[np.flatnonzero(inside) - 1], states[inside]), 1.0)
        trans += self.smoothing
        start = np.bincount(states[starts], minlength=k) + self.smoothing
        prior = np.bincount(states, minlength=k) + self.smoothing
        self.classes_ = classes
        self.transmat_ = trans / trans.sum(axis=1, keepdims=True)
        self.startprob_ = start / start.sum()
        self.class_prior_ = prior / prior.sum()
        self.reset()
        return self

    # -- the mathematics --------------------------------------------------------------

    def _emissions(self, P):
        """e_t(j) = P_t(j) (posterior) or P_t(j) / class_prior_(j) (scaled), floored;
        (n, k)."""
        P = self._check_proba(P)
        E = np.maximum(P, _EMISSION_FLOOR)
        if self.emission == "scaled":
            E = E / self.class_prior_
        return E

    def _forward_step(self, alpha_prev, e):
        """alpha_t ∝ (alpha_{t-1} @ transmat_) * e_t, or startprob_ * e_1 when first."""
        pred = self.startprob_ if alpha_prev is None else alpha_prev @ self.transmat_
        alpha = pred * e
        total = alpha.sum()
        if not np.isfinite(total) or total <= 0:  # underflow: fall back to the prediction
            return pred / pred.sum()
        return alpha / total

    @staticmethod
    def _check_novel(novel, n):
        """``novel`` as a boolean mask of ``n`` frames (None: none)."""
        if novel is None:
            return np.zeros(n, dtype=bool)
        mask = np.asarray(novel)
        if mask.shape != (n,) or mask.dtype != bool:
            raise InputError(f"novel must be a boolean array with one entry per frame "
                             f"({n}); got {novel!r}.")
        return mask

    def _check_proba(self, P):
        check_is_fitted(self, "transmat_")
        P = np.asarray(P, dtype=np.float64)
        k = len(self.classes_)
        if P.ndim != 2 or P.shape[1] != k:
            raise InputError(f"probabilities for HMMFilter must have shape (n_frames, {k}) "
                             f"(one column per class of {self.classes_.tolist()}); got "
                             f"shape {P.shape}.")
        if not np.isfinite(P).all() or (P < 0).any():
            raise InputError("probabilities for HMMFilter must be finite and non-negative.")
        return P

    # -- offline ------------------------------------------------------------------------

    def predict_proba(self, P, lengths=None, novel=None):
        """Filtered posteriors ``P(room_t | frames_1..t)`` of every frame.

        Parameters
        ----------
        P : array-like of shape (n_frames, n_classes)
            Per-frame class probabilities (e.g. ``PlaceRecognizer.predict_proba``), columns
            in the order of ``classes_``.
        lengths : array-like of int, default=None
            Sequence lengths; the filter restarts from ``startprob_`` at each sequence.
        novel : array-like of bool, shape (n_frames,), default=None
            Frames that carry no evidence (``PlaceRecognizer.is_novel``): the filter
            predicts over them without updating. None: every frame is evidence.

        Returns
        -------
        ndarray of shape (n_frames, n_classes)
        """
        E = self._emissions(P)
        E[self._check_novel(novel, E.shape[0])] = 1.0   # no evidence: prediction only
        lengths = check_lengths(lengths, E.shape[0])
        out = np.empty_like(E)
        t = 0
        for n in lengths:
            alpha = None
            for i in range(t, t + n):
                alpha = self._forward_step(alpha, E[i])
                out[i] = alpha
            t += n
        return out

    def predict(self, P, lengths=None, threshold=None, unknown_label="unknown", novel=None):
        """Room of each frame from the filtered posterior, ``unknown_label`` below threshold.

        Parameters
        ----------
        P, lengths, novel : see :meth:`predict_proba`.
        threshold : float in [0, 1], default=None
            None accepts every frame.
        unknown_label : str, default="unknown"

        Returns
        -------
        ndarray of shape (n_frames,)
        """
        from tinyplaces.recognition.decision import decide

        return decide(self.predict_proba(P, lengths, novel), self.classes_,
                      threshold=threshold, unknown_label=unknown_label)

    # -- online -------------------------------------------------------------------------

    def _check_loaded(self):
        """What :func:`tinyplaces.load` asks of a filter read from a file: its
        probabilities are probabilities, of as many states as classes."""
        if not hasattr(self, "classes_"):
            return
        k = len(self.classes_)
        for name, shape in (("transmat_", (k, k)), ("startprob_", (k,)),
                            ("class_prior_", (k,))):
            a = getattr(self, name, None)
            if not isinstance(a, np.ndarray) or a.shape != shape or a.dtype.kind != "f":
                raise InputError(f"HMMFilter.{name} must be a float array of shape {shape} "
                                 f"({k} classes); got "
                                 f"{getattr(a, 'shape', type(a).__name__)}.")
            if (not np.isfinite(a).all() or (a < 0).any()
                    or not np.allclose(a.sum(axis=-1), 1.0, rtol=0, atol=1e-6)):
                raise InputError(f"HMMFilter.{name} must hold probabilities (finite, not "
                                 f"negative, {'each row ' if a.ndim == 2 else ''}summing "
                                 "to 1).")

    def reset(self):
        """Forget the past: the next :meth:`update` starts a new sequence."""
        self._alpha = None
        return self

    def update(self, p, novel=False):
        """Filter one new frame and return its posterior (what a robot calls per frame).

        Parameters
        ----------
        p : array-like of shape (n_classes,)
            The classifier's probabilities for the new frame.
        novel : bool, default=False
            The frame is novel (``PlaceRecognizer.is_novel``): it carries no evidence,
            the filter only predicts (``p`` is checked but not used).

        Returns
        -------
        ndarray of shape (n_classes,)
            ``P(room_t | frames_1..t)``.
        """
        if isinstance(novel, np.ndarray) and novel.dtype == bool and novel.size == 1:
            novel = bool(novel.reshape(()))   # is_novel(one frame)'s (1,), or a 0-d flag
        if not isinstance(novel, (bool, np.bool_)):   # "False" is truthy: a novel frame
            raise InputError(f"novel must be True or False (the frame's is_novel); got "
                             f"{novel!r}.")
        e = self._emissions(np.asarray(p, dtype=np.float64).reshape(1, -1))[0]
        if novel:
            e = np.ones_like(e)
        self._alpha = self._forward_step(getattr(self, "_alpha", None), e)
        return self._alpha.copy()
