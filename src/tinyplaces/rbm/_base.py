"""Restricted Boltzmann machines trained by contrastive divergence: the shared core.

References
----------
.. [1] G. E. Hinton, "Training products of experts by minimizing contrastive
       divergence", Neural Computation 14(8), 2002.
.. [2] G. E. Hinton, "A practical guide to training restricted Boltzmann machines",
       UTML TR 2010-003, 2010.
.. [3] T. Tieleman, "Training restricted Boltzmann machines using approximations to
       the likelihood gradient", ICML 2008 (persistent CD).
.. [4] H. Lee, C. Ekanadham, A. Ng, "Sparse deep belief net model for visual area V2",
       NIPS 2008 (sparsity target).

Notation, used in every docstring here: ``v`` visible (n, n_visible), ``h`` hidden
(n, n_hidden), ``W = components_`` (n_hidden, n_visible), ``b = intercept_visible_``,
``c = intercept_hidden_``, ``v'`` the visible states as the weights see them (``v``
itself for binary units, ``v / sigma`` for Gaussian ones).

Each formula is written once. The subclasses define their units' formulas (the hidden
input, the visible mean and samples, the free energy's visible term, the gradients) on
the arrays of a backend of :mod:`tinyplaces.rbm._backend`, taking the parameters
explicitly as a :class:`_Params`. Training runs them on its backend with its working
copies of the parameters; inference, monitoring and the partition function run the very
same methods on the NumPy backend with the fitted attributes. This module holds the
training loop, written once for both backends and both kinds of visible units.
"""

import logging
from numbers import Integral, Real

import numpy as np
from scipy.special import expit
from sklearn.base import BaseEstimator, TransformerMixin, _fit_context
from sklearn.utils.validation import check_is_fitted, validate_data

from tinyplaces import _progress
from tinyplaces._validation import Interval, StrOptions
from tinyplaces.exceptions import InputError
from tinyplaces.rbm import _partition
from tinyplaces.rbm._backend import NumpyBackend, get_backend

__all__ = ["TrainingDivergedError"]

_log = logging.getLogger("tinyplaces")


class TrainingDivergedError(FloatingPointError):
    """Raised when the weights of an RBM become NaN or infinite during training.

    The estimator keeps the last finite parameters (those of the epoch before).
    """


def _softplus(x):
    """``log(1 + exp(x))``, computed without overflow: ``max(x, 0) + log1p(exp(-|x|))``,
    the formula of ``np.logaddexp(0, x)`` in NumPy's vectorised ``exp`` and ``log1p``
    (2.3x faster: 9 against 22 us for a frame and its rotated copy's 2 x 512 units)."""
    x = np.asarray(x)
    y = np.abs(x, out=np.empty_like(x, dtype=np.result_type(x, 1.0)))   # 0-d too
    np.negative(y, out=y)
    np.exp(y, out=y)
    np.log1p(y, out=y)
    y += np.maximum(x, 0)
    return y


def _make_rng(random_state):
    """One NumPy Generator per ``fit``, drawn from ``random_state`` (None, int, Generator
    or RandomState)."""
    if isinstance(random_state, np.random.Generator):
        return random_state
    if isinstance(random_state, np.random.RandomState):
        return np.random.default_rng(random_state.randint(2**32, dtype=np.uint64))
    return np.random.default_rng(random_state)


class _Params:
    """An RBM's parameters as arrays of one backend, handed to every formula explicitly.

    Inference passes the fitted attributes (NumPy), training its working copies (on its
    backend, updated in place), the partition function float64 copies: all run the same
    formulas. ``W`` (n_hidden, n_visible), ``b`` (n_visible,), ``c`` (n_hidden,); for
    Gaussian visible units ``sigma`` and ``inv_sigma = 1 / sigma`` (n_visible,), both
    None when sigma = 1 (the formulas then skip the scaling: the result is the same).
    """

    __slots__ = ("W", "b", "c", "sigma", "inv_sigma")

    def __init__(self, W, b, c, sigma=None, inv_sigma=None):
        self.W, self.b, self.c = W, b, c
        self.sigma, self.inv_sigma = sigma, inv_sigma


