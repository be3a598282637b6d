"""TinyCNN: a small convolutional network on tiny images, as a scikit-learn classifier.

The network (PyTorch; the ``torch`` extra)::

    tiny images (n, 24, 32) in [0, 1]
      -> input normalisation: each image minus its mean, over its std ("image"),
         or the training pixels' mean and std ("dataset")          (n, 1, 24, 32)
      -> stage 1: block of channels[0], then 2x2 max-pooling        (n, 32, 12, 16)
      -> stage 2: block of channels[1], then 2x2 max-pooling        (n, 64, 6, 8)
      -> stage 3: block of channels[2], then 2x2 max-pooling        (n, 128, 3, 4)
      -> global average pooling -> dropout -> linear                 (n, n_classes) logits
      -> softmax                                                     (n, n_classes)

A block is ``conv 3x3 -> batch norm -> ReLU`` (``block="plain"``), or a residual block
``conv 3x3 -> BN -> ReLU -> conv 3x3 -> BN``, added to a ``conv 1x1 -> BN`` projection of
its input, then ReLU (``block="residual"``, He et al. 2016).

Training: AdamW (weight decay on the convolution and linear weights only, not on batch
norm's scales and offsets nor on biases), one-cycle learning rate (linear warm-up over the
first 15 % of the steps, then cosine annealing to zero), cross-entropy with label
smoothing, mini-batches drawn without replacement each epoch. Augmentation of the
training images: horizontal flips, random shifts of up to ``shift`` pixels (the border
pixels repeated), brightness and contrast jitter. Early stopping: a time-contiguous
held-out part of the training frames (see :func:`held_out_rows`) is scored after each
epoch; training stops after ``n_iter_no_change`` epochs without a better held-out
accuracy, and the weights of the best epoch are kept.

One forward pass (:func:`_forward`) serves training and inference alike; the fitted weights
are kept as NumPy arrays (``weights_``), so that :func:`tinyplaces.save` stores them in
safetensors with no pickle and a loaded model needs torch only to run the forward pass.

References
----------
K. He, X. Zhang, S. Ren, J. Sun, "Deep residual learning for image recognition", CVPR 2016.
S. Ioffe, C. Szegedy, "Batch normalization", ICML 2015.
I. Loshchilov, F. Hutter, "Decoupled weight decay regularization" (AdamW), ICLR 2019.
L. N. Smith, N. Topin, "Super-convergence" (the one-cycle schedule), 2018.
C. Szegedy et al., "Rethinking the inception architecture" (label smoothing), CVPR 2016.
"""

import contextlib
import time
from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted

from tinyplaces._validation import Interval, StrOptions, validate_parameter_constraints
from tinyplaces.exceptions import InputError
from tinyplaces.rbm._backend import warn_if_emulated_bfloat16

__all__ = ["TinyCNN", "held_out_rows"]

TINY_SHAPE = (24, 32)   # (height, width) of a tiny image
_BN_EPS = 1e-5
_BN_MOMENTUM = 0.1
_WARMUP = 0.15          # fraction of the steps of the one-cycle warm-up
_IMAGE_EPS = 1e-2       # std floor of the per-image normalisation (a flat grey frame)
_PREDICT_BATCH = 1024


def import_torch():
    """``torch``, or a one-line :class:`InputError` naming the extra to install."""
    try:
        import torch
    except ImportError:
        raise InputError("The CNN recognizer needs PyTorch: pip install 'tinyplaces[torch]'"
                         ) from None
    return torch


