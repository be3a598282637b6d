"""PlaceRecognizer: tiny images -> ZCA whitening -> DBN (768-256-128) -> softmax (or SVM),
or tiny images -> a small convolutional network.

The paper's recognizer as one scikit-learn estimator. Inside it is a
:class:`sklearn.pipeline.Pipeline`::

    TinyImages -> ZCAWhitening -> DBN (768-256-128) -> StandardScaler -> LogisticRegression
     (n, 768)      (n, 768)          (n, 128)          (n, 128)        (n, n_classes)

(the paper's settings; with the recommended ones, the defaults, the DBN is 768-512-128
and gives both layers' codes side by side, (n, 640)).

The standardisation (fitted, like the DBN, without labels) is not in the paper: it makes
the classifier's L2 penalty independent of the scale of the activations. With
``features="pixels"`` the DBN is dropped (the paper-style baseline: the same softmax on
the whitened pixels) and ``head="svm"`` putting a linear SVM on the same features (the
paper's SVM row). With ``features="cnn"`` the pipeline is ``TinyImages -> TinyCNN``
(:class:`tinyplaces.recognition.cnn.TinyCNN`, PyTorch): the network, with its own input
normalisation, takes the tiny images (n, 24, 32) and gives the probabilities; the
threshold and the temporal filter apply to them as to the softmax's.

The paper learns the DBN "alphabet" once, without labels, and only the classifier per
training sequence; :meth:`PlaceRecognizer.fit_features` and :meth:`PlaceRecognizer.fit_head`
are those two stages, and :meth:`PlaceRecognizer.fit` runs both on the same images.

References
----------
A. Hasasneh, E. Frenoux, P. Tarroux, "Semantic Place Recognition based on Deep Belief
Networks and Tiny Images", ICINCO 2012.
G. E. Hinton, R. R. Salakhutdinov, "Reducing the dimensionality of data with neural
networks", Science 313, 2006.
"""

import copy
from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin, TransformerMixin, clone
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.utils.validation import column_or_1d

from tinyplaces._threads import few_frames
from tinyplaces._validation import (
    Interval,
    StrOptions,
    check_fitted,
    control_characters,
    validate_parameter_constraints,
)
from tinyplaces.exceptions import InputError
from tinyplaces.recognition._frame import frame_plan
from tinyplaces.recognition.calibration import (
    block_folds,
    fit_with_temperature,
    held_out_blocks,
)
from tinyplaces.recognition.decision import DEFAULT_THRESHOLD, decide, mark_novel
from tinyplaces.recognition.finetune import DEFAULT_FINE_TUNE
from tinyplaces.recognition.novelty import (
    DEFAULT_QUANTILE,
    STATISTICS,
    CodeNeighbours,
    NoveltyDetector,
    OrientationMLP,
    _statistics_and_codes,
    rotated_frames,
    top_codes,
)
from tinyplaces.recognition.temporal import HMMFilter, check_lengths

__all__ = ["DEFAULT_C", "DEFAULT_DBN", "DEFAULT_TINY", "DEFAULT_WHITENING", "PAPER",
           "RECOMMENDED", "PlaceRecognizer", "default_dbn_params", "make_head"]

DEFAULT_TINY = {"n_jobs": -1}

# The recommended settings, PlaceRecognizer's defaults: ``PlaceRecognizer()`` is
# ``PlaceRecognizer(**RECOMMENDED)``. The study of issue 10 (benchmarks/study_alphabet.py,
# tables in docs/study_alphabet.md) found them on the development world (simulated, seed
# 1) and the Places365 photographs' train/eval split, never on the default seed-0 world.
# Each ingredient and why:
# - whitened data at unit variance (the Gaussian RBM's sigma = 1 assumes it; epsilon
#   0.01 leaves ~0.35 std on the simulated world), epsilon 0.001: more of the fine
#   directions, so that a filter can be compact;
# - first-layer learning rate 0.01 (0.002 moves the 768x512 weights too little in 100
#   epochs), sparsity target 0.05 at cost 0.5 (Lee et al. 2008) *and* L1 weight decay
#   0.005: together, and only together, they make the first-layer filters localized
#   (median spread 2 px against 11.5 px for random filters; either alone leaves them
#   image-wide: the data are nearly rotation-symmetric once whitened, and L1 plus sparse
#   units break that symmetry towards local parts);
# - 512 first-layer units: +2.6 points over 256 on the development world;
# - the softmax reads both layers' codes side by side (the DBN's output="all": the 512
#   first-layer parts and the 128 codes above them), not the top layer alone: +1.2 /
#   +0.8 / +1.1 points on the development world for three DBN seeds, +1.2 / -1.3 / -0.7
#   on the photographs (within their noise: 600 images); the first layer alone lost
#   0.6-1.0 on the development world (benchmarks/study_layers.py, docs/study_alphabet.md);
# - every training frame also mirrored left to right (augment="flip"), for the whitening,
#   the DBN and the classifier: a room seen from the mirrored pose is the same room
#   (benchmarks/study_flip.py, docs/study_alphabet.md: +2.0 / +3.7 / +2.2 points on the
#   photographs over three DBN seeds, -0.4 / -0.2 on the development world; the same
#   flips lower the pixel softmax, whose rows keep the frames as they are);
# - the DBN and the softmax fine-tuned together (fine_tune="auto": from 1,000 training
#   frames), on shifted frames (finetune.DEFAULT_FINE_TUNE, max_shift 2): on the
#   photographs' development split 35.5 / 35.5 / 33.5 % against the softmax alone's
#   28.9 / 27.8 / 27.1 % (three DBN seeds), on the development world level with it
#   (benchmarks/study_finetune_shift.py, docs/study_alphabet.md).
DEFAULT_WHITENING = {"epsilon": 0.001, "unit_variance": True}  # whitening_params=None
# dbn_params=None: the first layer's settings below, the DBN's defaults above it
_RECOMMENDED_FIRST_LAYER = {"learning_rate": 0.01, "sparsity_target": 0.05,
                            "sparsity_cost": 0.5, "weight_decay_l1": 0.005}
DEFAULT_DBN = {"layer_params": [_RECOMMENDED_FIRST_LAYER, {}], "output": "all"}
RECOMMENDED = {
    "hidden_layer_sizes": (512, 128),
    "n_iter": 100,
    "batch_size": 100,
    "whitening_params": DEFAULT_WHITENING,
    "dbn_params": DEFAULT_DBN,
    "augment": "flip",
    "fine_tune": "auto",
}

# The paper's settings exactly (its section 5): 768-256-128, 100 epochs, batch 100,
# learning rate 0.002 and weight decay 0.0002 in both layers, momentum (0.5 for 5 epochs,
# then 0.9), with the regularised ZCA these defaults had before the study (epsilon 0.01,
# not rescaled; the paper does not give its epsilon). ``PlaceRecognizer(**PAPER)``;
# reproduce's "paper" row. The Bernoulli RBM's own default learning rate is 0.02, so the
# top layer's 0.002 is written out (before issue 10 reproduce's row trained it at 0.02).
PAPER = {
    "hidden_layer_sizes": (256, 128),
    "n_iter": 100,
    "batch_size": 100,
    "whitening_params": {"epsilon": 0.01, "unit_variance": False},
    "dbn_params": {"layer_params": [{"learning_rate": 0.002, "weight_decay": 0.0002},
                                    {"learning_rate": 0.002, "weight_decay": 0.0002}]},
    "augment": "none",
    "fine_tune": False,
}


