"""Gaussian-Bernoulli RBM: real-valued visible units, binary hidden units.

Energy (the paper's equation 7; Hinton 2010, section 13.2), with ``v' = v / sigma``::

    E(v, h) = sum_i (v_i - b_i)^2 / (2 sigma_i^2) - sum_ij v'_i W_ji h_j - sum_j c_j h_j

so that ``p(h_j = 1 | v) = sigmoid(c_j + sum_i W_ji v_i / sigma_i)`` and
``p(v_i | h) = N(b_i + sigma_i sum_j W_ji h_j, sigma_i^2)``; with sigma = 1 (whitened
input of unit variance, the default) the visible units are ``N(b + W^T h, 1)``.

References
----------
Hasasneh, Frenoux & Tarroux, "Semantic Place Recognition based on Deep Belief Networks
and Tiny Images", ICINCO 2012. Hinton, "A practical guide to training restricted
Boltzmann machines", 2010. Cho, Ilin & Raiko, "Improved learning of Gaussian-Bernoulli
restricted Boltzmann machines", ICANN 2011 (learning log sigma).
"""

import numpy as np

from tinyplaces.rbm._base import _BaseRBM

__all__ = ["GaussianBernoulliRBM"]

_MIN_LOG_SIGMA = np.log(1e-3)