def held_out_rows(y, lengths=None, fraction=0.1):
    """Rows held out for early stopping: the last ``fraction`` of each room's frames in
    each sequence, in time order.

    Adjacent frames of a robot's run are near-duplicates, so a random split would score
    the network on copies of its training frames. Each room's held-out frames are the end
    of its last visit in that sequence: contiguous in time, touching the training part
    only at one frame, and every room of a sequence is represented. Sequences of one frame
    (unordered images, such as an image folder's) are pooled into one group, in the order
    given, so that there it is a fixed part: the last ``fraction`` of each room's images.
    A room with a single frame in a group keeps it for training.

    Parameters
    ----------
    y : array-like of shape (n,)
        Room labels, in time order within each sequence.
    lengths : array-like of int or None, default=None
        Sequence lengths (hmmlearn's); None: one sequence.
    fraction : float in [0, 1), default=0.1

    Returns
    -------
    ndarray of int, sorted
        Row indices of the held-out frames.
    """
    from tinyplaces.recognition.temporal import check_lengths

    y = np.asarray(y)
    lengths = check_lengths(lengths, len(y)) if len(y) else np.zeros(0, dtype=int)
    starts = np.r_[0, np.cumsum(lengths)[:-1]].astype(int)
    groups = [np.arange(s, s + n) for s, n in zip(starts, lengths, strict=True) if n > 1]
    single = np.concatenate([np.arange(s, s + 1) for s, n in zip(starts, lengths, strict=True)
                             if n == 1] or [np.zeros(0, dtype=int)])
    if len(single):
        groups.append(single)
    out = []
    for rows in groups:
        for room in np.unique(y[rows]):
            mine = rows[y[rows] == room]
            k = int(round(fraction * len(mine)))
            if 0 < k < len(mine):
                out.append(mine[-k:])
    return np.sort(np.concatenate(out)) if out else np.zeros(0, dtype=np.intp)


# -- the network, written once for training and inference -----------------------------------

def _param_names(channels, block):
    """Names of the weights, in a fixed order: ``(trainable, decayed, buffers)``."""
    trainable, decayed, buffers = [], [], []
    convs = ("conv0",) if block == "plain" else ("conv0", "conv1", "proj")
    for s in range(len(channels)):
        for c in convs:
            bn = f"s{s}.{c}.bn"
            trainable += [f"s{s}.{c}.weight", f"{bn}.weight", f"{bn}.bias"]
            decayed.append(f"s{s}.{c}.weight")
            buffers += [f"{bn}.running_mean", f"{bn}.running_var"]
    trainable += ["fc.weight", "fc.bias"]
    decayed.append("fc.weight")
    return trainable, decayed, buffers


def _init_weights(torch, channels, block, n_classes, generator):
    """He-normal convolutions (fan-out, as torchvision's ResNet), unit BN scales, a linear
    layer uniform in +-1/sqrt(fan-in) (torch's default); the last BN of each residual branch
    starts at zero scale so that each block starts as its shortcut (Goyal et al., 2017)."""
    W = {}

    def conv(name, c_out, c_in, k):
        std = np.sqrt(2.0 / (c_out * k * k))
        W[f"{name}.weight"] = torch.randn(c_out, c_in, k, k, generator=generator) * std
        W[f"{name}.bn.weight"] = torch.ones(c_out)
        W[f"{name}.bn.bias"] = torch.zeros(c_out)
        W[f"{name}.bn.running_mean"] = torch.zeros(c_out)
        W[f"{name}.bn.running_var"] = torch.ones(c_out)

    c_in = 1
    for s, c in enumerate(channels):
        conv(f"s{s}.conv0", c, c_in, 3)
        if block == "residual":
            conv(f"s{s}.conv1", c, c, 3)
            W[f"s{s}.conv1.bn.weight"].zero_()
            conv(f"s{s}.proj", c, c_in, 1)
        c_in = c
    bound = 1.0 / np.sqrt(c_in)
    W["fc.weight"] = (torch.rand(n_classes, c_in, generator=generator) * 2 - 1) * bound
    W["fc.bias"] = (torch.rand(n_classes, generator=generator) * 2 - 1) * bound
    return W


def _normalise(torch, x, mode, mean, scale):
    """(b, 24, 32) in [0, 1] -> (b, 1, 24, 32) network input."""
    if mode == "image":
        m = x.mean(dim=(1, 2), keepdim=True)
        s = x.std(dim=(1, 2), keepdim=True).clamp_min(_IMAGE_EPS)
        x = (x - m) / s
    else:
        x = (x - mean) / scale
    return x.unsqueeze(1)