# Inverse L2 penalty of each head on standardised features. The two losses differ in
# scale (the squared hinge is several times the log-loss near the margin), so the same C
# is not the same regularisation: on a development world (the simulated world of seed 1,
# not the default world of seed 0 that the report shows) the single-frame accuracy across
# illuminations peaked at C = 0.003-0.01 for softmax and 0.0003-0.001 for the SVM.
DEFAULT_C = {"softmax": 0.01, "svm": 0.001}

# liblinear treats the intercept as one more feature of value ``intercept_scaling`` and
# penalises its weight like the others; with the strong penalty above and unbalanced rooms
# (half the frames are corridor) an intercept penalised at scale 1 is shrunk far from the
# class frequencies and the SVM lost 15-18 points against softmax. At scale 100 its
# penalty is 1e-4 of a weight's, i.e. practically unpenalised, as in the textbook SVM
# (and as scikit-learn's LogisticRegression leaves its intercept).
_SVM_INTERCEPT_SCALING = 100.0

# The share of the frames held out of the features to fit the novelty model on, and the
# fewest frames for which it is done (see PlaceRecognizer.fit_features).
_NOVELTY_HELD_OUT = 0.1
_NOVELTY_MIN_FRAMES = 1000
# The fewest frames from which fine_tune="auto" fine-tunes (the same rule: 20 % held out
# of 1,000 frames is 200 to stop on), and the fewest held-out frames it stops on (as
# many as the novelty cut's hold-out of 1,000 frames; short runs hold out fewer).
_FINE_TUNE_MIN_FRAMES = 1000
_FINE_TUNE_MIN_HELD = 100
# Below it, the number of cross-fitting folds of the novelty model.
_NOVELTY_FOLDS = 5


def default_dbn_params(n_layers):
    """``dbn_params=None`` for a DBN of ``n_layers`` layers: the recommended first layer
    (``DEFAULT_DBN``'s), the DBN's defaults for the layers above, every layer's codes as
    the features (``DEFAULT_DBN``'s ``output``)."""
    return {"layer_params": [dict(_RECOMMENDED_FIRST_LAYER)] + [{}] * (n_layers - 1),
            "output": DEFAULT_DBN["output"]}


def make_head(head="softmax", *, C=None, max_iter=1000, random_state=None):
    """The classifier on top of the features: softmax regression or a linear SVM.

    ``"softmax"`` is scikit-learn's multinomial :class:`~sklearn.linear_model.
    LogisticRegression` (lbfgs, L2 penalty ``1 / C``, intercept not penalised); ``"svm"``
    a one-vs-rest :class:`~sklearn.svm.LinearSVC` (squared hinge, L2 penalty ``1 / C``,
    ``intercept_scaling=100`` so that the intercept is practically not penalised either).
    ``C=None`` takes the head's default, ``DEFAULT_C[head]`` (0.01 softmax, 0.001 SVM).
    """
    if head not in DEFAULT_C:
        raise InputError(f"head must be 'softmax' or 'svm'; got {head!r}.")
    C = DEFAULT_C[head] if C is None else C
    if head == "softmax":
        from sklearn.linear_model import LogisticRegression

        return LogisticRegression(C=C, max_iter=max_iter, random_state=random_state)
    from sklearn.svm import LinearSVC

    return LinearSVC(C=C, intercept_scaling=_SVM_INTERCEPT_SCALING, max_iter=max_iter,
                     random_state=random_state)


def _n_images(X):
    """How many images ``X`` holds, before decoding: its rows (an array, sparse too), its
    length (paths, a FrameIndex, a store), or None where it has neither."""
    shape = getattr(X, "shape", None)
    if shape is not None and len(shape) >= 1:
        return int(shape[0])
    try:
        return len(X)
    except TypeError:
        return None


def _one_label_per_image(y, n):
    if y.shape != (n,):
        raise InputError(f"y must hold one label per image: got {y.size} labels for {n} "
                         "images.")


def _lengths_of(X, lengths):
    """``lengths`` as given, else a FrameIndex's runs of ``sequence_id`` (so that no
    transition is counted, and the filter never runs, across two runs), else None."""
    if lengths is None:
        index = getattr(X, "index", X)  # a TinyStore carries its FrameIndex
        if hasattr(index, "lengths") and hasattr(index, "sequence_ids"):
            return index.lengths()
    return lengths


