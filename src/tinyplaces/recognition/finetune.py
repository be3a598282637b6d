"""Supervised fine-tuning of the DBN and the softmax together (the paper's future work).

The recognizer's deterministic path from whitened frames to probabilities is a
feed-forward network: each RBM's up-pass (its hidden input as the RBM writes it, then
the logistic function), the fixed feature standardisation and the softmax head::

    h_0 = v                                   whitened frames, (n, 768)
    h_l = sigmoid(hidden_input_l(h_{l-1}))    = sigmoid(c_l + W_l (h_{l-1} / sigma_l)), (n, n_l)
    f   = h_L, or [h_1, ..., h_L]             the DBN's features (its ``output``: "top"
                                              or "all", side by side), (n, d)
    s   = (f - mean) / scale                  the StandardScaler, fixed, (n, d)
    z   = s A^T + a                           the head's logits, (n, k) (one column for
                                              two rooms: the logits are then [0, z])
    loss = mean_i [logsumexp(z_i) - z_{i, y_i}] + ||A||^2 / (2 C n)

The penalty is the head's own (scikit-learn's ``LogisticRegression`` minimises
``||A||^2 / 2 + C sum_i log-loss_i``, the same objective divided by ``C n``); the DBN's
weights and hidden biases and the head's weights and intercept are trained by
back-propagation with Adam on mini-batches; sigma, the visible biases and the scaling
stay as they are (the up-pass does not depend on the visible biases). Training starts
from the generative DBN and the head fitted on its features, and stops early on frames
held out from training: the parameters of the epoch with the lowest held-out log-loss
are kept, the start (epoch 0) included, so fine-tuning never ends worse on them than it
began.

References
----------
G. E. Hinton, R. R. Salakhutdinov, "Reducing the dimensionality of data with neural
networks", Science 313, 2006 (fine-tuning a pretrained DBN by back-propagation).
D. P. Kingma, J. Ba, "Adam: a method for stochastic optimization", ICLR 2015.
Hasasneh, Frenoux & Tarroux, ICINCO 2012, section 6 (fine-tuning as future work).
"""

import copy

import numpy as np
from scipy.special import expit, logsumexp, softmax

from tinyplaces._progress import report
from tinyplaces.exceptions import InputError
from tinyplaces.rbm._backend import NumpyBackend
from tinyplaces.rbm._base import _make_rng, _Params

__all__ = ["DEFAULT_FINE_TUNE", "FineTuneNetwork", "fine_tune", "shifted_frames"]

# Adam's step size, mini-batch size, the most epochs and how many epochs without a better
# held-out log-loss end training. Chosen on the development world (simulated, seed 1) and
# the Places365 train/eval split, see DEVELOPERS.md ("Two settings and fine-tuning"): with
# the recommended alphabet (100 epochs) 1e-3 gained +3.4 points over the generative DBN on
# the development world (3e-4: +2.8, 1e-4: +1.5, both still improving at epoch 30) and
# +1.5 on the photographs (3e-4 and 1e-4: +1.0 and +1.2), keeping epochs 1-16.
# The frames shifted by up to 2 pixels (max_shift; benchmarks/study_finetune_shift.py, on
# the development split of the photographs' train/, DBN seeds 0 / 1 / 2): 35.5 / 35.5 /
# 33.5 % against 28.5 / 29.7 / 28.5 % without shifts (1 pixel: 31.3 / 30.9 / -, 3 pixels:
# - / 34.8 / -); on the development world 77.5 % against 78.1 % (1 pixel: 78.1 %).
DEFAULT_FINE_TUNE = {"learning_rate": 1e-3, "batch_size": 100, "max_epochs": 30,
                     "patience": 5, "max_shift": 2}

_ADAM_BETAS, _ADAM_EPS = (0.9, 0.999), 1e-8