def _forward(torch, W, x, block, training=False, dropout=0.0, generator=None):
    """Logits of the network for normalised inputs ``x`` (b, 1, 24, 32) -> (b, n_classes).

    ``training``: batch norm uses (and updates) the batch statistics, and dropout is drawn
    from ``generator``; otherwise batch norm uses the running statistics."""
    F = torch.nn.functional

    def conv_bn(name, h, relu=True):
        k = W[f"{name}.weight"].shape[-1]
        h = F.conv2d(h, W[f"{name}.weight"], padding=k // 2)
        h = F.batch_norm(h, W[f"{name}.bn.running_mean"], W[f"{name}.bn.running_var"],
                         W[f"{name}.bn.weight"], W[f"{name}.bn.bias"], training=training,
                         momentum=_BN_MOMENTUM, eps=_BN_EPS)
        return F.relu(h) if relu else h

    h = x
    s = 0
    while f"s{s}.conv0.weight" in W:
        if block == "plain":
            h = conv_bn(f"s{s}.conv0", h)
        else:
            branch = conv_bn(f"s{s}.conv1", conv_bn(f"s{s}.conv0", h), relu=False)
            h = F.relu(branch + conv_bn(f"s{s}.proj", h, relu=False))
        h = F.max_pool2d(h, 2)                       # (b, c, H/2, W/2)
        s += 1
    h = h.mean(dim=(2, 3))                           # (b, c) global average pooling
    if training and dropout > 0:
        keep = torch.rand(h.shape, generator=generator) >= dropout
        h = h * keep / (1.0 - dropout)
    return F.linear(h, W["fc.weight"], W["fc.bias"])


def _augment(torch, x, generator, flip, shift, brightness, contrast):
    """Random copies of raw tiny images ``x`` (b, 24, 32) in [0, 1]: mirrored left-right
    with probability 1/2, shifted by up to ``shift`` pixels each way (the border repeated),
    contrast scaled by ``1 + U(-contrast, contrast)`` about the image mean and brightness
    moved by ``U(-brightness, brightness)``."""
    b, H, Wd = x.shape
    if flip:
        mirror = torch.rand(b, generator=generator) < 0.5
        x = torch.where(mirror[:, None, None], x.flip(2), x)
    if shift > 0:
        d = torch.randint(-shift, shift + 1, (2, b), generator=generator)
        rows = (torch.arange(H)[None, :] + d[0][:, None]).clamp(0, H - 1)   # (b, H)
        cols = (torch.arange(Wd)[None, :] + d[1][:, None]).clamp(0, Wd - 1)  # (b, W)
        x = x[torch.arange(b)[:, None, None], rows[:, :, None], cols[:, None, :]]
    if contrast > 0:
        c = 1 + (torch.rand(b, 1, 1, generator=generator) * 2 - 1) * contrast
        m = x.mean(dim=(1, 2), keepdim=True)
        x = (x - m) * c + m
    if brightness > 0:
        x = x + (torch.rand(b, 1, 1, generator=generator) * 2 - 1) * brightness
    return x


def _one_cycle(step, total):
    """Learning-rate factor at ``step`` of ``total``: linear warm-up, then cosine to 0."""
    warm = max(1, int(_WARMUP * total))
    if step < warm:
        return (step + 1) / warm
    return 0.5 * (1 + np.cos(np.pi * (step - warm) / max(1, total - warm)))


@contextlib.contextmanager
def _torch_threads(torch, n):
    """Run with ``n`` intra-op threads (None: torch's setting), restoring it afterwards."""
    if n is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(before)


class TinyCNN(ClassifierMixin, BaseEstimator):
    """A small convolutional network on 32x24 gray tiny images (PyTorch).

    Parameters
    ----------
    channels : tuple of int, default=(32, 64, 128)
        Channels of each stage; each stage ends with 2x2 max-pooling, so at most 3 stages
        fit a 24x32 image (24 -> 12 -> 6 -> 3).
    block : {"plain", "residual"}, default="plain"
        ``"plain"``: one conv 3x3 -> BN -> ReLU per stage; ``"residual"``: two, with a
        1x1 projection shortcut (about three times the work of ``"plain"``).
    dropout : float in [0, 1), default=0.3
        Dropout rate before the linear layer.
    n_epochs : int, default=30
        Most epochs (the one-cycle schedule spans them all).
    batch_size : int, default=128
    learning_rate : float, default=0.003
        Peak learning rate of AdamW.
    weight_decay : float, default=0.05
        AdamW's decoupled weight decay (convolution and linear weights only).
    label_smoothing : float in [0, 1), default=0.1
    input_normalization : {"image", "dataset"}, default="image"
        ``"image"``: each image standardised by its own mean and std (brightness and
        contrast of the whole frame do not reach the network, so ``brightness`` and
        ``contrast`` jitter change nothing); ``"dataset"``: by the training pixels' mean
        and std.
    flip : bool, default=True
        Mirror training images left-right at random (a room mirrored is still that room).
    shift : int, default=2
        Shift training images by up to this many pixels each way.
    brightness, contrast : float, default=0.0
        Jitter of the training images (see ``input_normalization``).
    flip_test : bool, default=True
        Average the probabilities of each image and its mirror image at prediction.
    validation_fraction : float in [0, 1), default=0.1
        Part of the training frames held out for early stopping (:func:`held_out_rows`);
        0: none held out, every epoch is run and the last weights are kept.
    n_iter_no_change : int, default=8
        Epochs without a better held-out accuracy before training stops.
    n_members : int, default=1
        Networks trained (each from its own seed, drawn from ``random_state``, on the same
        frames and held-out part) whose probabilities are averaged: an ensemble, costing
        ``n_members`` times the training and the prediction.
    training_precision : {"float32", "bfloat16"}, default="float32"
        ``"bfloat16"``: the training passes run under ``torch.autocast`` in bfloat16 (the
        weights, their updates and the batch-norm statistics stay float32); about 1.4x
        (plain) to 2.3x (residual) faster on a CPU with AMX (measured here on a Xeon of
        that kind), slower on one without native bfloat16. Prediction is float32.
    device : str, default="cpu"
        torch device of training and prediction (e.g. ``"cuda"``).
    n_threads : int or None, default=None
        torch intra-op threads while fitting and predicting (restored afterwards); None
        leaves torch's setting.
    random_state : int, RandomState instance or None, default=None
        Seeds the weights, the mini-batches, the augmentation and dropout.
    verbose : int, default=0
        1: one log line (``logging``, logger ``tinyplaces``) per epoch.

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
    weights_ : list of dict of str -> ndarray (float32)
        Every weight and batch-norm statistic of each member's network, by name.
    input_mean_, input_scale_ : float
        Training pixels' mean and std (used with ``input_normalization="dataset"``).
    n_iter_ : int
        Epochs run, all members together (scikit-learn's name, as in its
        ``MLPClassifier``).
    best_epoch_ : list of int
        Per member, the epoch (1-based) whose weights were kept.
    loss_curve_ : list of list of float
        Per member, the mean training loss of each epoch.
    validation_scores_ : list of list of float
        Per member, the held-out accuracy after each epoch (empty without a held-out
        part).
    n_validation_ : int
        Frames held out.
    fit_time_ : float
        Seconds spent in :meth:`fit`.

    Notes
    -----
    Deterministic on CPU for a given ``random_state``, torch version and thread count:
    every random draw comes from one ``torch.Generator`` seeded from ``random_state``. On
    a GPU, cuDNN's convolutions are not bitwise reproducible.

    Examples
    --------
    >>> import numpy as np
    >>> from tinyplaces.recognition.cnn import TinyCNN
    >>> rng = np.random.default_rng(0)
    >>> X = rng.random((60, 24, 32), dtype=np.float32)
    >>> y = np.repeat(["CR", "KT"], 30)
    >>> X[y == "KT", :, :16] *= 0.3
    >>> cnn = TinyCNN(channels=(8, 16), n_epochs=5, random_state=0).fit(X, y)
    >>> cnn.predict_proba(X[:2]).shape
    (2, 2)
    """

    _parameter_constraints = {
        "channels": ["array-like"],
        "block": [StrOptions({"plain", "residual"})],
        "dropout": [Interval(Real, 0, 1, closed="left")],
        "n_epochs": [Interval(Integral, 1, None, closed="left")],
        "batch_size": [Interval(Integral, 1, None, closed="left")],
        "learning_rate": [Interval(Real, 0, None, closed="neither")],
        "weight_decay": [Interval(Real, 0, None, closed="left")],
        "label_smoothing": [Interval(Real, 0, 1, closed="left")],
        "input_normalization": [StrOptions({"image", "dataset"})],
        "flip": ["boolean"],
        "shift": [Interval(Integral, 0, 8, closed="both")],
        "brightness": [Interval(Real, 0, None, closed="left")],
        "contrast": [Interval(Real, 0, 1, closed="left")],
        "flip_test": ["boolean"],
        "validation_fraction": [Interval(Real, 0, 1, closed="left")],
        "n_iter_no_change": [Interval(Integral, 1, None, closed="left")],
        "n_members": [Interval(Integral, 1, None, closed="left")],
        "training_precision": [StrOptions({"float32", "bfloat16"})],
        "device": [str],
        "n_threads": [Interval(Integral, 1, None, closed="left"), None],
        "random_state": ["random_state"],
        "verbose": ["verbose"],
    }

    def __init__(self, channels=(32, 64, 128), block="plain", dropout=0.3, n_epochs=30,
                 batch_size=128, learning_rate=0.003, weight_decay=0.05, label_smoothing=0.1,
                 input_normalization="image", flip=True, shift=2, brightness=0.0,
                 contrast=0.0, flip_test=True, validation_fraction=0.1, n_iter_no_change=8,
                 n_members=1,
                 training_precision="float32", device="cpu", n_threads=None,
                 random_state=None, verbose=0):
        self.channels = channels
        self.block = block
        self.dropout = dropout
        self.n_epochs = n_epochs
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.weight_decay = weight_decay
        self.label_smoothing = label_smoothing
        self.input_normalization = input_normalization
        self.flip = flip
        self.shift = shift
        self.brightness = brightness
        self.contrast = contrast
        self.flip_test = flip_test
        self.validation_fraction = validation_fraction
        self.n_iter_no_change = n_iter_no_change
        self.n_members = n_members
        self.training_precision = training_precision
        self.device = device
        self.n_threads = n_threads
        self.random_state = random_state
        self.verbose = verbose

    # -- checks ----------------------------------------------------------------------------

    def _validate(self):
        validate_parameter_constraints(self._parameter_constraints, self.get_params(),
                                       caller_name=type(self).__name__)
        channels = tuple(self.channels)
        if not 1 <= len(channels) <= 3 or not all(
                isinstance(c, Integral) and c >= 1 for c in channels):
            raise InputError(f"The 'channels' parameter of TinyCNN must be 1 to 3 positive "
                             f"integers (one stage each; a 24x32 image halves 3 times at "
                             f"most). Got {self.channels!r} instead.")
        return tuple(int(c) for c in channels)

    def _device(self, torch):
        device = torch.device(self.device)
        if device.type == "cuda" and not torch.cuda.is_available():
            raise InputError(f"device={self.device!r} was asked for, but torch finds no CUDA "
                             "device.")
        return device

    @staticmethod
    def _images(X):
        """Tiny images as (n, 24, 32) float32 in [0, 1] (from (n, 24, 32) or (n, 768),
        float in [0, 1] or uint8)."""
        X = np.asarray(X)
        if X.dtype == np.uint8:
            X = X.astype(np.float32) / np.float32(255)
        if X.ndim == 2 and X.shape[1] == TINY_SHAPE[0] * TINY_SHAPE[1]:
            X = X.reshape(len(X), *TINY_SHAPE)
        if X.ndim != 3 or X.shape[1:] != TINY_SHAPE or X.dtype.kind != "f":
            raise InputError(f"TinyCNN takes tiny images of shape (n, 24, 32) or (n, 768), "
                             f"float in [0, 1] or uint8; got an array of shape {X.shape} and "
                             f"dtype {X.dtype}.")
        return np.ascontiguousarray(X, dtype=np.float32)

    # -- fitting ---------------------------------------------------------------------------

    def fit(self, X, y, lengths=None):
        """Train the network on tiny images.

        Parameters
        ----------
        X : ndarray of shape (n, 24, 32) or (n, 768)
            Tiny images, float in [0, 1] (or uint8), in time order within each sequence.
        y : array-like of shape (n,)
            Room labels.
        lengths : array-like of int, default=None
            Sequence lengths, for the time-contiguous held-out part (:func:`held_out_rows`);
            None: one sequence.

        Returns
        -------
        self : TinyCNN
        """
        import logging

        t_start = time.perf_counter()
        channels = self._validate()
        torch = import_torch()
        X = self._images(X)
        y = np.asarray(y)
        if y.shape != (len(X),):
            raise InputError(f"y must hold one label per image: got {y.size} labels for "
                             f"{len(X)} images.")
        self.classes_, codes = np.unique(y, return_inverse=True)
        if len(self.classes_) < 2:
            raise InputError(f"TinyCNN needs at least 2 rooms to learn; y holds only "
                             f"{self.classes_.tolist()}.")
        held = (held_out_rows(y, lengths, self.validation_fraction)
                if self.validation_fraction > 0 else np.zeros(0, dtype=np.intp))
        train = np.setdiff1d(np.arange(len(X)), held)
        self.input_mean_ = float(X[train].mean())
        self.input_scale_ = float(max(X[train].std(), _IMAGE_EPS))
        log = logging.getLogger("tinyplaces")
        device = self._device(torch)
        if self.training_precision == "bfloat16":
            warn_if_emulated_bfloat16(torch, device)
        seeds = check_random_state(self.random_state).randint(
            np.iinfo(np.int32).max, size=self.n_members)
        with _torch_threads(torch, self.n_threads):
            members = [self._fit_member(torch, X, codes, train, held, int(seed), channels,
                                        device, log, k) for k, seed in enumerate(seeds)]
        self.weights_ = [m["weights"] for m in members]
        self.n_iter_ = int(sum(m["n_iter"] for m in members))
        self.best_epoch_ = [m["best_epoch"] for m in members]
        self.loss_curve_ = [m["loss_curve"] for m in members]
        self.validation_scores_ = [m["validation_scores"] for m in members]
        self.n_validation_ = int(len(held))
        self._torch_weights = None
        self._weights(torch, device)  # made here, so that predicting changes nothing
        self.fit_time_ = time.perf_counter() - t_start
        return self

    def _fit_member(self, torch, X, codes, train, held, seed, channels, device, log, k):
        """Train one network (member ``k``) from ``seed``; its weights as NumPy arrays, of
        the epoch with the best held-out accuracy."""
        from tinyplaces._progress import report

        g = torch.Generator().manual_seed(seed)   # every draw of this member comes from g
        W = _init_weights(torch, channels, self.block, len(self.classes_), g)
        W = {k_: v.to(device) for k_, v in W.items()}
        trainable, decayed, _ = _param_names(channels, self.block)
        for name in trainable:
            W[name].requires_grad_(True)
        opt = torch.optim.AdamW(
            [{"params": [W[n] for n in trainable if n in decayed],
              "weight_decay": self.weight_decay},
             {"params": [W[n] for n in trainable if n not in decayed],
              "weight_decay": 0.0}], lr=self.learning_rate)
        Xt = torch.from_numpy(X[train])                        # (n_train, 24, 32)
        yt = torch.from_numpy(codes[train].astype(np.int64))
        n = len(train)
        total = max(1, -(-n // self.batch_size)) * self.n_epochs
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: _one_cycle(s, total))
        loss_curve, scores = [], []
        best, best_W, best_epoch, stale = -np.inf, None, 0, 0
        stage = ("training the CNN" if self.n_members == 1
                 else f"training the CNN, member {k + 1} of {self.n_members}")
        for epoch in range(1, self.n_epochs + 1):
            order = torch.randperm(n, generator=g)
            losses = []
            for i in range(0, n, self.batch_size):
                rows = order[i:i + self.batch_size]
                if len(rows) < 2 and n >= 2:  # batch norm needs two images
                    continue
                xb = _augment(torch, Xt[rows], g, self.flip, self.shift, self.brightness,
                              self.contrast)
                xb = _normalise(torch, xb, self.input_normalization, self.input_mean_,
                                self.input_scale_).to(device)
                with torch.autocast(device.type, dtype=torch.bfloat16,
                                    enabled=self.training_precision == "bfloat16"):
                    logits = _forward(torch, W, xb, self.block, training=True,
                                      dropout=self.dropout, generator=g)
                loss = torch.nn.functional.cross_entropy(
                    logits.float(), yt[rows].to(device), label_smoothing=self.label_smoothing)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                sched.step()
                losses.append(float(loss.detach()))
            loss_curve.append(float(np.mean(losses)) if losses else float("nan"))
            if not np.isfinite(loss_curve[-1]):
                raise FloatingPointError(
                    f"TinyCNN's training loss became {loss_curve[-1]} at epoch {epoch}: "
                    f"lower learning_rate (now {self.learning_rate}).")
            if len(held):
                current = {name: v.detach() for name, v in W.items()}
                P = self._proba(torch, X[held], [current])
                scores.append(float(np.mean(P.argmax(axis=1) == codes[held])))
                if scores[-1] > best:
                    best, best_epoch, stale = scores[-1], epoch, 0
                    best_W = {name: v.clone() for name, v in current.items()}
                else:
                    stale += 1
            report(stage, epoch, self.n_epochs)
            if self.verbose:
                log.info("TinyCNN %s epoch %d: loss %.4f%s", f"member {k + 1}", epoch,
                         loss_curve[-1], f", held-out accuracy {scores[-1]:.3f}"
                         if len(held) else "")
            if len(held) and stale >= self.n_iter_no_change:
                break
        if best_W is None:
            best_W, best_epoch = {name: v.detach() for name, v in W.items()}, epoch
        return {"weights": {name: v.cpu().numpy().astype(np.float32)
                            for name, v in best_W.items()},
                "n_iter": epoch, "best_epoch": best_epoch, "loss_curve": loss_curve,
                "validation_scores": scores}

    # -- inference -------------------------------------------------------------------------

    def _weights(self, torch, device):
        """``weights_`` (one dict a member) as torch tensors on ``device``, converted once."""
        W = self.weights_
        cache = getattr(self, "_torch_weights", None)
        if cache is None or cache[0] is not W or cache[1] != device:
            cache = (W, device, [{k: torch.from_numpy(np.asarray(v, dtype=np.float32)).to(
                device) for k, v in member.items()} for member in W])
            self._torch_weights = cache
        return cache[2]

    def _proba(self, torch, X, members=None):
        """Softmax probabilities (n, n_classes) of images (n, 24, 32), averaged over the
        members (``members``: lists of weight tensors; None: the fitted ones) and over
        each image and its mirror image when ``flip_test``."""
        device = self._device(torch)
        members = self._weights(torch, device) if members is None else members
        out = []
        with torch.inference_mode():
            for i in range(0, len(X), _PREDICT_BATCH):
                x = _normalise(torch, torch.from_numpy(X[i:i + _PREDICT_BATCH]),
                               self.input_normalization, self.input_mean_,
                               self.input_scale_).to(device)
                views = (x, x.flip(3)) if self.flip_test else (x,)
                p = sum(torch.softmax(_forward(torch, W, v, self.block), dim=1)
                        for W in members for v in views) / (len(members) * len(views))
                out.append(p.cpu().numpy())
        return np.concatenate(out) if out else np.zeros((0, len(self.classes_)), np.float32)

    def predict_proba(self, X):
        """Room probabilities, columns in the order of ``classes_``.

        Parameters
        ----------
        X : ndarray of shape (n, 24, 32) or (n, 768)
            Tiny images, float in [0, 1] (or uint8).

        Returns
        -------
        ndarray of shape (n, n_classes), float32
        """
        check_is_fitted(self, "weights_")
        torch = import_torch()
        X = self._images(X)
        with _torch_threads(torch, self.n_threads):
            return self._proba(torch, X)

    def decision_function(self, X):
        """Log-probabilities (n, n_classes): the logits up to a constant per image (the
        log of the mirror-averaged probabilities when ``flip_test``)."""
        with np.errstate(divide="ignore"):
            return np.log(self.predict_proba(X))

    def predict(self, X):
        """Most probable room of each image, (n,)."""
        return self.classes_[self.predict_proba(X).argmax(axis=1)]

    def __sklearn_is_fitted__(self):
        return hasattr(self, "weights_")