class PlaceRecognizer(ClassifierMixin, TransformerMixin, BaseEstimator):
    """Semantic place recognizer of Hasasneh, Frenoux & Tarroux (ICINCO 2012).

    Parameters
    ----------
    head : {"softmax", "svm"}, default="softmax"
        The classifier on the features. Only ``"softmax"`` gives probabilities: a linear
        SVM gives margins, so with ``head="svm"`` :meth:`predict_proba` is not available,
        the confidence threshold does not apply and :meth:`predict` answers the class of
        largest margin.
    features : {"dbn", "pixels", "cnn"}, default="dbn"
        ``"dbn"``: the classifier sees the DBN's activations (with ``dbn_params=None``
        both layers' side by side, 512 + 128 = 640; the paper's, the top layer's 128);
        ``"pixels"``: it sees the 768 whitened pixels (the baseline without DBN);
        ``"cnn"``: a small convolutional network learns features and classifier together
        from the tiny images (needs PyTorch, the ``torch`` extra; ``head`` must be
        ``"softmax"``; the DBN, whitening and ``C`` settings do not apply).
    hidden_layer_sizes : tuple of int, default=(512, 128)
        DBN layer sizes (Gaussian-Bernoulli RBM 768->512, then Bernoulli RBM 512->128;
        the paper's are (256, 128), see ``PAPER``).
    n_iter : int, default=100
        DBN epochs per layer (the paper: 100).
    batch_size : int, default=100
        DBN mini-batch size.
    dbn_params : dict or None, default=None
        Any further keyword arguments of :class:`tinyplaces.DBN`, e.g.
        ``{"layer_params": [{"learning_rate": 0.002}, {"learning_rate": 0.02}]}``. None
        means the recommended first layer (learning rate 0.01, sparsity target 0.05 at
        cost 0.5, L1 weight decay 0.005; see ``RECOMMENDED``) under the DBN's defaults
        for the layers above, and every layer's codes as the features (``output="all"``;
        :func:`default_dbn_params`); ``{}`` the DBN's own defaults, which are the
        paper's (learning rate 0.002, weight decay 0.0002, momentum, the top layer's
        codes alone: ``output="top"``).
    cnn_params : dict or None, default=None
        Keyword arguments of :class:`tinyplaces.recognition.cnn.TinyCNN` with
        ``features="cnn"`` (its defaults otherwise), e.g. ``{"n_epochs": 60}``;
        ``random_state`` and ``verbose`` come from this recognizer.
    backend : {"numpy", "torch"}, default="numpy"
        DBN backend.
    tiny_params : dict or None, default=None
        Keyword arguments of :class:`tinyplaces.TinyImages`; None means
        ``{"n_jobs": -1}`` (batches decoded on every core; one frame is decoded inline).
    whitening_params : dict or None, default=None
        Keyword arguments of :class:`tinyplaces.ZCAWhitening`; None means
        ``DEFAULT_WHITENING``, ``{"epsilon": 0.001, "unit_variance": True}``: whitened
        data rescaled to the unit variance the Gaussian RBM (sigma = 1) assumes, with
        the small epsilon the recommended DBN needs (see ``RECOMMENDED``). The paper's
        settings (``PAPER``) use ``{"epsilon": 0.01}``, a stronger regularisation that
        leaves the data at about 0.35 standard deviation on the simulated world.
    augment : {"flip", "none"}, default="flip"
        ``"flip"``: the whitening, the DBN and the classifier learn from every training
        frame and its mirror image (left to right; :func:`tinyplaces.preprocessing.mirror_images`),
        the temporal filter, the novelty model's cut and the held-out blocks of the
        temperature and of fine-tuning from the frames as they are. Prediction is
        unchanged (one pass per frame). ``"none"``: the frames as they are (the paper's,
        ``PAPER``). With ``features="cnn"`` the network augments its own way
        (``cnn_params``: flips and shifts) and this does not apply.
    C : float or None, default=None
        Inverse L2 penalty of the classifier (on standardised features); None takes the
        head's default, 0.01 for softmax and 0.001 for the SVM (``DEFAULT_C``; the two
        losses differ in scale). Strong, because a robot's frames are highly correlated: a
        1,000-frame sequence holds far fewer independent views, and a weak penalty makes
        the softmax over-confident under a new illumination, which defeats the confidence
        threshold.
    max_iter : int, default=1000
        Iterations of the classifier's solver.
    fine_tune : bool or "auto", default="auto"
        After the head, fine-tune DBN and softmax together by back-propagation
        (:mod:`tinyplaces.recognition.finetune`; the paper's future work), on the
        training frames only, stopping early on time-contiguous blocks of them held out
        of training (:func:`~tinyplaces.recognition.calibration.held_out_blocks`: 20 %
        of each run in 20 blocks, every 5th photograph). The novelty model keeps the
        generative DBN (``novelty_dbn_``). True needs ``features="dbn"``,
        ``head="softmax"``. ``"auto"`` (the recommended settings): fine-tune where it
        applies (``features="dbn"``, ``head="softmax"``), the head learns from at least
        1,000 frames and the held-out blocks hold at least 100 of them out (runs of 40
        frames or fewer hold none out), as scikit-learn's ``early_stopping="auto"`` holds
        frames out only where there are enough; otherwise the softmax alone (a few dozen
        near-duplicate frames are too few to stop on). Chosen on the
        development data (``RECOMMENDED``): on the photographs' development split
        +6.4 to +7.7 points over the softmax alone (three DBN seeds), on the
        development world level with it. ``fine_tuned_`` says which was done.
    fine_tune_params : dict or None, default=None
        Any of ``learning_rate``, ``batch_size``, ``max_epochs``, ``patience`` and
        ``max_shift`` (the training frames shifted by random whole pixels, up to this
        many each way, drawn anew each epoch; 0: as they are) of
        :func:`~tinyplaces.recognition.finetune.fine_tune`; the others from
        ``DEFAULT_FINE_TUNE`` (max_shift 2).
    threshold : float in [0, 1] or None, default=0.55
        Default confidence threshold of :meth:`predict` (softmax head only).
    unknown_label : str, default="unknown"
        The answer for frames below the threshold.
    temporal_smoothing : float, default=1.0
        Additive smoothing of the temporal filter's transition counts.
    calibration : {"none", "temperature"}, default="none"
        ``"temperature"``: the softmax's logits are divided by one temperature fitted on
        time-contiguous blocks of the training runs held out from the classifier's
        training (:func:`~tinyplaces.recognition.calibration.held_out_blocks`: 20 % of
        each run in 20 blocks), by minimising their log-loss; the classifier is trained on
        the rest. Never fitted on test frames. ``"none"``: the raw softmax. Not with
        ``features="cnn"`` (the network is trained as it is; ``temperature_`` is 1).
    novelty_quantile : float in (0, 1), default=0.99
        ``novelty_threshold_`` is this quantile of the training frames' most unusual
        statistic (the novelty model's decision, see
        :class:`~tinyplaces.recognition.novelty.NoveltyDetector`): about ``1 -
        novelty_quantile`` of frames like them are called novel.
    novelty_ranking : {"models", "all", "max"}, default="models"
        How :meth:`novelty_score` ranks the frames under the cut (``NoveltyDetector``'s
        ``below_cut``; the decisions are the same whichever): by the sum of the four
        statistics of models learned from the training frames, of all of them, or by the
        most unusual one (the score before 2026-12-15's fourth session).
    novelty_label : str, default="novel"
        The answer of :meth:`predict` with ``novelty=True`` for novel frames (distinct
        from ``unknown_label``, the answer for uncertain ones).
    random_state : int, RandomState instance or None, default=None
        Seeds the DBN (and the SVM's coordinate descent), or the CNN.
    verbose : int, default=0

    Attributes
    ----------
    pipeline_ : sklearn.pipeline.Pipeline
        The fitted steps ``tiny``, ``whiten``, (``dbn``,) ``scale``, ``head``; with
        ``features="cnn"``, ``tiny`` and ``head`` (the TinyCNN).
    classes_ : ndarray of shape (n_classes,)
        Room labels, the column order of :meth:`predict_proba`.
    hmm_ : HMMFilter
        Temporal filter fitted on the training label sequences (softmax head only).
    temperature_ : float
        The softmax temperature (1.0 with ``calibration="none"``).
    novelty_ : NoveltyDetector
        The novelty model of the training frames (fitted with the features, no labels):
        the DBN's free energies of the whitened frame and what whitening discards.
    novelty_threshold_ : float
        Frames whose :meth:`novelty_score` exceeds it are novel (``novelty_``'s cut; may
        be set).
    novelty_dbn_ : DBN
        With ``features="pixels"`` or ``"cnn"``: a DBN fitted on the whitened frames
        for the novelty model alone (the classifier does not see it); where fine-tuned
        (``fine_tuned_``): the generative DBN, before fine-tuning.
    fine_tuned_ : bool
        Whether :meth:`fit_head` fine-tuned the DBN and the softmax (``fine_tune``;
        ``"auto"`` decides by the frames). A model saved before ``"auto"`` has none.
    fine_tune_history_ : dict
        Where fine-tuned: ``held_out_log_loss`` and ``train_loss`` per epoch
        (epoch 0: before fine-tuning) and ``best_epoch``, the epoch kept.
    novelty_whitening_ : ZCAWhitening
        With ``features="cnn"`` only: the novelty model's own whitening.
    novelty_orientation_ : OrientationMLP
        The novelty model's upside-down network
        (:class:`~tinyplaces.recognition.novelty.OrientationMLP`, on the frames the
        novelty model's DBN learned). A model saved with the linear read-out before it
        holds that read-out's weights, ndarray of shape (n_hidden_1,), and scores with
        them; a model saved before either has none (its detector reads 7 statistics).
    novelty_neighbours_ : CodeNeighbours
        The novelty model's bank of DBN codes of the frames its DBN learned
        (:class:`~tinyplaces.recognition.novelty.CodeNeighbours`, the ``neighbour``
        statistic); a model saved before it has none (its detector reads 8 statistics;
        one saved before the ``clipped`` statistic reads 9, before ``darkest`` 10).
    n_iter_ : int or ndarray of shape (1,)
        Iterations the classifier's solver ran (its ``n_iter_``; bounded by
        ``max_iter``). The DBN's epochs are ``n_iter``.

    Notes
    -----
    Not deterministic across backends or BLAS builds in the last digits; with a fixed
    ``random_state`` and the NumPy backend a refit on one machine gives the same model.
    Saved and loaded whole with :func:`tinyplaces.save` / :func:`tinyplaces.load`.

    References
    ----------
    Hasasneh, Frenoux & Tarroux, ICINCO 2012. Hinton & Salakhutdinov, Science 2006.
    Hinton, "A practical guide to training restricted Boltzmann machines", 2010.

    Examples
    --------
    >>> import numpy as np
    >>> from tinyplaces import PlaceRecognizer
    >>> rng = np.random.default_rng(0)
    >>> X = rng.random((60, 24, 32), dtype=np.float32)     # tiny images
    >>> y = np.repeat(["CR", "KT", "PA"], 20)
    >>> X[y == "KT", :12] += 0.5; X = np.clip(X, 0, 1)
    >>> rec = PlaceRecognizer(hidden_layer_sizes=(32, 16), n_iter=2, random_state=0)
    >>> rec = rec.fit(X, y)
    >>> rec.predict_proba(X[:2]).shape
    (2, 3)
    """

    _parameter_constraints = {
        "head": [StrOptions({"softmax", "svm"})],
        "features": [StrOptions({"dbn", "pixels", "cnn"})],
        "hidden_layer_sizes": ["array-like"],
        "n_iter": [Interval(Integral, 1, None, closed="left")],
        "batch_size": [Interval(Integral, 1, None, closed="left")],
        "dbn_params": [dict, None],
        "cnn_params": [dict, None],
        "backend": [StrOptions({"numpy", "torch"})],
        "tiny_params": [dict, None],
        "whitening_params": [dict, None],
        "augment": [StrOptions({"flip", "none"})],
        "C": [Interval(Real, 0, None, closed="neither"), None],
        "max_iter": [Interval(Integral, 1, None, closed="left")],
        "fine_tune": ["boolean", StrOptions({"auto"})],
        "fine_tune_params": [dict, None],
        "threshold": [Interval(Real, 0, 1, closed="both"), None],
        "unknown_label": [str],
        "temporal_smoothing": [Interval(Real, 0, None, closed="neither")],
        "calibration": [StrOptions({"none", "temperature"})],
        "novelty_quantile": [Interval(Real, 0, 1, closed="neither")],
        "novelty_ranking": [StrOptions({"models", "all", "max"})],
        "novelty_label": [str],
        "random_state": ["random_state"],
        "verbose": ["verbose"],
    }

    def __init__(self, head="softmax", features="dbn", hidden_layer_sizes=(512, 128),
                 n_iter=100, batch_size=100, dbn_params=None, cnn_params=None,
                 backend="numpy", tiny_params=None, whitening_params=None, augment="flip",
                 C=None, max_iter=1000, fine_tune="auto", fine_tune_params=None,
                 threshold=DEFAULT_THRESHOLD, unknown_label="unknown",
                 temporal_smoothing=1.0, calibration="none",
                 novelty_quantile=DEFAULT_QUANTILE, novelty_ranking="models",
                 novelty_label="novel", random_state=None, verbose=0):
        self.head = head
        self.features = features
        self.hidden_layer_sizes = hidden_layer_sizes
        self.n_iter = n_iter
        self.batch_size = batch_size
        self.dbn_params = dbn_params
        self.cnn_params = cnn_params
        self.backend = backend
        self.tiny_params = tiny_params
        self.whitening_params = whitening_params
        self.augment = augment
        self.C = C
        self.max_iter = max_iter
        self.fine_tune = fine_tune
        self.fine_tune_params = fine_tune_params
        self.threshold = threshold
        self.unknown_label = unknown_label
        self.temporal_smoothing = temporal_smoothing
        self.calibration = calibration
        self.novelty_quantile = novelty_quantile
        self.novelty_ranking = novelty_ranking
        self.novelty_label = novelty_label
        self.random_state = random_state
        self.verbose = verbose

    # -- construction -------------------------------------------------------------------

    def _validate(self):
        validate_parameter_constraints(self._parameter_constraints, self.get_params(),
                                       caller_name=type(self).__name__)
        if self.features == "cnn" and self.head != "softmax":
            raise InputError(f"features='cnn' needs head='softmax' (the network ends in its "
                             f"own softmax); got head={self.head!r}.")
        if self.calibration == "temperature" and self.head != "softmax":
            raise InputError("calibration='temperature' scales the softmax's probabilities; "
                             "head='svm' gives margins, not probabilities: use "
                             "calibration='none' or head='softmax'.")
        # before the frames are decoded and the novelty model's DBNs learned
        if self.features == "cnn":
            from tinyplaces.recognition.cnn import import_torch

            import_torch()
        if self.backend == "torch":   # every recognizer learns a DBN (the novelty model's)
            from tinyplaces.rbm._backend import require_torch

            require_torch()
        if (not isinstance(self.fine_tune, str) and self.fine_tune
                and (self.features != "dbn" or self.head != "softmax")):
            raise InputError(f"fine_tune=True back-propagates through the DBN into the "
                             f"softmax: it needs features='dbn' and head='softmax'; got "
                             f"features={self.features!r}, head={self.head!r}.")
        unknown = set(self.fine_tune_params or {}) - set(DEFAULT_FINE_TUNE)
        if unknown:
            raise InputError(f"fine_tune_params: unknown keys {sorted(unknown)}; expected "
                             f"some of {sorted(DEFAULT_FINE_TUNE)}.")
        # the nested settings (tiny_params, whitening_params, hidden_layer_sizes,
        # dbn_params, cnn_params, C), before any frame is decoded
        for name, step in self._make_feature_steps():
            if name != "dbn" and hasattr(step, "_parameter_constraints"):
                step._validate_params()
        self._make_dbn()._check_settings()   # the classifier's, or the novelty model's
        head = self._make_head()
        head._validate() if self.features == "cnn" else head._validate_params()

    def _make_feature_steps(self):
        from tinyplaces.preprocessing import TinyImages, ZCAWhitening

        steps = [("tiny", TinyImages(**(DEFAULT_TINY if self.tiny_params is None
                                        else self.tiny_params)))]
        if self.features == "cnn":   # the network normalises its input itself
            return steps
        steps += [("whiten", ZCAWhitening(**(DEFAULT_WHITENING if self.whitening_params is None
                                            else self.whitening_params)))]
        if self.features == "dbn":
            steps.append(("dbn", self._make_dbn()))
        # Standardise the features so that the classifier's L2 penalty means the same
        # whatever their scale: DBN activations trained for few epochs vary by ~1e-3.
        steps.append(("scale", StandardScaler()))
        return steps

    def _make_dbn(self):
        from tinyplaces.rbm import DBN

        sizes = tuple(int(h) for h in self.hidden_layer_sizes)
        kw = copy.deepcopy(default_dbn_params(len(sizes)) if self.dbn_params is None
                           else self.dbn_params)
        own = dict(hidden_layer_sizes=sizes, n_iter=self.n_iter, batch_size=self.batch_size,
                   backend=self.backend, random_state=self.random_state,
                   verbose=self.verbose)
        # the recognizer sets these itself: one given in dbn_params too would be
        # overridden without a word (a backend there then failed as "got 'numpy'")
        clash = sorted(k for k in own if k in kw)
        if clash:
            raise InputError(f"dbn_params sets {', '.join(map(repr, clash))}, which "
                             "PlaceRecognizer sets itself: give "
                             f"{', '.join(f'PlaceRecognizer({k}=...)' for k in clash)} "
                             "instead.")
        kw.update(own)
        return DBN(**kw)

    def _make_head(self):
        if self.features == "cnn":
            from tinyplaces.recognition.cnn import TinyCNN

            kw = dict(self.cnn_params or {})
            kw.update(random_state=self.random_state, verbose=self.verbose)
            return TinyCNN(**kw)
        return make_head(self.head, C=self.C, max_iter=self.max_iter,
                         random_state=self.random_state)

    # -- fitting ------------------------------------------------------------------------

    def fit(self, X, y, lengths=None):
        """Learn the features without labels on ``X``, then the classifier on ``(X, y)``.

        Parameters
        ----------
        X : list of image paths, a FrameIndex, or tiny images (n, 24, 32) / (n, 768)
            Anything :class:`tinyplaces.TinyImages` accepts.
        y : array-like of shape (n,)
            Room labels.
        lengths : array-like of int, default=None
            Lengths of the consecutive sequences of ``X`` (time order) for the transition
            counts of the temporal filter ``hmm_``; None: the runs of ``sequence_id`` when
            ``X`` is a FrameIndex, else one sequence.

        Returns
        -------
        self : PlaceRecognizer
        """
        # before the frames are decoded and the features learned: fail early
        y = self._check_labels(y)
        n = _n_images(X)
        if n is not None:   # else fit_head checks it once the frames are decoded
            _one_label_per_image(y, n)
            check_lengths(_lengths_of(X, lengths), n)
        return self.fit_features(X).fit_head(X, y, lengths)

    def fit_features(self, X, y=None):
        """Stage 1 (unsupervised): fit tiny images -> whitening (-> DBN) on ``X``, and the
        novelty model ``novelty_`` of these frames.

        The novelty model is fitted on 10 % of the frames held out of the whitening and
        the DBN (:func:`~tinyplaces.recognition.calibration.held_out_blocks`: 20
        time-contiguous blocks a run; every 10th photograph), so that its cut is the
        quantile of frames the DBN has not learned (on photographs the DBN's free energy
        of its own training frames is lower than of new ones, and the cut fitted on them
        called 4.5 % of new photographs novel at the 0.99 quantile). With fewer than
        1,000 frames the features are learned on all of them and the novelty model is
        cross-fitted: 5 more whitenings and DBNs, each learned without one fold of
        :func:`~tinyplaces.recognition.calibration.block_folds`, give the statistics of
        that fold (10 % of 1,000 frames is the fewest held out; fewer would make the
        0.99 quantile that of a handful of frames).

        Any previously fitted classifier is dropped: call :meth:`fit_head` next.
        """
        self._validate()
        pipe = Pipeline(self._make_feature_steps() + [("head", self._make_head())])
        tiny = pipe[0].fit_transform(X)          # (n, 768), decoded once for both
        held = self._novelty_held_out(X, tiny)   # (n,) bool
        for name in ("novelty_", "novelty_dbn_", "novelty_whitening_",
                     "novelty_orientation_", "novelty_neighbours_", "classes_",
                     "n_iter_"):
            if hasattr(self, name):   # a classifier of earlier features no longer applies
                delattr(self, name)
        self._fit_alphabet(pipe, tiny[~held])
        if tiny.shape[1] == 768:   # tiny images (a contract test's stand-in gives others)
            S = (self._novelty_statistics(tiny[held]) if held.any()
                 else self._cross_fitted_statistics(X, tiny))
            self.novelty_ = NoveltyDetector(quantile=self.novelty_quantile,
                                            below_cut=self.novelty_ranking).fit(S)
        return self

    def _fit_alphabet(self, pipe, T):
        """Fit the feature steps of ``pipe`` (after its tiny-image step) and the novelty
        model's density on tiny images ``T``; ``pipe`` becomes ``pipeline_``."""
        if len(pipe) > 2:                        # whitening (, DBN), scaling; not the CNN
            pipe[1:-1].fit(self._with_mirrors(T))
        self.pipeline_ = pipe
        if self.features != "cnn":
            self._whitening32()   # computed once here, so that predicting changes nothing
        if T.shape[1] == 768:
            self._fit_density(T)

    def _augments(self, T):
        """Whether the feature steps and the classifier learn from mirror images too."""
        return self.augment == "flip" and self.features != "cnn" and T.shape[1] == 768

    def _with_mirrors(self, T):
        """Tiny images ``T`` (n, 768) followed by their mirror images (2n, 768) when
        :meth:`_augments`, else ``T``."""
        from tinyplaces.preprocessing import mirror_images

        return np.concatenate([T, mirror_images(T)]) if self._augments(T) else T

    def _mirror_features(self, tiny):
        """Features of the mirror images of ``tiny`` (n, d) when :meth:`_augments`,
        else None."""
        from tinyplaces.preprocessing import mirror_images

        return self._features(mirror_images(tiny)) if self._augments(tiny) else None

    def _cross_fitted_statistics(self, X, tiny):
        """Novelty statistics of every frame under an alphabet learned without its fold
        (:func:`~tinyplaces.recognition.calibration.block_folds`), (n, n_statistics);
        with fewer than two frames a fold, those of the fitted alphabet."""
        n = len(tiny)
        if n < 2 * _NOVELTY_FOLDS:
            return self._novelty_statistics(tiny)
        fold = block_folds(check_lengths(_lengths_of(X, None), n), n_folds=_NOVELTY_FOLDS)
        S = np.empty((n, len(STATISTICS)))
        for k in np.unique(fold):
            part = clone(self)
            part._fit_alphabet(Pipeline(part._make_feature_steps()
                                        + [("head", part._make_head())]), tiny[fold != k])
            S[fold == k] = part._novelty_statistics(tiny[fold == k])
        return S

    @staticmethod
    def _novelty_held_out(X, tiny):
        """The frames held out of the features to fit the novelty model on (none for
        fewer than 1,000 frames, or for inputs that are not tiny images)."""
        n = len(tiny)
        if tiny.shape[1] != 768 or n < _NOVELTY_MIN_FRAMES:
            return np.zeros(n, dtype=bool)
        held, _ = held_out_blocks(check_lengths(_lengths_of(X, None), n),
                                  fraction=_NOVELTY_HELD_OUT)
        return held

    def fit_head(self, X, y, lengths=None):
        """Stage 2 (supervised): fit the classifier on the fitted features of ``X``.

        With the softmax head, the temporal filter ``hmm_`` is fitted too, on the label
        sequences ``y`` cut by ``lengths``.

        Parameters
        ----------
        X : images, as for :meth:`fit`.
        y : array-like of shape (n,)
        lengths : array-like of int, default=None
            Sequence lengths for the filter's transition counts; None: the runs of
            ``sequence_id`` when ``X`` is a FrameIndex, else one sequence.

        Returns
        -------
        self : PlaceRecognizer
        """
        check_fitted(self, "pipeline_")
        self._validate()
        y = self._check_labels(y)
        if self.features == "dbn" and hasattr(self, "novelty_dbn_"):
            # an earlier fine-tuning kept the generative DBN there: start from it again
            self.pipeline_.steps[2] = ("dbn", self.novelty_dbn_)
            del self.novelty_dbn_
        for name in ("fine_tune_history_",):
            if hasattr(self, name):
                delattr(self, name)
        tiny = self._tiny(X)                                       # (n, 768)
        F = self._features(tiny)
        _one_label_per_image(y, F.shape[0])
        Fm = self._mirror_features(tiny)       # (n, d) with augment="flip", else None
        held = self._fine_tune_held_out(y, _lengths_of(X, lengths))
        self.fine_tuned_ = held is not None
        if self.fine_tuned_:
            head, self.temperature_ = self._fit_fine_tuned(tiny, F, y, held, Fm)
        elif self.features == "cnn":  # held-out tails for early stopping need the runs
            head, self.temperature_ = self._make_head().fit(
                F, y, lengths=_lengths_of(X, lengths)), 1.0
        elif self.calibration == "temperature" and self.head == "softmax":
            head, self.temperature_ = fit_with_temperature(
                self._make_head(), F, y, check_lengths(_lengths_of(X, lengths), len(y)), Fm)
        elif Fm is not None:
            head, self.temperature_ = self._make_head().fit(np.concatenate([F, Fm]),
                                                            np.tile(y, 2)), 1.0
        else:
            head, self.temperature_ = self._make_head().fit(F, y), 1.0
        self.pipeline_.steps[-1] = ("head", head)
        self.classes_ = head.classes_
        self.n_iter_ = head.n_iter_
        if self.head == "softmax" and self.features != "cnn":
            self._scaled_head(head)   # computed once here, so that predicting changes nothing
        if self.head == "softmax":
            self.hmm_ = HMMFilter(smoothing=self.temporal_smoothing,
                                  classes=self.classes_).fit(y, _lengths_of(X, lengths))
        elif hasattr(self, "hmm_"):
            del self.hmm_
        return self

    def _fine_tune_held_out(self, y, lengths):
        """The frames fine-tuning stops on (boolean (n,); it trains on the others), where
        :meth:`fit_head` on the labels ``y`` of runs of ``lengths`` fine-tunes, else
        None: ``fine_tune`` True (an error where none can be held out), or ``"auto"``
        where it applies, with at least 1,000 frames of which the held-out blocks hold at
        least 100 out (runs of 40 frames or fewer hold none out: 20 % of a block of 2).
        Rooms only in held-out blocks stay in training."""
        if isinstance(self.fine_tune, str):
            if not (self.features == "dbn" and self.head == "softmax"
                    and len(y) >= _FINE_TUNE_MIN_FRAMES):
                return None
        elif not self.fine_tune:
            return None
        held, kept = held_out_blocks(check_lengths(lengths, len(y)))
        held &= np.isin(y, y[kept])
        if isinstance(self.fine_tune, str):
            return held if held.sum() >= _FINE_TUNE_MIN_HELD else None
        if not held.any():
            raise InputError(f"fine_tune=True needs frames held out of training to stop "
                             f"on; none could be held out of {len(y)} frames.")
        return held

    def _fit_fine_tuned(self, tiny, F, y, held, Fm=None):
        """The head fitted on the frames not ``held`` out (:meth:`_fine_tune_held_out`),
        then DBN and head
        fine-tuned together on them (:func:`~tinyplaces.recognition.finetune.fine_tune`),
        stopping on the held-out blocks; the generative DBN becomes ``novelty_dbn_``.
        With ``calibration="temperature"`` the temperature is fitted on the same held-out
        blocks. With the mirror images' features ``Fm`` (``augment="flip"``) each frame's
        mirror image joins it: in training for the kept frames, in the stopping criterion
        for the held-out ones. Returns the tuned head and the temperature."""
        from tinyplaces.recognition.calibration import TemperatureScaling, head_logits
        from tinyplaces.recognition.finetune import fine_tune

        T, V, Fa, ya, helda = tiny, self._whiten(tiny), F, y, held   # T, V: (n, 768)
        if Fm is not None:
            from tinyplaces.preprocessing import mirror_images

            T = np.concatenate([tiny, mirror_images(tiny)])
            V = np.concatenate([V, self._whiten(T[len(tiny):])])
            Fa, ya, helda = np.concatenate([F, Fm]), np.tile(y, 2), np.tile(held, 2)
        head = self._make_head().fit(Fa[~helda], ya[~helda])
        steps = self.pipeline_.named_steps
        params = {**DEFAULT_FINE_TUNE, **(self.fine_tune_params or {})}
        frames = {"frames": T, "whiten": self._whiten} if params.get("max_shift") else {}
        dbn, head, self.fine_tune_history_ = fine_tune(
            steps["dbn"], steps["scale"], head, V, ya, helda, C=head.C,
            random_state=self.random_state, **params, **frames)
        self.novelty_dbn_ = steps["dbn"]   # the novelty model's density stays generative
        self.pipeline_.steps[2] = ("dbn", dbn)
        if self.calibration != "temperature":
            return head, 1.0
        ts = TemperatureScaling().fit(head_logits(head, self._features(tiny[held])),
                                      np.searchsorted(head.classes_, y[held]))
        return head, ts.temperature_

    def _check_labels(self, y):
        """``y`` as a 1-D array of at least two rooms (a column vector is raveled, with
        scikit-learn's DataConversionWarning), none of them a name the answers use for
        something else (``unknown_label``, ``novelty_label``), empty, or padded with
        spaces."""
        if y is None:
            raise InputError("PlaceRecognizer requires y to be passed, but the target y is "
                             "None: give one room label per image.")
        y = column_or_1d(y, warn=True)
        if len(y) == 0:
            raise InputError("PlaceRecognizer needs frames to learn from: y holds no label "
                             "(no frame was given, or every frame was skipped).")
        try:
            rooms = np.unique(y)
        except TypeError:   # None beside strings, numbers beside strings: no order
            kinds = sorted({type(v).__name__ for v in y})
            raise InputError(f"y mixes labels of the types {', '.join(kinds)}; give one room "
                             "label per image, all strings (or all numbers).") from None
        if len(rooms) < 2:
            raise InputError(f"PlaceRecognizer needs at least 2 classes (rooms) to learn; y "
                             f"holds only one class: {rooms.tolist()}.")
        texts = [v.decode("utf-8", "replace") if isinstance(v, bytes) else v
                 for v in rooms.tolist() if isinstance(v, (str, bytes))]
        reserved = [v for v in texts if v in (self.unknown_label, self.novelty_label)]
        if reserved:
            raise InputError(f"y names a room {reserved[0]!r}, which is what the recognizer "
                             "answers for a frame it rejects (unknown_label="
                             f"{self.unknown_label!r}, novelty_label={self.novelty_label!r})"
                             ": rename that room, or set those labels to other names.")
        bad = [v for v in texts if v != v.strip() or not v or control_characters(v)]
        if bad:
            raise InputError(f"y holds the label {bad[0]!r}: a room label must not be empty, "
                             "padded with spaces or hold control characters (tabs, line "
                             "breaks); strip the labels.")
        return y

    # -- inference ----------------------------------------------------------------------

    def transform(self, X):
        """Features the classifier sees: DBN activations (n, 128; (n, 640) with the
        recommended settings: both layers) or whitened pixels (n, 768),
        standardised; with ``features="cnn"`` the tiny images themselves (n, 768)."""
        check_fitted(self, "pipeline_")
        T = self._tiny(X)
        if not len(T):   # no frames: no features (the DBN's check_array refuses 0 rows)
            n = T.shape[1] if self.features == "cnn" else \
                self._features(np.zeros((1, T.shape[1]), T.dtype)).shape[1]
            return np.zeros((0, n), np.float32)
        with few_frames(len(T)):
            return self._features(T)

    def _features(self, tiny):
        """:meth:`transform` of tiny images (n, 768)."""
        if self.features == "cnn":
            return tiny
        H = self._whiten(tiny)                                     # (n, 768) float32
        for _, step in self.pipeline_.steps[2:-1]:
            H = step.transform(H)
        return H

    def _step(self, name):
        """The fitted pipeline's step ``name``, or None (``named_steps`` builds a new Bunch
        on every call, which the one-frame path makes many of)."""
        for step_name, step in self.pipeline_.steps:
            if step_name == name:
                return step
        return None

    def _whiten(self, T):
        """``(T - mean_) @ components_.T`` of the fitted ZCAWhitening, with its matrices
        converted to float32 once instead of on every call (that conversion costs more
        than the product for one frame)."""
        mean, components_t = self._whitening32()
        return (T - mean) @ components_t

    def _whitening32(self):
        """``mean_`` and ``components_.T`` of the fitted ZCAWhitening in float32, made by
        ``fit`` (and by the first call after :func:`tinyplaces.load`, which does not save
        them)."""
        zca = self._step("whiten")
        cache = getattr(self, "_zca32", None)
        if cache is None or cache[0] is not zca:
            cache = (zca, zca.mean_.astype(np.float32),
                     np.ascontiguousarray(zca.components_.T, dtype=np.float32))
            self._zca32 = cache
        return cache[1], cache[2]

    def _head(self):
        check_fitted(self, "classes_")
        return self.pipeline_[-1]

    def predict_proba(self, X):
        """Room probabilities, columns in the order of ``classes_`` (softmax head only).

        Returns
        -------
        ndarray of shape (n, n_classes)
        """
        self._head()   # fitted?
        if self.head != "softmax":
            raise AttributeError("PlaceRecognizer with head='svm' has no predict_proba: a "
                                 "linear SVM gives margins, not probabilities (use "
                                 "head='softmax' for thresholds and the temporal filter).")
        T = self._tiny(X)
        with few_frames(len(T)):
            return self._probabilities(T)

    def tiny_images(self, X):
        """The tiny images of ``X`` (n, 768) float32, as the recognizer makes them: decode
        frames once and pass the result to :meth:`predict_proba` and :meth:`is_novel`."""
        return self._tiny(X)

    def _tiny(self, X):
        check_fitted(self, "pipeline_")
        return self._step("tiny").transform(X)   # (n, 768) float32

    def _probabilities(self, T):
        """:meth:`_proba`'s probabilities of tiny images ``T``, one frame through its
        kept plan (``recognition._frame``)."""
        plan = frame_plan(self) if len(T) == 1 else None
        return plan(self, T, False)[0] if plan is not None else self._proba(T)[0]

    def _proba(self, T, W=None, codes=None):
        """Probabilities of tiny images ``T`` (n, 768), and their whitened frames ``W``
        (computed unless given); ``codes``: the DBN's layer codes of ``T`` when the
        caller has them (:meth:`_proba_and_novelty`)."""
        if self.features == "cnn":
            return self._head().predict_proba(T), None            # (n, n_classes)
        W = self._whiten(T) if W is None else W                   # (n, 768)
        if codes is not None:
            H = self._step("dbn")._joined(codes)
        else:
            H = W
            for _, step in self.pipeline_.steps[2:-2]:            # the DBN, if any
                H = step._codes(H)   # (n, d); W is ours, float32, so no validation
        return self._softmax(H), W

    def _softmax(self, H):
        """The softmax head's probabilities of the features ``H`` (n, d): the DBN's codes,
        or the whitened frames without one; the scaling folded into the head's weights,
        the temperature applied. (n, n_classes)"""
        A, b = self._scaled_head(self._head())
        z = H @ A + b                                             # (n, n_classes) logits
        if z.shape[1] == 1:  # two rooms: one logit z; softmax([0, z]) = [1 - p, p]
            z = np.column_stack([np.zeros(len(z)), z[:, 0]])
        z /= getattr(self, "temperature_", 1.0)
        # the softmax in place (SciPy's costs 10x this for one frame)
        z -= z.max(axis=1, keepdims=True)
        np.exp(z, out=z)
        z /= z.sum(axis=1, keepdims=True)
        return z

    # -- novelty ------------------------------------------------------------------------

    def _fit_density(self, T):
        """The novelty model's density of frames: the classifier's whitening and DBN, or
        where the classifier has none (``features="pixels"``: no DBN; ``"cnn"``: neither)
        a whitening ``novelty_whitening_`` and a DBN ``novelty_dbn_`` of its own."""
        from tinyplaces.preprocessing import ZCAWhitening

        if "whiten" not in self.pipeline_.named_steps:
            self.novelty_whitening_ = ZCAWhitening(
                **(DEFAULT_WHITENING if self.whitening_params is None
                   else self.whitening_params)).fit(T)
        if "dbn" not in self.pipeline_.named_steps:
            self.novelty_dbn_ = self._make_dbn().fit(self._novelty_whiten(T))
        self.novelty_orientation_ = OrientationMLP(random_state=self.random_state).fit(T)
        dbn = self._novelty_dbn()
        first = dbn.layers_[0]._mean_hiddens(self._novelty_whiten(T).astype(
            dbn.layers_[0].components_.dtype, copy=False))
        self.novelty_neighbours_ = CodeNeighbours().fit(top_codes(dbn, first))

    def _check_loaded(self):
        """What :func:`tinyplaces.load` asks of a recognizer read from a file (after its
        parts passed their own checks): a positive temperature (a negative one turns
        every probability round), a filter of its classes, and that it recognizes:
        three probe frames give probabilities (finite, summing to 1, one per class; an
        SVM head: finite margins; not the CNN's, whose network needs PyTorch and its
        device) and novelty scores that are numbers. Arrays whose shapes disagree fail
        here, named, not at the first frame."""
        t = getattr(self, "temperature_", 1.0)
        if isinstance(t, bool) or not isinstance(t, Real) or not (np.isfinite(t) and t > 0):
            raise InputError(f"PlaceRecognizer.temperature_ must be a positive number; got "
                             f"{t!r}.")
        if not hasattr(self, "classes_"):
            return
        k = len(self.classes_)
        hmm = getattr(self, "hmm_", None)
        if hmm is not None and len(getattr(hmm, "classes_", ())) != k:
            raise InputError(f"PlaceRecognizer.hmm_ filters "
                             f"{len(getattr(hmm, 'classes_', ()))} classes, not its {k}.")
        # the CNN's network runs on PyTorch, on the device it was trained on: probing
        # its probabilities would refuse the file where torch or that device is missing
        # (predict says so, naming them); its novelty model is NumPy's, probed as any
        cnn = self.features == "cnn"
        rng = np.random.default_rng(0)
        ramp = np.linspace(0, 255, 32)[None, :].repeat(24, axis=0)
        probe = np.stack([ramp, 255 - ramp, rng.integers(0, 256, (24, 32))]).astype(np.uint8)
        svm = getattr(self, "head", "softmax") != "softmax"   # margins, no probabilities
        try:
            with np.errstate(all="ignore"):   # what is not finite is named below
                P = (np.full((3, k), 1 / k) if cnn else
                     np.asarray(self.decision_function(probe) if svm
                                else self.predict_proba(probe)))
                scores = (np.asarray(self.novelty_score(probe))
                          if getattr(self, "novelty_", None) is not None else np.zeros(3))
        except Exception as exc:  # noqa: BLE001 (whatever the arrays' disagreement raises)
            raise InputError(f"PlaceRecognizer cannot recognize a frame: "
                             f"{type(exc).__name__}: {exc}") from exc
        if svm and (len(P) != 3 or not np.isfinite(P).all()):
            raise InputError(f"PlaceRecognizer gives no margins of its {k} classes for a "
                             f"frame (shape {P.shape}, finite: {bool(np.isfinite(P).all())}).")
        if not svm and (P.shape != (3, k) or not np.isfinite(P).all()
                        or not np.allclose(P.sum(axis=1), 1.0, atol=1e-4)):
            raise InputError(f"PlaceRecognizer gives no probabilities of its {k} classes "
                             f"for a frame (shape {P.shape}, finite: "
                             f"{bool(np.isfinite(P).all())}).")
        if scores.shape != (3,) or np.isnan(scores).any():
            raise InputError("PlaceRecognizer gives a novelty score that is not a number.")

    def _novelty_whiten(self, T):
        if self._step("whiten") is not None:
            return self._whiten(T)
        return self.novelty_whitening_.transform(T).astype(np.float32, copy=False)

    def _novelty_dbn(self):
        return getattr(self, "novelty_dbn_", None) or self._step("dbn")

    def _novelty_statistics(self, T, W=None, codes=False):
        """The novelty statistics of tiny images ``T`` (and, with ``codes``, the novelty
        DBN's layer codes of ``T``)."""
        out = _statistics_and_codes(
            T, self._novelty_whiten, self._novelty_dbn(), whitened=W,
            orientation=getattr(self, "novelty_orientation_", None),
            neighbours=getattr(self, "novelty_neighbours_", None))
        return out if codes else out[0]

    def novelty_score(self, X):
        """How unlike the training frames each frame is (higher: less like them); frames
        above ``novelty_threshold_`` are novel. Works whatever the head.

        Returns
        -------
        ndarray of shape (n,)
        """
        check_fitted(self, "novelty_")
        T = self._tiny(X)
        with few_frames(len(T)):
            return self.novelty_.score_samples(self._novelty_statistics(T))

    def is_novel(self, X):
        """True for the frames whose :meth:`novelty_score` exceeds ``novelty_threshold_``;
        shape (n,)."""
        return self.novelty_score(X) > self.novelty_threshold_

    @property
    def novelty_threshold_(self):
        check_fitted(self, "novelty_")
        return self.novelty_.novelty_threshold_

    @novelty_threshold_.setter
    def novelty_threshold_(self, value):
        self.novelty_.novelty_threshold_ = float(value)

    def _scaled_head(self, head):
        """The standardisation folded into the softmax's weights, computed once:
        ``((H - mean) / scale) @ coef.T + intercept = H @ A + b`` with
        ``A = (coef / scale).T`` and ``b = intercept - mean @ A``. Skips two rounds of
        input validation per call, which cost more than the product for one frame."""
        scaler = self._step("scale")
        cache = getattr(self, "_head_affine", None)
        if cache is None or cache[0] is not head or cache[1] is not scaler:
            A = np.ascontiguousarray((head.coef_ / scaler.scale_).T)  # (d, k)
            b = head.intercept_ - scaler.mean_ @ A                 # (k,)
            cache = (head, scaler, A, b)
            self._head_affine = cache
        return cache[2], cache[3]

    def decision_function(self, X):
        """Raw class scores of the head (logits before any temperature, or SVM margins),
        (n, n_classes)."""
        F = self.transform(X)
        if not len(F):   # scikit-learn's shapes: (n,) for two classes, else (n, k)
            k = len(self.classes_)
            return np.zeros((0,) if k == 2 else (0, k))
        return self._head().decision_function(F)

    def predict_sequence_proba(self, X, lengths=None, novelty=False):
        """Probabilities filtered over time by ``hmm_`` (softmax head only).

        Parameters
        ----------
        X : images of one or more sequences, in time order.
        lengths : array-like of int, default=None
            Sequence lengths; None: the runs of ``sequence_id`` when ``X`` is a
            FrameIndex, else one sequence.
        novelty : bool, default=False
            Novel frames (:meth:`is_novel`) carry no evidence: the filter predicts over
            them without updating.

        Returns
        -------
        ndarray of shape (n, n_classes)
        """
        return self._filtered(X, lengths, novelty)[0]

    def _filtered(self, X, lengths, novelty):
        """Filtered probabilities and the novel mask (None without ``novelty``)."""
        P, novel = self._proba_and_novelty(X, novelty)
        return self.hmm_.predict_proba(P, _lengths_of(X, lengths), novel), novel

    def proba_and_novelty(self, X):
        """:meth:`predict_proba` and :meth:`is_novel` of ``X`` at once, as ``predict(X,
        novelty=True)`` computes them: each frame decoded and whitened once, and, where
        the novelty model's DBN is the classifier's (a DBN recognizer, not fine-tuned),
        the frame and its rotated copy coded in one product that both read (the
        probabilities then equal :meth:`predict_proba`'s to float32 rounding, about
        1e-6); for a robot's one-frame loop. Softmax head only.

        Returns
        -------
        proba : ndarray of shape (n, n_classes)
        novel : ndarray of shape (n,), bool
        """
        return self._proba_and_novelty(X, True)

    def _proba_and_novelty(self, X, novelty):
        """Probabilities and, with ``novelty``, the novel mask of ``X`` (decoded and
        whitened once for both)."""
        if not novelty:
            if self.head != "softmax":
                self.predict_proba(X)                      # raises, saying why
            T = self._tiny(X)
            with few_frames(len(T)):
                return self._probabilities(T), None
        P, score = self._proba_and_scores(X)
        return P, score > self.novelty_threshold_

    def _proba_and_scores(self, X):
        """Probabilities and :meth:`novelty_score` of ``X``, decoded and whitened once
        for both (and coded once where :meth:`_novelty_shares_dbn`)."""
        if self.head != "softmax":
            self.predict_proba(X)                          # raises, saying why
        T = self._tiny(X)
        check_fitted(self, "novelty_")
        with few_frames(len(T)):
            plan = frame_plan(self) if len(T) == 1 else None
            if plan is not None:      # one frame: the parameters kept (recognition._frame)
                return plan(self, T, True)
            if self._novelty_shares_dbn():
                # the classifier's whitening and DBN are the novelty model's: the frames are
                # whitened and coded once for both
                W = self._whiten(T)
                # the upside-down copies whitened apart: for one frame two matrix-vector
                # products take half the time of one product of two rows
                W2 = np.concatenate([W, self._whiten(rotated_frames(T))])
                S, codes = self._novelty_statistics(T, W2, codes=True)
                P, _ = self._proba(T, W, codes)
            else:
                P, W = self._proba(T)
                if W is not None:
                    W = np.concatenate([W, self._novelty_whiten(rotated_frames(T))])
                S = self._novelty_statistics(T, W)
            return P, self.novelty_.score_samples(S)

    def _novelty_shares_dbn(self):
        """Whether the novelty model's whitening and DBN are the classifier's: every DBN
        recognizer but a fine-tuned one (its generative DBN is ``novelty_dbn_``)."""
        return self.features == "dbn" and not hasattr(self, "novelty_dbn_")

    def predict(self, X, threshold="default", temporal=False, lengths=None, novelty=False):
        """Room of each image, or ``unknown_label`` when the top probability < threshold.

        Parameters
        ----------
        X : images, as for :meth:`fit`.
        threshold : float in [0, 1], None or "default", default="default"
            ``"default"`` uses ``self.threshold`` (0.55); None accepts every frame. With
            ``head="svm"`` only None/"default" are allowed and no frame is rejected.
        temporal : bool, default=False
            Decide on the HMM-filtered posteriors (:meth:`predict_sequence_proba`).
        lengths : array-like of int, default=None
            Sequence lengths when ``temporal`` (as for :meth:`predict_sequence_proba`).
        novelty : bool, default=False
            Answer ``novelty_label`` ("novel") for the frames unlike the training frames
            (:meth:`is_novel`), whatever the classifier says; with ``temporal`` they
            carry no evidence to the filter either. Applies to either head. The
            probabilities decided on are :meth:`proba_and_novelty`'s (equal to
            :meth:`predict_proba`'s to float32 rounding).

        Returns
        -------
        ndarray of shape (n,)
        """
        if self.head == "svm":
            if threshold not in ("default", None) or temporal:
                raise InputError("threshold and temporal apply only to head='softmax'; a "
                                 "linear SVM gives margins, not probabilities.")
            F = self.transform(X)
            pred = self._head().predict(F) if len(F) else self.classes_[:0]
            return mark_novel(pred, self.is_novel(X), self.novelty_label) if novelty \
                else pred
        if isinstance(threshold, str) and threshold == "default":
            threshold = self.threshold
        if temporal:
            P, novel = self._filtered(X, lengths, novelty)
        else:
            P, novel = self._proba_and_novelty(X, novelty)
        pred = decide(P, self.classes_, threshold=threshold, unknown_label=self.unknown_label)
        return pred if novel is None else mark_novel(pred, novel, self.novelty_label)

    def score(self, X, y, sample_weight=None):
        """Accuracy of :meth:`predict` without threshold (every frame answered)."""
        from sklearn.metrics import accuracy_score

        return accuracy_score(y, self.predict(X, threshold=None), sample_weight=sample_weight)

    def __sklearn_is_fitted__(self):
        return hasattr(self, "classes_")

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.transformer_tags.preserves_dtype = ["float32"]   # tiny images are float32
        return tags