class FineTuneNetwork:
    """The up-pass of a fitted DBN, the fixed standardisation and a softmax head as one
    differentiable function of its parameters.

    Parameters
    ----------
    dbn : fitted tinyplaces.DBN
        Its layers give the formulas (``_hidden_input``), sigma and the starting weights.
    scaler : fitted sklearn StandardScaler (``mean_``, ``scale_``)
    head : fitted sklearn LogisticRegression (``coef_`` (k, d), ``intercept_`` (k,);
        k = 1 for two rooms)
    C : float
        The head's inverse L2 penalty.
    dtype : numpy dtype, default=np.float32

    Attributes
    ----------
    params : list of ndarray
        ``[W_1, c_1, ..., W_L, c_L, A, a]``, trained in place.
    """

    def __init__(self, dbn, scaler, head, C, dtype=np.float32):
        self.layers = dbn.layers_
        self.all_layers = dbn.output == "all" and len(self.layers) > 1
        self.dtype = np.dtype(dtype)
        self.C = float(C)
        self.fixed = []   # per layer the _Params arrays that are not trained (b, sigma)
        self.params = []
        for rbm in self.layers:
            arrays = [None if a is None else np.array(a, dtype=self.dtype)
                      for a in rbm._param_arrays()]
            self.params += [arrays[0], arrays[2]]              # W (n_l, n_{l-1}), c (n_l,)
            self.fixed.append(arrays)
        self.mean = np.asarray(scaler.mean_, dtype=self.dtype)   # (d,)
        self.scale = np.asarray(scaler.scale_, dtype=self.dtype)  # (d,)
        self.params += [np.array(head.coef_, dtype=self.dtype),
                        np.array(head.intercept_, dtype=self.dtype)]

    def _layer_params(self, k, params):
        arrays = list(self.fixed[k])
        arrays[0], arrays[2] = params[2 * k], params[2 * k + 1]
        return _Params(*arrays)

    def forward(self, V, params=None):
        """Logits (n, k') and what the backward pass needs (the layers' inputs and
        outputs, the standardised features); ``V`` whitened frames (n, 768)."""
        params = self.params if params is None else params
        H, cache = V.astype(self.dtype, copy=False), []
        for k, rbm in enumerate(self.layers):
            P = self._layer_params(k, params)
            out = expit(rbm._hidden_input(H, P))                 # (n, n_l)
            cache.append((H, P, out))
            H = out
        if self.all_layers:
            H = np.hstack([out for _, _, out in cache])           # (n, n_1 + ... + n_L)
        S = (H - self.mean) / self.scale                          # (n, d)
        Z = S @ params[-2].T + params[-1]                         # (n, k')
        return Z, cache, S

    @staticmethod
    def full_logits(Z):
        """``[0, z]`` for the one logit of two rooms, else ``Z``; (n, k)."""
        return np.column_stack([np.zeros(len(Z), Z.dtype), Z[:, 0]]) if Z.shape[1] == 1 \
            else Z

    def log_loss(self, V, y):
        """``mean_i [logsumexp(z_i) - z_{i, y_i}]`` (no penalty); ``y`` class indices."""
        Z = self.full_logits(self.forward(V)[0]).astype(np.float64)
        return float(np.mean(logsumexp(Z, axis=1) - Z[np.arange(len(y)), y]))

    def loss_and_grad(self, V, y, n_total, params=None):
        """The loss of the module docstring on a batch and its gradient.

        Parameters
        ----------
        V : ndarray of shape (m, 768)
            Whitened frames of the batch.
        y : ndarray of int, shape (m,)
            Class indices into the head's classes.
        n_total : int
            ``n`` of the penalty ``||A||^2 / (2 C n)`` (the training frames): the
            batch's mean log-loss plus this is an unbiased estimate of the loss.
        params : list of ndarray, default=None (``self.params``)

        Returns
        -------
        loss : float
        grads : list of ndarray, shaped as ``params``
        """
        params = self.params if params is None else params
        Z, cache, S = self.forward(V, params)
        F = self.full_logits(Z)
        m = len(y)
        loss = float(np.mean(logsumexp(F, axis=1) - F[np.arange(m), y])
                     + np.sum(params[-2] ** 2) / (2 * self.C * n_total))
        G = softmax(F, axis=1)                                    # (m, k)
        G[np.arange(m), y] -= 1
        G /= m
        if Z.shape[1] == 1:
            G = G[:, 1:]                                          # d/dz of [0, z]
        A = params[-2]
        grads = [None] * len(params)
        grads[-2] = G.T @ S + A / (self.C * n_total)              # (k', d)
        grads[-1] = G.sum(axis=0)                                 # (k',)
        D = (G @ A) / self.scale                                  # dloss/df, (m, d)
        direct = None   # with all layers' features: dloss/dh_l through the head, per layer
        if self.all_layers:
            direct = np.split(D, np.cumsum([c[2].shape[1] for c in cache])[:-1], axis=1)
            D = direct[-1]                                        # dloss/dh_L
        for k in range(len(self.layers) - 1, -1, -1):
            H_in, P, out = cache[k]
            D = D * out * (1 - out)                               # dloss/d(hidden input)
            Vp = H_in.copy()
            # -d(hidden input)/dW = delta (v / sigma)^T: the RBM's own weight-gradient form
            self.layers[k]._visible_for_weight_grad_b(NumpyBackend(Vp.dtype), P, Vp)
            grads[2 * k] = D.T @ Vp                               # (n_l, n_{l-1})
            grads[2 * k + 1] = D.sum(axis=0)                      # (n_l,)
            if k:
                D = D @ P.W                                       # dloss/dh_{l-1}
                if P.inv_sigma is not None:
                    D = D * P.inv_sigma
                if direct is not None:
                    D = D + direct[k - 1]                         # h_{l-1} feeds the head too
        return loss, grads

    def write_back(self, dbn, head):
        """Copy the trained parameters into ``dbn``'s layers and ``head`` (in their
        dtypes), so that everything that reads them works unchanged."""
        for k, rbm in enumerate(dbn.layers_):
            rbm.components_ = self.params[2 * k].astype(rbm.components_.dtype)
            rbm.intercept_hidden_ = self.params[2 * k + 1].astype(
                rbm.intercept_hidden_.dtype)
        head.coef_ = self.params[-2].astype(head.coef_.dtype)
        head.intercept_ = self.params[-1].astype(head.intercept_.dtype)