class GaussianBernoulliRBM(_BaseRBM):
    """Gaussian-Bernoulli restricted Boltzmann machine trained by CD-k / PCD.

    Parameters
    ----------
    n_components : int, default=256
        Number of binary hidden units.
    learning_rate : float, default=0.002
        Step size of mini-batch SGD (the gradient is the batch mean). The paper's value.
    batch_size : int, default=100
    n_iter : int, default=100
        Number of epochs (scikit-learn's name for it); 0 only initialises.
    n_gibbs_steps : int, default=1
        ``k`` of CD-k.
    persistent : bool, default=False
        Persistent CD (Tieleman 2008): negative chains carry over between batches.
    momentum : float, default=0.9
        Momentum after the first ``n_initial_momentum_epochs`` epochs.
    initial_momentum : float, default=0.5
    n_initial_momentum_epochs : int, default=5
    weight_decay : float, default=0.0002
        L2 penalty on the weights (not the biases).
    weight_decay_l1 : float, default=0.0
        L1 penalty on the weights: each step moves every weight by
        ``-learning_rate * weight_decay_l1 * sign(W)``, which drives small weights to
        zero and so favours filters with few non-zero pixels (localized features).
    learning_rate_schedule : {"constant", "linear"}, default="constant"
        "linear" decays the learning rate of epoch ``e`` (0-based) to
        ``learning_rate * (n_iter - e) / n_iter``; later ``partial_fit`` calls keep the
        last epoch's rate.
    sparsity_target : float in (0, 1) or None, default=None
        Target mean activation of each hidden unit (Lee et al. 2008); None for none.
    sparsity_cost : float, default=0.1
        Weight of the sparsity penalty on the hidden biases.
    sparsity_decay : float, default=0.95
        Decay of the running estimate of each unit's mean activation.
    visible_reconstruction : {"mean", "sample"}, default="mean"
        Negative-phase visible states: the mean of ``p(v | h)`` (noise-free, the usual
        choice for Gaussian units, Hinton 2010 section 13.2) or a sample. Mean-field
        reconstructions make CD-k biased whatever k (they are not a Gibbs chain); use
        "sample" when the exact gradient matters. Persistent chains always keep sampled
        states.
    learn_sigma : bool, default=False
        Learn one standard deviation per visible unit (as ``log sigma``), initialised at
        the data's standard deviation; otherwise sigma stays 1. Learning sigma samples
        the negative-phase visible states whatever ``visible_reconstruction`` says.
    validation_fraction : float in [0, 1), default=0.1
        Rows held out by ``fit`` (not trained on) to monitor the free-energy gap.
    init_scale : float, default=0.01
        Standard deviation of the initial weights.
    backend : {"numpy", "torch"}, default="numpy"
    device : str, default="cpu"
        Torch device ("cpu", "cuda", ...); the numpy backend accepts "cpu" only.
    training_precision : {"float32", "bfloat16"}, default="float32"
        Precision of the training's matrix products (``backend="torch"`` only):
        "bfloat16" multiplies bfloat16 copies of the operands and rounds the products
        to bfloat16 (about 3 significant digits) before they join the working arrays;
        the weights, their updates and everything else stay in the input's dtype, as
        does the fitted model, which predicts the same way. On a CPU with bfloat16
        instructions (AVX512-BF16, AMX) or a GPU the products are faster (2.3x on an
        AMD EPYC Zen 4, a CD-1 epoch 1.6x: ``benchmarks/bench_rbm.py``); on a CPU
        without them they are usually slower than float32's.
    verbose : int, default=0
        Log one line per epoch (logger "tinyplaces", level INFO).
    random_state : int, Generator, RandomState or None, default=None
        Seeds the initial weights, the validation split, the shuffles and the Gibbs
        samples. The same seed and backend give the same result; the two backends draw
        different random streams, so they agree in distribution, not bit for bit.

    Attributes
    ----------
    components_ : ndarray of shape (n_components, n_features_in_)
        Weights ``W``.
    intercept_hidden_ : ndarray of shape (n_components,)
    intercept_visible_ : ndarray of shape (n_features_in_,)
    sigma_ : ndarray of shape (n_features_in_,)
        Visible standard deviations (ones unless ``learn_sigma``).
    n_features_in_ : int
    n_epochs_ : int
        Epochs trained so far (``fit`` and ``partial_fit`` together).
    history_ : dict of lists
        Per epoch: ``epoch``, ``reconstruction_error``, ``free_energy_gap``,
        ``mean_hidden_activation``.

    Notes
    -----
    Not checked: that the input is whitened. With ``sigma = 1`` the model assumes unit
    variance; raw pixels in [0, 255] make training diverge, which raises
    :class:`~tinyplaces.rbm.TrainingDivergedError`.

    Examples
    --------
    >>> import numpy as np
    >>> from tinyplaces import GaussianBernoulliRBM
    >>> X = np.random.default_rng(0).standard_normal((500, 16)).astype(np.float32)
    >>> rbm = GaussianBernoulliRBM(n_components=8, n_iter=5, random_state=0).fit(X)
    >>> rbm.transform(X).shape, rbm.transform(X).dtype
    ((500, 8), dtype('float32'))
    """

    _parameter_constraints = {**_BaseRBM._parameter_constraints, "learn_sigma": ["boolean"]}

    def __init__(self, n_components=256, *, learning_rate=0.002, batch_size=100,
                 n_iter=100, n_gibbs_steps=1, persistent=False, momentum=0.9,
                 initial_momentum=0.5, n_initial_momentum_epochs=5, weight_decay=0.0002,
                 weight_decay_l1=0.0, learning_rate_schedule="constant",
                 sparsity_target=None, sparsity_cost=0.1, sparsity_decay=0.95,
                 visible_reconstruction="mean", learn_sigma=False, validation_fraction=0.1,
                 init_scale=0.01, backend="numpy", device="cpu", training_precision="float32",
                 verbose=0, random_state=None):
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
        self.learn_sigma = learn_sigma
        self.validation_fraction = validation_fraction
        self.init_scale = init_scale
        self.backend = backend
        self.device = device
        self.training_precision = training_precision
        self.verbose = verbose
        self.random_state = random_state

    # the formulas, written once on backend arrays (inference: NumPy) ------------------
    _binary_visible = False

    def _param_arrays(self, training=False):
        """W, b, c, sigma, 1 / sigma; sigma and 1 / sigma are None when sigma = 1 and
        not learned (no scaling at all: the fast path of the default)."""
        sigma = self.sigma_
        if (training and self.learn_sigma) or not (sigma == 1).all():
            return (self.components_, self.intercept_visible_, self.intercept_hidden_,
                    sigma, (1 / sigma).astype(sigma.dtype))
        return self.components_, self.intercept_visible_, self.intercept_hidden_

    def _hidden_input_b(self, be, P, v, out):
        """``c + W (v / sigma)``, (n, n_hidden)."""
        if P.inv_sigma is not None:
            v = v * P.inv_sigma
        return be.affine(v, P.W.T, P.c, out)

    def _visible_mean_b(self, be, P, h, out):
        """``E[v | h] = b + sigma (h W)``, (n, n_visible)."""
        if P.sigma is None:
            return be.affine(h, P.W, P.b, out)
        be.matmul(h, P.W, out)
        out *= P.sigma
        out += P.b
        return out

    def _sample_from_mean_b(self, be, P, mean, out, gen, scratch):
        """``out = mean + sigma N(0, 1)``."""
        be.normal_(gen, scratch)
        if P.sigma is not None:
            scratch *= P.sigma
        if out is not mean:
            out[...] = mean
        out += scratch
        return out

    def _visible_term(self, P, v):
        """``sum_i (v_i - b_i)^2 / (2 sigma_i^2)``, (n,)."""
        d = v - P.b
        if P.inv_sigma is not None:
            d *= P.inv_sigma
        return (d**2).sum(axis=1) / 2

    def _hidden_free_energy(self, P, h):
        """``F(h) = -c.h - sum_i (b_i a_i / sigma_i + a_i^2 / 2 + log(sqrt(2 pi) sigma_i))``
        with ``a = h W``: completing the square, ``E(v, h)`` is
        ``(v - b - sigma a)^2 / (2 sigma^2) - (b a / sigma + a^2 / 2) - c.h`` in ``v``,
        a Gaussian integral. (m,)."""
        a = h @ P.W                                        # (m, n_vis)
        n_vis = P.W.shape[1]
        if P.sigma is None:
            linear, log_norm = P.b * a, n_vis * np.log(np.sqrt(2 * np.pi))
        else:
            linear = P.b * P.inv_sigma * a
            log_norm = np.sum(np.log(np.sqrt(2 * np.pi) * P.sigma))
        return -(h @ P.c) - (linear + a**2 / 2).sum(axis=1) - log_norm

    def _visible_bias_grad_b(self, be, P, V, n_pos):
        """``-dE/db_i = (v_i - b_i) / sigma_i^2``, summed: the b terms cancel between
        as many positive as negative rows, leaving ``(sum v+ - sum v-) / sigma^2``."""
        g = be.signed_colsum(V, n_pos)                     # (n_vis,)
        if P.inv_sigma is not None:
            g = g * P.inv_sigma ** 2
        return g

    def _visible_for_weight_grad_b(self, be, P, V):
        """``V <- V / sigma``."""
        if P.inv_sigma is not None:
            V *= P.inv_sigma

    def _init_visible_bias(self, X):
        return X.mean(axis=0)

    def _init_extra(self, X):
        if self.learn_sigma:
            self.sigma_ = np.maximum(X.std(axis=0), np.exp(_MIN_LOG_SIGMA)).astype(X.dtype)
        else:
            self.sigma_ = np.ones(X.shape[1], dtype=X.dtype)

    def _negative_phase_samples(self):
        # Mean-field reconstructions lack the visible noise, which biases the gradient
        # of sigma upward: learning sigma needs sampled negative-phase states.
        return self.visible_reconstruction == "sample" or self.learn_sigma

    # learning log sigma (Cho, Ilin & Raiko 2011) ---------------------------------------
    def _aux_begin(self, be):
        if not self.learn_sigma:
            return None
        st = getattr(self, "_sigma_state", None)
        log_sigma = np.log(self.sigma_)
        return {"log_sigma": be.copy(log_sigma),
                "velocity": be.copy(st if st is not None else np.zeros_like(log_sigma)),
                "grad": None}

    def _aux_grad_b(self, be, P, V, H, aux, bs):
        """``-dE/d log sigma_i = (v_i - b_i)^2 / sigma_i^2 - v'_i (h W)_i``; the gradient
        is its mean over the positive rows minus the negative rows, (n_visible,)."""
        if aux is None:
            return
        A = be.matmul(H, P.W, be.empty(V.shape))   # (2 bs, n_vis); H: h+ and h- unsigned
        term = ((V - P.b) * P.inv_sigma) ** 2 - V * P.inv_sigma * A
        aux["grad"] = be.signed_colsum(term, bs) / bs

    def _aux_step_b(self, be, P, aux, mu, lr):
        if aux is None or aux["grad"] is None:
            return
        aux["velocity"] *= mu
        be.axpy_(aux["velocity"], aux["grad"], lr)
        aux["log_sigma"] += aux["velocity"]
        aux["log_sigma"].clip(_MIN_LOG_SIGMA, None, out=aux["log_sigma"]) \
            if be.name == "numpy" else aux["log_sigma"].clamp_(min=float(_MIN_LOG_SIGMA))
        with np.errstate(over="ignore", divide="ignore"):   # overflow = divergence,
            P.sigma[...] = aux["log_sigma"].exp() if be.name == "torch" \
                else np.exp(aux["log_sigma"])                 # caught after the epoch
            P.inv_sigma[...] = 1 / P.sigma

    def _aux_finite(self, be, P, aux):
        return aux is None or be.all_finite(aux["log_sigma"], P.sigma)

    def _aux_store(self, be, P, aux):
        if aux is not None:
            self.sigma_ = be.to_numpy(P.sigma).copy()
            self._sigma_state = be.to_numpy(aux["velocity"]).copy()