class _BaseRBM(TransformerMixin, BaseEstimator):
    """Shared machinery; subclasses set ``_unit_name`` and the visible-unit formulas."""

    _parameter_constraints: dict = {
        "n_components": [Interval(Integral, 1, None, closed="left")],
        "learning_rate": [Interval(Real, 0, None, closed="neither")],
        "batch_size": [Interval(Integral, 1, None, closed="left")],
        "n_iter": [Interval(Integral, 0, None, closed="left")],
        "n_gibbs_steps": [Interval(Integral, 1, None, closed="left")],
        "persistent": ["boolean"],
        "momentum": [Interval(Real, 0, 1, closed="left")],
        "initial_momentum": [Interval(Real, 0, 1, closed="left")],
        "n_initial_momentum_epochs": [Interval(Integral, 0, None, closed="left")],
        "weight_decay": [Interval(Real, 0, None, closed="left")],
        "weight_decay_l1": [Interval(Real, 0, None, closed="left")],
        "learning_rate_schedule": [StrOptions({"constant", "linear"})],
        "sparsity_target": [Interval(Real, 0, 1, closed="neither"), None],
        "sparsity_cost": [Interval(Real, 0, None, closed="left")],
        "sparsity_decay": [Interval(Real, 0, 1, closed="left")],
        "visible_reconstruction": [StrOptions({"mean", "sample"})],
        "validation_fraction": [Interval(Real, 0, 1, closed="left")],
        "init_scale": [Interval(Real, 0, None, closed="left")],
        "backend": [StrOptions({"numpy", "torch"})],
        "device": [str],
        "training_precision": [StrOptions({"float32", "bfloat16"})],
        "verbose": ["verbose"],
        "random_state": ["random_state"],
    }

    # ---------------------------------------------------------------------------------
    # the units' formulas, defined once by each subclass on backend arrays ``be``
    _binary_visible = True   # binary visible units: exact log Z may enumerate them

    def _param_arrays(self, training=False):
        """The fitted parameters as the arguments of :class:`_Params` (NumPy)."""
        return self.components_, self.intercept_visible_, self.intercept_hidden_

    def _hidden_input_b(self, be, P, v, out):
        """Total input to the hidden units ``c + W v'`` into ``out``, (n, n_hidden)."""
        raise NotImplementedError

    def _visible_mean_b(self, be, P, h, out):
        """``E[v | h]`` into ``out``, (n, n_visible)."""
        raise NotImplementedError

    def _sample_from_mean_b(self, be, P, mean, out, gen, scratch):
        """A sample of ``p(v | h)`` given its mean, into ``out`` (which may be ``mean``);
        ``scratch`` is a buffer like ``mean``."""
        raise NotImplementedError

    def _visible_term(self, P, v):
        """The part of ``F(v)`` that does not involve the hidden units, (n,) (NumPy)."""
        raise NotImplementedError

    def _hidden_free_energy(self, P, h):
        """``F(h) = -log sum_v exp(-E(v, h))`` (an integral for real-valued units), (m,)
        (NumPy; the partition function sums ``exp(-F(h))``)."""
        raise NotImplementedError

    def _visible_bias_grad_b(self, be, P, V, n_pos):
        """``sum_rows -dE/db`` over the positive rows ``V[:n_pos]`` minus the negative
        rows ``V[n_pos:]``, (n_visible,)."""
        raise NotImplementedError

    def _visible_for_weight_grad_b(self, be, P, V):
        """``V <- v'`` in place: ``-dE/dW = h v'^T``, so the weight gradient is the
        product of the hidden states with these."""

    def _init_visible_bias(self, X):
        raise NotImplementedError

    # the formulas on NumPy arrays: inference, monitoring, sampling, partition function
    def _params(self, dtype=None):
        """The fitted parameters as a :class:`_Params` of NumPy arrays (cast to
        ``dtype`` when given)."""
        arrays = self._param_arrays()
        if dtype is not None:
            arrays = [a if a is None else a.astype(dtype, copy=False) for a in arrays]
        return _Params(*arrays)

    def _hidden_input(self, v, P=None):
        """``c + W v'`` with the fitted parameters (or ``P``), (n, n_hidden)."""
        P = self._params() if P is None else P
        be = NumpyBackend(v.dtype)
        return self._hidden_input_b(be, P, v, be.empty((v.shape[0], P.W.shape[0])))

    def _mean_hiddens(self, v, P=None):
        """``p(h_j = 1 | v) = sigmoid(c_j + (W v')_j)``, (n, n_hidden).

        The logistic function is SciPy's ``expit``, one call where the backend's
        ``sigmoid_`` makes four (faster on training batches, slower on the single frames
        a robot classifies); the two agree to rounding (``tests/rbm/test_backends.py``).
        """
        x = self._hidden_input(v, P)                       # a fresh array: in place
        return expit(x, out=x)

    def _visible_mean(self, h, P=None):
        """``E[v | h]`` with the fitted parameters (or ``P``), (n, n_visible)."""
        P = self._params() if P is None else P
        be = NumpyBackend(h.dtype)
        return self._visible_mean_b(be, P, h, be.empty((h.shape[0], P.W.shape[1])))

    def _sample_visible(self, h, gen, P=None):
        """A sample of ``p(v | h)`` drawn with the NumPy generator ``gen``, (n, n_visible)."""
        P = self._params() if P is None else P
        be = NumpyBackend(h.dtype)
        mean = self._visible_mean(h, P)
        return self._sample_from_mean_b(be, P, mean, mean, gen, be.empty(mean.shape))

    def _free_energy(self, v, P=None, hidden_input=None):
        """``F(v) = visible_term(v) - sum_j softplus(c_j + (W v')_j)``, (n,);
        ``hidden_input``: ``c + W v'`` when the caller has it."""
        P = self._params() if P is None else P
        x = self._hidden_input(v, P) if hidden_input is None else hidden_input
        return self._visible_term(P, v) - _softplus(x).sum(axis=1)

    # ---------------------------------------------------------------------------------
    # public inference API
    def _check_input(self, X, reset=False):
        """2-D finite float array (float32 kept, else float64); scikit-learn's messages
        name the problem (NaN, infinity, 1-D, empty, strings, number of features)."""
        return validate_data(self, X, reset=reset, dtype=[np.float32, np.float64])

    def _check_fitted_input(self, X):
        check_is_fitted(self, "components_")
        X = self._check_input(X)
        return X.astype(self.components_.dtype, copy=False)

    def transform(self, X):
        """Hidden-unit probabilities ``p(h = 1 | v)``.

        Each row depends on that row alone (no batch statistics).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_visible)

        Returns
        -------
        H : ndarray of shape (n_samples, n_components), the dtype of the model.
        """
        X = self._check_fitted_input(X)
        return self._mean_hiddens(X)

    def reconstruct(self, X):
        """Mean-field reconstruction ``E[v | h = p(h | v)]``, shape (n, n_visible)."""
        X = self._check_fitted_input(X)
        return self._visible_mean(self._mean_hiddens(X))

    def gibbs(self, v, n_steps=1, random_state=None):
        """Run ``n_steps`` of block Gibbs sampling ``v -> h -> v`` from ``v``.

        Hidden and visible states are sampled (not mean-field). ``random_state=None``
        uses the estimator's own ``random_state``, so the same call gives the same chain.

        Returns
        -------
        v_new : ndarray of shape (n_samples, n_visible)
        """
        v = self._check_fitted_input(v)
        if not isinstance(n_steps, Integral) or n_steps < 1:
            raise InputError(f"n_steps must be an integer >= 1; got {n_steps!r}.")
        rng = _make_rng(self.random_state if random_state is None else random_state)
        P = self._params()
        be = NumpyBackend(v.dtype)
        for _ in range(int(n_steps)):
            p = self._mean_hiddens(v, P)
            h = be.bernoulli_(rng, p, p, be.empty(p.shape))
            v = self._sample_visible(h, rng, P)
        return v

    def free_energy(self, X):
        """Free energy ``F(v) = -log sum_h exp(-E(v, h))``, shape (n_samples,)."""
        X = self._check_fitted_input(X)
        return self._free_energy(X)

    def log_partition(self, method="auto", n_runs=100, n_betas=2000, random_state=None):
        """Log partition function ``log Z`` and its standard error.

        Parameters
        ----------
        method : {"auto", "exact", "ais"}
            "exact" enumerates the hidden states (and, for binary visible units, the
            visible states when fewer); it needs <= 20 units on the enumerated side.
            "ais" is annealed importance sampling [Salakhutdinov & Murray 2008].
            "auto" is exact when possible.
        n_runs, n_betas : int
            AIS particles and intermediate temperatures.
        random_state : None, int or Generator
            For AIS; None uses the estimator's ``random_state``.

        Returns
        -------
        log_z : float
        stderr : float
            0.0 for the exact method; for AIS, the delta-method standard error of
            ``log Z_hat``. AIS tends to *under*-estimate log Z when it has too few
            temperatures; the standard error does not show that bias.
        """
        check_is_fitted(self, "components_")
        if method not in ("auto", "exact", "ais"):
            raise InputError(f"method must be 'auto', 'exact' or 'ais'; got {method!r}.")
        if method == "exact" or (method == "auto" and _partition.can_enumerate(self)):
            return _partition.exact_log_partition(self), 0.0
        rng = _make_rng(self.random_state if random_state is None else random_state)
        return _partition.ais_log_partition(self, n_runs=n_runs, n_betas=n_betas, rng=rng)

    def score_samples(self, X):
        """Log-likelihood ``log p(v) = -F(v) - log Z`` of each row (log density for
        Gaussian visible units), with log Z from :meth:`log_partition` ("auto").

        Exact when the enumerated side has <= 20 units; otherwise log Z is an AIS
        estimate (seconds for a 768x256 model), repeatable with an int ``random_state``
        and different at each call with ``random_state=None``.
        """
        X = self._check_fitted_input(X)
        log_z, _ = self.log_partition()
        return -self._free_energy(X) - log_z

    def score(self, X, y=None):
        """Mean log-likelihood of ``X`` (see :meth:`score_samples`)."""
        return float(np.mean(self.score_samples(X)))

    def log_likelihood(self, X, method="auto", **ais_params):
        """Mean log-likelihood of ``X`` with log Z by ``method`` (see log_partition)."""
        X = self._check_fitted_input(X)
        log_z, _ = self.log_partition(method=method, **ais_params)
        return float(np.mean(-self._free_energy(X) - log_z))

    # ---------------------------------------------------------------------------------
    # training
    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y=None):
        """Fit the RBM to ``X`` by CD-k (or persistent CD) with mini-batch SGD.

        Reports each epoch to :func:`tinyplaces._progress.report` as
        ``("training the <class name>", epochs done, n_iter)``.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_visible)
            float32 input is trained in float32 throughout; anything else in float64.
        y : ignored

        Returns
        -------
        self
        """
        return self._fit(X, f"training the {type(self).__name__}")

    def _fit(self, X, stage):
        """:meth:`fit` without parameter validation, reporting its epochs as ``stage``
        (the DBN names its layers)."""
        X = self._check_input(X, reset=True)
        rng = _make_rng(self.random_state)
        X_train, X_valid = self._split_validation(X, rng)
        self._initialize(X_train, rng)          # held-out rows inform nothing
        self._train(X_train, X_valid, self.n_iter, stage)
        return self

    @_fit_context(prefer_skip_nested_validation=True)
    def partial_fit(self, X, y=None):
        """One epoch of training over ``X`` in mini-batches; initialises on first call.

        The optimiser state (velocities, persistent chains, random generator) carries
        over between calls. Unlike ``fit``, no validation rows are held out.

        Returns
        -------
        self
        """
        first = not hasattr(self, "components_")
        X = self._check_input(X, reset=first)
        if first:
            self._initialize(X, _make_rng(self.random_state))
        else:
            X = X.astype(self.components_.dtype, copy=False)
        self._train(X, None, 1)
        return self

    def _initialize(self, X, rng):
        """Small random weights ``W ~ N(0, init_scale^2)``, zero hidden biases, visible
        biases from the data (Hinton 2010, section 8)."""
        dtype = X.dtype
        n_visible = X.shape[1]
        self._rng = rng
        self.components_ = (self.init_scale * rng.standard_normal(
            (self.n_components, n_visible))).astype(dtype)
        self.intercept_hidden_ = np.zeros(self.n_components, dtype=dtype)
        self.intercept_visible_ = self._init_visible_bias(X).astype(dtype)
        self._init_extra(X)
        self.n_epochs_ = 0
        self.history_ = {"epoch": [], "reconstruction_error": [], "free_energy_gap": [],
                         "mean_hidden_activation": []}
        self._opt_state = None    # velocities, chains: reset by every fit
        self._sigma_state = None

    def _init_extra(self, X):
        """Hook for subclass parameters (e.g. sigma)."""

    def _split_validation(self, X, rng):
        if self.validation_fraction == 0:
            return X, None
        n_valid = int(round(self.validation_fraction * X.shape[0]))
        if n_valid == 0 or n_valid >= X.shape[0]:
            return X, None
        perm = rng.permutation(X.shape[0])
        return X[np.sort(perm[n_valid:])], X[np.sort(perm[:n_valid])]

    def _train(self, X, X_valid, n_epochs, stage=None):
        """Mini-batch SGD with momentum on the CD-k gradient (the shared loop).

        Per batch of ``m`` rows, with the learning rate ``lr``, momentum ``mu`` and
        weight decay ``lambda``::

            h+  = sigmoid(c + W v'+)                      positive phase, (m, n_hid)
            h~  ~ Bernoulli(h+)       (PCD: from the persistent chains instead)
            v-  = E[v | h~] or a sample, h- = sigmoid(c + W v'-), k times
            dW <- mu dW + lr/m (h+^T v'+ - h-^T v'-) - lr lambda W - lr lambda1 sign(W)
            W  <- W + dW;  b, c likewise, without weight decay

        (one GEMM for the gradient; ``lambda1 = weight_decay_l1``). The learning rate of
        epoch ``e`` is :meth:`_epoch_learning_rate`.

        Rows left over after the last full batch of an epoch are not used in that epoch
        (each epoch's shuffle differs, so every row is used across epochs). With a
        ``stage``, each epoch is reported as ``report(stage, epoch, n_epochs)``.
        """
        be = get_backend(self.backend, X.dtype, self.device, self.training_precision)
        if getattr(self, "_rng", None) is None:   # e.g. partial_fit after tinyplaces.load
            self._rng = _make_rng(self.random_state)
        rng = self._rng
        n, n_vis = X.shape
        n_hid = self.n_components
        bs = min(self.batch_size, n)
        gen = be.generator(rng.integers(2**62))
        # private copies: updated in place, published to the attributes once an epoch
        W, *rest = self._param_arrays(training=True)
        P = _Params(be.copy_weights(W), *(None if a is None else be.copy(a) for a in rest))
        be.track_weights(P.W)
        st = getattr(self, "_opt_state", None)
        if st is None:
            chains = X[rng.integers(0, n, bs)] if self.persistent else None
            st = {"dW": np.zeros_like(self.components_),
                  "db": np.zeros_like(self.intercept_visible_),
                  "dc": np.zeros_like(self.intercept_hidden_),
                  "q": np.full(n_hid, self.sparsity_target or 0.0, dtype=X.dtype),
                  "chains": chains}
        if self.persistent and (st["chains"] is None or len(st["chains"]) != bs):
            # one chain per batch row: a partial_fit on fewer rows than the batch size
            # redraws the chains from the data
            st["chains"] = X[rng.integers(0, n, bs)]
        dW = be.copy_weights(st["dW"])                   # in W's memory order
        db, dc, q = (be.copy(st[key]) for key in ("db", "dc", "q"))
        chains = be.copy(st["chains"]) if st["chains"] is not None else None
        Xb = be.asarray(X)                               # (n, n_vis)
        V = be.empty((2 * bs, n_vis))    # rows [:bs] positive phase, [bs:] negative
        H = be.empty((2 * bs, n_hid))
        Hs = be.empty((bs, n_hid))       # sampled hidden states
        U = be.empty((bs, n_hid))        # uniform scratch
        Uv = be.empty((bs, n_vis))       # visible scratch
        sparse = self.sparsity_target is not None and self.sparsity_cost > 0
        samples = self._negative_phase_samples()
        aux = self._aux_begin(be)
        monitor = np.sort(rng.choice(n, size=min(n, 1000), replace=False))

        for done in range(n_epochs):
            epoch = self.n_epochs_
            mu = (self.initial_momentum if epoch < self.n_initial_momentum_epochs
                  else self.momentum)
            lr = self._epoch_learning_rate(epoch)
            saved = self._snapshot()
            perm = be.index_array(rng.permutation(n))
            vp, vn, hp, hn = V[:bs], V[bs:], H[:bs], H[bs:]
            for start in range(0, n - bs + 1, bs):
                be.take_rows(Xb, perm[start:start + bs], vp)
                be.sigmoid_(self._hidden_input_b(be, P, vp, hp))
                if chains is not None:                    # persistent CD
                    be.sigmoid_(self._hidden_input_b(be, P, chains, hn))
                    be.bernoulli_(gen, hn, Hs, U)
                else:
                    be.bernoulli_(gen, hp, Hs, U)
                for step in range(self.n_gibbs_steps):
                    self._visible_mean_b(be, P, Hs, vn)
                    if samples:
                        self._sample_from_mean_b(be, P, vn, vn, gen, Uv)
                    be.sigmoid_(self._hidden_input_b(be, P, vn, hn))
                    if step + 1 < self.n_gibbs_steps:
                        be.bernoulli_(gen, hn, Hs, U)
                if chains is not None:   # the fantasy particles keep sampled states
                    if samples:
                        chains[...] = vn             # vn is a sample already
                    else:
                        self._sample_from_mean_b(be, P, vn, chains, gen, Uv)
                self._aux_grad_b(be, P, V, H, aux, bs)   # before V becomes v'
                hn *= -1                    # H = [h+; -h-]: sums and the GEMM give + - -
                dc *= mu
                be.axpy_(dc, be.colsum(H), lr / bs)
                if sparse:   # Lee et al. 2008: pull the mean activation q to the target
                    q *= self.sparsity_decay
                    be.axpy_(q, hp.mean(0), 1.0 - self.sparsity_decay)
                    be.axpy_(dc, q - self.sparsity_target, -lr * self.sparsity_cost)
                db *= mu
                be.axpy_(db, self._visible_bias_grad_b(be, P, V, bs), lr / bs)
                self._visible_for_weight_grad_b(be, P, V)
                be.momentum_step_(P.W, dW, H, V, lr / bs, mu, lr * self.weight_decay,
                                  lr * self.weight_decay_l1)
                be.axpy_(P.b, db, 1.0)
                be.axpy_(P.c, dc, 1.0)
                self._aux_step_b(be, P, aux, mu, lr)

            if not be.all_finite(P.W, P.b, P.c) or not self._aux_finite(be, P, aux):
                self._restore(saved)
                raise self._diverged(epoch, "the weights became NaN or infinite")
            self.components_ = be.to_numpy(P.W).copy()
            self.intercept_visible_ = be.to_numpy(P.b).copy()
            self.intercept_hidden_ = be.to_numpy(P.c).copy()
            self._aux_store(be, P, aux)
            self.n_epochs_ += 1
            if not self._record_epoch(X[monitor], X_valid):
                self._restore(saved)
                self.n_epochs_ -= 1
                raise self._diverged(epoch, "the reconstructions overflowed")
            if stage is not None:
                _progress.report(stage, done + 1, n_epochs)

        self._opt_state = {
            "dW": be.to_numpy(dW).copy(), "db": be.to_numpy(db).copy(),
            "dc": be.to_numpy(dc).copy(), "q": be.to_numpy(q).copy(),
            "chains": be.to_numpy(chains).copy() if chains is not None else None}

    def _epoch_learning_rate(self, epoch):
        """Learning rate of epoch ``epoch`` (0-based, counted over fit and partial_fit).

        "constant": ``learning_rate``. "linear": ``learning_rate * (n_iter - epoch) /
        n_iter``, decaying to ``learning_rate / n_iter`` in the last epoch of ``fit`` and
        kept there by later ``partial_fit`` calls (SGD's noise is averaged out as the
        steps shrink; Hinton 2010, section 5).
        """
        if self.learning_rate_schedule == "constant" or self.n_iter == 0:
            return self.learning_rate
        return self.learning_rate * max(self.n_iter - epoch, 1) / self.n_iter

    def _snapshot(self):
        """The fitted parameters as they are (each epoch publishes fresh arrays)."""
        return {k: getattr(self, k) for k in ("components_", "intercept_visible_",
                                              "intercept_hidden_", "sigma_")
                if hasattr(self, k)}

    def _restore(self, saved):
        for k, v in saved.items():
            setattr(self, k, v)

    def _diverged(self, epoch, what):
        return TrainingDivergedError(
            f"{type(self).__name__} diverged in epoch {epoch + 1}: {what} "
            f"(learning_rate={self.learning_rate}). The parameters of the epoch before are "
            "kept; lower learning_rate or check the input scale (whitened data should have "
            "unit variance).")

    def _record_epoch(self, X_monitor, X_valid):
        """Append the epoch's monitoring values to ``history_``.

        ``reconstruction_error``: mean over up to 1,000 fixed training rows of the squared
        error, summed over visible units, of the mean-field reconstruction
        ``E[v | p(h | v)]``. ``free_energy_gap``: mean F(held-out rows) - mean F(as many
        training rows); a growing gap means over-fitting (Hinton 2010, section 6); NaN
        without held-out rows. ``mean_hidden_activation``: mean of ``p(h | v)``.
        Returns False (and records nothing) when the reconstruction error overflows.
        """
        p = self._mean_hiddens(X_monitor)
        with np.errstate(over="ignore", invalid="ignore"):
            err = float(((self._visible_mean(p) - X_monitor) ** 2).sum(axis=1).mean())
        if not np.isfinite(err):
            return False
        gap = float("nan")
        if X_valid is not None:
            m = min(len(X_valid), len(X_monitor))
            gap = float(self._free_energy(X_valid[:m]).mean()
                        - self._free_energy(X_monitor[:m]).mean())
        h = self.history_
        h["epoch"].append(self.n_epochs_)
        h["reconstruction_error"].append(err)
        h["free_energy_gap"].append(gap)
        h["mean_hidden_activation"].append(float(p.mean()))
        if self.verbose:
            _log.info("%s epoch %d: reconstruction error %.4f, free-energy gap %.4f",
                      type(self).__name__, self.n_epochs_, err, gap)
        return True

    # training state of learned parameters beyond W, b, c (Gaussian sigma); none here
    def _aux_begin(self, be):
        return None

    def _aux_grad_b(self, be, P, V, H, aux, bs):
        pass

    def _aux_step_b(self, be, P, aux, mu, lr):
        pass

    def _aux_finite(self, be, P, aux):
        return True

    def _aux_store(self, be, P, aux):
        pass

    def _negative_phase_samples(self):
        """Whether the negative-phase visible states are samples (else means)."""
        return self.visible_reconstruction == "sample"

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.transformer_tags.preserves_dtype = ["float64", "float32"]
        return tags