def shifted_frames(T, rng, max_shift, shape=(24, 32)):
    """Each tiny image of ``T`` (m, 768) shifted by its own random whole-pixel offset
    (dy, dx), each uniform in ``[-max_shift, max_shift]``, the border repeated (as
    :class:`~tinyplaces.recognition.cnn.TinyCNN` shifts its training images); (m, 768)."""
    m, (h, w), s = len(T), shape, max_shift
    padded = np.pad(T.reshape(m, h, w), ((0, 0), (s, s), (s, s)), mode="edge")
    dy, dx = rng.integers(-s, s + 1, size=(2, m))
    rows = np.arange(h)[None, :] + (s + dy)[:, None]                # (m, h)
    cols = np.arange(w)[None, :] + (s + dx)[:, None]                # (m, w)
    return padded[np.arange(m)[:, None, None], rows[:, :, None], cols[:, None, :]] \
        .reshape(m, h * w)


def fine_tune(dbn, scaler, head, V, y, held, *, C, learning_rate=1e-3, batch_size=100,
              max_epochs=30, patience=5, max_shift=0, frames=None, whiten=None,
              random_state=None):
    """Fine-tune ``dbn`` and ``head`` by back-propagation, with early stopping.

    Parameters
    ----------
    dbn : fitted tinyplaces.DBN
        The generative DBN; left unchanged (a tuned copy is returned).
    scaler : fitted StandardScaler of the DBN's features (fixed)
    head : LogisticRegression fitted on the standardised features of the kept frames
        (left unchanged; a tuned copy is returned).
    V : ndarray of shape (n, 768)
        Whitened training frames, in time order.
    y : ndarray of shape (n,)
        Their room labels (each in ``head.classes_``).
    held : ndarray of bool, shape (n,)
        Frames held out of training, on which the stopping epoch is chosen (e.g.
        :func:`~tinyplaces.recognition.calibration.held_out_blocks`).
    C : float
        The head's inverse L2 penalty.
    learning_rate, batch_size, max_epochs, patience
        Adam's step size, the mini-batch size, the most epochs, and how many epochs in a
        row without a lower held-out log-loss stop training.
    max_shift : int, default=0
        Train on each batch's frames shifted by random whole pixels, up to this many
        each way (:func:`shifted_frames`, drawn anew each epoch), whitened by
        ``whiten``; the held-out frames stay as they are. 0: the frames ``V``.
    frames : ndarray of shape (n, 768), default=None
        The tiny images of ``V``'s rows (needed with ``max_shift``).
    whiten : callable, default=None
        Tiny images (m, 768) -> whitened frames (m, 768), as ``V`` was made (needed
        with ``max_shift``).
    random_state : int, Generator, RandomState or None
        Seeds the order of the mini-batches and the shifts.

    Returns
    -------
    dbn, head : the tuned copies
    history : dict
        ``held_out_log_loss`` per epoch (epoch 0: before training), ``train_loss`` per
        epoch (mean batch loss; None at epoch 0) and ``best_epoch``.
    """
    held = np.asarray(held, dtype=bool)
    y_idx = np.searchsorted(head.classes_, y)
    if not np.array_equal(head.classes_[np.minimum(y_idx, len(head.classes_) - 1)], y):
        raise InputError("fine_tune: every label must be one of the head's classes.")
    train = np.flatnonzero(~held)
    if not held.any() or not len(train):
        raise InputError(f"fine_tune needs frames to train on and frames held out to stop "
                         f"on; got {len(train)} and {int(held.sum())}.")
    if isinstance(max_shift, bool) or not isinstance(max_shift, (int, np.integer)) \
            or max_shift < 0:
        raise InputError(f"fine_tune: max_shift must be a whole number of pixels >= 0; "
                         f"got {max_shift!r}.")
    if max_shift and (frames is None or whiten is None or len(frames) != len(held)):
        raise InputError("fine_tune: max_shift needs the frames' tiny images (frames, one "
                         "per row of V) and the whitening (whiten).")
    net = FineTuneNetwork(dbn, scaler, head, C, dtype=dbn.layers_[0].components_.dtype)
    V = np.asarray(V, dtype=net.dtype)
    V_held, y_held = V[held], y_idx[held]
    rng = _make_rng(random_state)
    m1 = [np.zeros_like(p) for p in net.params]
    m2 = [np.zeros_like(p) for p in net.params]
    (b1, b2), step = _ADAM_BETAS, 0
    best = (net.log_loss(V_held, y_held), 0, [p.copy() for p in net.params])
    history = {"held_out_log_loss": [best[0]], "train_loss": [None]}
    stage = "fine-tuning the DBN and the softmax"
    report(stage, 0, max_epochs)
    for epoch in range(1, max_epochs + 1):
        order = rng.permutation(train)
        losses = []
        for start in range(0, len(order), batch_size):
            rows = order[start:start + batch_size]
            Vb = (np.asarray(whiten(shifted_frames(frames[rows], rng, max_shift)),
                             dtype=net.dtype) if max_shift else V[rows])
            loss, grads = net.loss_and_grad(Vb, y_idx[rows], len(train))
            losses.append(loss * len(rows))
            step += 1
            lr = learning_rate * np.sqrt(1 - b2 ** step) / (1 - b1 ** step)
            for p, g, a, s in zip(net.params, grads, m1, m2, strict=True):
                a *= b1
                a += (1 - b1) * g
                s *= b2
                s += (1 - b2) * g * g
                p -= (lr * a / (np.sqrt(s) + _ADAM_EPS)).astype(p.dtype, copy=False)
        history["train_loss"].append(float(np.sum(losses) / len(train)))
        held_loss = net.log_loss(V_held, y_held)
        history["held_out_log_loss"].append(held_loss)
        report(stage, epoch, max_epochs)
        if held_loss < best[0]:
            best = (held_loss, epoch, [p.copy() for p in net.params])
        elif epoch - best[1] >= patience:
            break
    net.params = best[2]
    history["best_epoch"] = best[1]
    tuned_dbn, tuned_head = copy.deepcopy(dbn), copy.deepcopy(head)
    net.write_back(tuned_dbn, tuned_head)
    return tuned_dbn, tuned_head, history
