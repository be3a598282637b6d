"""Deep Belief Network: a greedy layer-wise stack of RBMs.

Each layer is trained, unsupervised, on the hidden probabilities of the layer below,
then frozen (Hinton, Osindero & Teh 2006). The default is the paper's 768-256-128 net:
a Gaussian-Bernoulli RBM on whitened tiny images under a Bernoulli RBM.

References
----------
G. E. Hinton, S. Osindero, Y.-W. Teh, "A fast learning algorithm for deep belief nets",
Neural Computation 18(7), 2006. Hasasneh, Frenoux & Tarroux, ICINCO 2012.
"""

from numbers import Integral

import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin, _fit_context
from sklearn.utils.validation import check_is_fitted, validate_data

from tinyplaces._validation import Interval, StrOptions
from tinyplaces.exceptions import InputError
from tinyplaces.rbm._base import _make_rng
from tinyplaces.rbm.bernoulli import BernoulliRBM
from tinyplaces.rbm.gaussian import GaussianBernoulliRBM

__all__ = ["DBN"]


class DBN(TransformerMixin, BaseEstimator):
    """Greedy layer-wise Deep Belief Network (stack of RBMs).

    Parameters
    ----------
    hidden_layer_sizes : tuple of int, default=(256, 128)
        Hidden units per layer, bottom to top.
    first_layer : {"gaussian", "bernoulli"}, default="gaussian"
        Visible units of the bottom RBM: Gaussian for whitened real-valued input,
        Bernoulli for input in [0, 1]. The layers above are always Bernoulli.
    n_iter : int, default=100
        Epochs per layer (unless ``layer_params`` says otherwise).
    batch_size : int, default=100
    layer_params : list of dict or None, default=None
        Per-layer keyword arguments for the RBM of that layer (e.g.
        ``[{"learning_rate": 0.002}, {"learning_rate": 0.02, "sparsity_target": 0.05}]``);
        they override ``n_iter``, ``batch_size`` and the RBM's own defaults (Gaussian:
        learning rate 0.002, weight decay 0.0002; Bernoulli: learning rate 0.02).
    output : {"top", "all"}, default="top"
        What :meth:`transform` returns: ``"top"`` the top layer's hidden probabilities
        (the paper's features), ``"all"`` every layer's side by side, bottom first (the
        recommended settings' features: the first layer's localized parts and the codes
        above them; on the development world the softmax on them gained +0.8 to +1.2
        points over the top layer alone, see DEVELOPERS.md). Training is the same.
    backend : {"numpy", "torch"}, default="numpy"
    device : str, default="cpu"
    training_precision : {"float32", "bfloat16"}, default="float32"
        Every layer's (see :class:`GaussianBernoulliRBM`): bfloat16 training products
        with ``backend="torch"``; a layer's ``layer_params`` may override it.
    verbose : int, default=0
    random_state : int, Generator, RandomState or None, default=None
        One generator is drawn from it per ``fit``; each layer gets its own seed from it.

    Attributes
    ----------
    layers_ : list of GaussianBernoulliRBM / BernoulliRBM
        The fitted, frozen layers, bottom first.
    n_features_in_ : int

    Examples
    --------
    >>> import numpy as np
    >>> from tinyplaces import DBN
    >>> X = np.random.default_rng(0).standard_normal((400, 20)).astype(np.float32)
    >>> dbn = DBN(hidden_layer_sizes=(16, 8), n_iter=3, random_state=0).fit(X)
    >>> dbn.transform(X).shape
    (400, 8)
    """

    _parameter_constraints = {
        "hidden_layer_sizes": ["array-like"],
        "first_layer": [StrOptions({"gaussian", "bernoulli"})],
        "n_iter": [Interval(Integral, 0, None, closed="left")],
        "batch_size": [Interval(Integral, 1, None, closed="left")],
        "layer_params": [list, tuple, None],
        "output": [StrOptions({"top", "all"})],
        "backend": [StrOptions({"numpy", "torch"})],
        "device": [str],
        "training_precision": [StrOptions({"float32", "bfloat16"})],
        "verbose": ["verbose"],
        "random_state": ["random_state"],
    }

    def __init__(self, hidden_layer_sizes=(256, 128), *, first_layer="gaussian", n_iter=100,
                 batch_size=100, layer_params=None, output="top", backend="numpy",
                 device="cpu", training_precision="float32", verbose=0, random_state=None):
        self.hidden_layer_sizes = hidden_layer_sizes
        self.first_layer = first_layer
        self.n_iter = n_iter
        self.batch_size = batch_size
        self.layer_params = layer_params
        self.output = output
        self.backend = backend
        self.device = device
        self.training_precision = training_precision
        self.verbose = verbose
        self.random_state = random_state

    def _layer_settings(self):
        sizes = list(self.hidden_layer_sizes)
        if not sizes or not all(isinstance(s, Integral) and s >= 1 for s in sizes):
            raise InputError("The 'hidden_layer_sizes' parameter of DBN must be a non-empty "
                             f"sequence of positive integers. Got {self.hidden_layer_sizes!r}"
                             " instead.")
        extra = list(self.layer_params) if self.layer_params is not None else [{}] * len(sizes)
        if len(extra) != len(sizes) or not all(isinstance(e, dict) for e in extra):
            raise InputError(f"The 'layer_params' parameter of DBN must be a list of "
                             f"{len(sizes)} dicts, one per layer. Got {self.layer_params!r} "
                             "instead.")
        out = []
        for i, (size, params) in enumerate(zip(sizes, extra, strict=True)):
            cls = GaussianBernoulliRBM if (i == 0 and self.first_layer == "gaussian") \
                else BernoulliRBM
            settings = {"n_components": int(size), "n_iter": self.n_iter,
                        "batch_size": self.batch_size, "backend": self.backend,
                        "device": self.device, "training_precision": self.training_precision,
                        "verbose": self.verbose}
            unknown = sorted(set(params) - set(cls().get_params()))
            if unknown:
                raise InputError(
                    f"The 'layer_params' parameter of DBN has unknown keys {unknown} for "
                    f"layer {i} ({cls.__name__}); valid keys: "
                    f"{sorted(cls().get_params())}.")
            settings.update(params)
            out.append((cls, settings))
        return out

    def _check_settings(self):
        """The DBN's parameters and each layer's, as :meth:`fit` checks them, without
        data (a recognizer checks them before it decodes any frame)."""
        self._validate_params()
        for cls, params in self._layer_settings():
            cls(**params)._validate_params()

    @_fit_context(prefer_skip_nested_validation=False)
    def fit(self, X, y=None):
        """Train the layers greedily, bottom first. Returns ``self``.

        Reports each epoch to :func:`tinyplaces._progress.report` as
        ``("training the DBN, layer k of n", epochs done, epochs of that layer)``.
        """
        X = validate_data(self, X, dtype=[np.float32, np.float64])
        settings = self._layer_settings()
        rng = _make_rng(self.random_state)
        seeds = rng.integers(0, 2**32 - 1, size=len(settings))
        layers = []
        H = X
        for k, ((cls, params), seed) in enumerate(zip(settings, seeds, strict=True)):
            params.setdefault("random_state", int(seed))
            rbm = cls(**params)
            rbm._validate_params()
            rbm._fit(H, f"training the DBN, layer {k + 1} of {len(settings)}")
            layers.append(rbm)                            # (n, n_l) -> fitted layer
            H = rbm.transform(H)                          # (n, n_{l+1}) probabilities
        self.layers_ = layers
        return self

    def transform(self, X):
        """Hidden probabilities: the top layer's, shape (n_samples,
        hidden_layer_sizes[-1]), or with ``output="all"`` every layer's side by side,
        bottom first, shape (n_samples, sum(hidden_layer_sizes)).

        Each layer passes up its probabilities ``p(h | v)`` (mean-field), so each row's
        features depend on that row alone.
        """
        check_is_fitted(self, "layers_")
        H = validate_data(self, X, reset=False, dtype=[np.float32, np.float64])
        # validated once here: each layer's own transform would check again, which
        # costs more than the products for the single frames a robot classifies
        return self._codes(H)

    def _codes(self, H):
        """:meth:`transform` of an array already checked (2-D, float, ``n_features_in_``
        columns): no validation, which costs 3-4x the products for one frame."""
        H = H.astype(self.layers_[0].components_.dtype, copy=False)
        codes = []
        for rbm in self.layers_:
            H = rbm._mean_hiddens(H)
            codes.append(H)
        return self._joined(codes)

    def _joined(self, codes):
        """The features of ``output`` from every layer's hidden probabilities ``codes``
        (a list, first layer first)."""
        return np.hstack(codes) if self.output == "all" and len(codes) > 1 else codes[-1]

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.transformer_tags.preserves_dtype = ["float64", "float32"]
        return tags


