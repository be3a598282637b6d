"""Bernoulli-Bernoulli RBM: binary (or probability-valued) visible and hidden units.

Energy::

    E(v, h) = - sum_i b_i v_i - sum_ij v_i W_ji h_j - sum_j c_j h_j

so ``p(h_j = 1 | v) = sigmoid(c_j + sum_i W_ji v_i)`` and
``p(v_i = 1 | h) = sigmoid(b_i + sum_j W_ji h_j)``. In a DBN its visible units are the
hidden probabilities of the layer below (values in [0, 1], Hinton 2006).

References
----------
Hinton, Osindero & Teh, "A fast learning algorithm for deep belief nets", Neural
Computation 18, 2006. Hinton, "A practical guide to training restricted Boltzmann
machines", 2010.
"""

import numpy as np

from tinyplaces.exceptions import InputError
from tinyplaces.rbm._base import _BaseRBM, _softplus

__all__ = ["BernoulliRBM"]


class BernoulliRBM(_BaseRBM):
    """Bernoulli restricted Boltzmann machine trained by CD-k / PCD.

    Parameters are those of :class:`GaussianBernoulliRBM` (less ``learn_sigma``) with
    these defaults: ``n_components=128``, ``learning_rate=0.02``. Input values must lie in
    [0, 1] (they are read as probabilities of the visible units being on).

    Parameters
    ----------
    n_components : int, default=128
    learning_rate : float, default=0.02
    batch_size : int, default=100
    n_iter : int, default=100
    n_gibbs_steps : int, default=1
    persistent : bool, default=False
    momentum : float, default=0.9
    initial_momentum : float, default=0.5
    n_initial_momentum_epochs : int, default=5
    weight_decay : float, default=0.0002
    weight_decay_l1 : float, default=0.0
    learning_rate_schedule : {"constant", "linear"}, default="constant"
    sparsity_target : float or None, default=None
    sparsity_cost : float, default=0.1
    sparsity_decay : float, default=0.95
    visible_reconstruction : {"mean", "sample"}, default="mean"
        Negative-phase visible states: probabilities (Hinton 2010, section 3.2) or
        binary samples. Probabilities make CD-k biased whatever k; persistent chains
        always keep sampled states.
    validation_fraction : float, default=0.1
    init_scale : float, default=0.01
    backend : {"numpy", "torch"}, default="numpy"
    device : str, default="cpu"
    training_precision : {"float32", "bfloat16"}, default="float32"
        As for :class:`GaussianBernoulliRBM`: bfloat16 products (torch only).
    verbose : int, default=0
    random_state : int, Generator, RandomState or None, default=None

    Attributes
    ----------
    components_ : ndarray of shape (n_components, n_features_in_)
    intercept_hidden_ : ndarray of shape (n_components,)
    intercept_visible_ : ndarray of shape (n_features_in_,)
        Initialised to ``log(p / (1 - p))`` of the mean input ``p`` (Hinton 2010, 8.1).
    n_features_in_ : int
    n_epochs_ : int
    history_ : dict of lists

    Examples
    --------
    >>> import numpy as np
    >>> from tinyplaces import BernoulliRBM
    >>> X = (np.random.default_rng(0).random((300, 12)) > 0.5).astype(np.float32)
    >>> BernoulliRBM(n_components=4, n_iter=3, random_state=0).fit(X).transform(X).shape
    (300, 4)
    """

    def __init__(self, n_components=128, *, learning_rate=0.02, batch_size=100,
                 n_iter=100, n_gibbs_steps=1, persistent=False, momentum=0.9,
                 initial_momentum=0.5, n_initial_momentum_epochs=5, weight_decay=0.0002,
                 weight_decay_l1=0.0, learning_rate_schedule="constant",
                 sparsity_target=None, sparsity_cost=0.1, sparsity_decay=0.95,
                 visible_reconstruction="mean", validation_fraction=0.1, init_scale=0.01,
                 backend="numpy", device="cpu", training_precision="float32", verbose=0,
                 random_state=None):
        self.n_components = n_components
        self.learning_rate = learning_rate
        self.batch_size = batch_size
        self.n_iter = n_iter
        self.n_gibbs_steps = n_gibbs_steps
        self.persistent = persistent
        self.momentum = momentum
        self.initial_momentum = initial_momentum
        self.n_initial_momentum_epochs = n_initial_momentum_epochs
        self.weight_decay = weight_decay
        self.weight_decay_l1 = weight_decay_l1
        self.learning_rate_schedule = learning_rate_schedule
        self.sparsity_target = sparsity_target
        self.sparsity_cost = sparsity_cost
        self.sparsity_decay = sparsity_decay
        self.visible_reconstruction = visible_reconstruction
        self.validation_fraction = validation_fraction
        self.init_scale = init_scale
        self.backend = backend
        self.device = device
        self.training_precision = training_precision
        self.verbose = verbose
        self.random_state = random_state

    def _check_input(self, X, reset=False):
        X = super()._check_input(X, reset=reset)
        lo, hi = X.min(), X.max()
        if lo < 0 or hi > 1:
            raise InputError(
                f"BernoulliRBM needs input values in [0, 1] (probabilities of the visible "
                f"units); got values in [{lo:.4g}, {hi:.4g}]. Scale the data, or use "
                "GaussianBernoulliRBM for real-valued (e.g. whitened) input.")
        return X

    # the formulas, written once on backend arrays (inference: NumPy) ------------------
    def _hidden_input_b(self, be, P, v, out):
        """``c + W v``, (n, n_hidden)."""
        return be.affine(v, P.W.T, P.c, out)

    def _visible_mean_b(self, be, P, h, out):
        """``p(v = 1 | h) = sigmoid(b + h W)``, (n, n_visible)."""
        return be.sigmoid_(be.affine(h, P.W, P.b, out))

    def _sample_from_mean_b(self, be, P, mean, out, gen, scratch):
        """``out ~ Bernoulli(mean)``."""
        return be.bernoulli_(gen, mean, out, scratch)

    def _visible_term(self, P, v):
        """``-sum_i b_i v_i``, (n,)."""
        return -(v @ P.b)

    def _hidden_free_energy(self, P, h):
        """``F(h) = -c.h - sum_i softplus(b_i + (h W)_i)``, (m,)."""
        return -(h @ P.c) - _softplus(P.b + h @ P.W).sum(axis=1)

    def _visible_bias_grad_b(self, be, P, V, n_pos):
        """``-dE/db = v``: ``sum v+ - sum v-``, (n_visible,)."""
        return be.signed_colsum(V, n_pos)

    def _init_visible_bias(self, X):
        p = np.clip(X.mean(axis=0), 1e-3, 1 - 1e-3)
        return np.log(p / (1 - p))
