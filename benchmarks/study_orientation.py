"""Which orientation statistic catches upside-down frames? (issue 11, upside-down)

On the development world (the simulated world of seed 1, never the default seed-0 world
the README reports), for the protocol's alphabet of each settings (``paper``: what
``tinyplaces reproduce`` trains, ``recognizer.PAPER`` on at most 10,000 training frames;
``recommended``: ``PlaceRecognizer()``'s defaults on the same frames), each candidate
``orientation`` statistic replaces the 8th column of
:func:`tinyplaces.recognition.novelty.novelty_statistics`; the novelty model is refitted
as ``PlaceRecognizer.fit_features`` fits it (the orientation model on the frames the DBN
learned, the :class:`~tinyplaces.recognition.novelty.NoveltyDetector` on the 10 % held
out) and measured as ``reproduce``'s novelty section measures it
(:func:`~tinyplaces.experiments.novelty_study.run_fault_suite`,
:func:`~tinyplaces.experiments.novelty_study.run_false_novel`): per camera fault the
share of faulty frames answered novel or unknown (novel, or the cell's softmax below the
threshold), the share of normal test frames called novel per illumination and pooled,
the orientation model's fit time and its score time per frame.

    python benchmarks/study_orientation.py [--settings paper,recommended]
        [--candidates NAME,...] [--cache DIR] [--out benchmarks/results] [--world-seed 2]
    python benchmarks/study_orientation.py --list

The alphabet of each settings is trained once and saved under ``--cache`` (default
``$TINYPLACES_CACHE/study_orientation``) with the first-layer activations of every frame
measured (the held-out, test and faulty frames and their rotated copies); a candidate
then costs its own fit and score only. Rows already in the JSON are kept unless
``--force``. Writes ``study_orientation.json`` and ``.md`` into ``--out``. Run with one
BLAS thread on a shared machine::

    OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/...
"""

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from scipy.special import expit

SETTINGS = ("paper", "recommended")
PER_CELL = 200          # faulty frames a cell, as run_fault_suite


# -- the alphabet and the fixed parts, once per settings ---------------------------------

def _recognizer(settings):
    from tinyplaces import PlaceRecognizer
    from tinyplaces.recognition.recognizer import PAPER

    if settings == "paper":
        return PlaceRecognizer(**PAPER, backend="torch", random_state=0)
    return PlaceRecognizer(backend="torch", random_state=0)


def prepare(data, settings, cache):
    """The alphabet of ``settings`` and everything a candidate needs, cached in ``cache``.

    Returns a dict of arrays: per frame set (``fit``: the frames the DBN learned, the
    orientation model's training frames; ``held``: the novelty model's held-out frames;
    ``test``: the protocol's normal test frames; ``fault``: the faulty frames of every
    cell) the whitened frames ``V_<set>`` and their rotated copies ``R_<set>`` (float32),
    the first RBM's hidden probabilities ``H_<set>`` / ``G_<set>`` of both, the 8 novelty
    statistics ``S_<set>`` (the present orientation column included), and ``cond_test``,
    ``fault_name``, ``fault_unsure`` (the cell's softmax below the threshold).
    """
    path = Path(cache) / f"{settings}.npz"
    if path.exists():
        return dict(np.load(path))
    from tinyplaces import save
    from tinyplaces.experiments.faults import camera_faults
    from tinyplaces.experiments.protocol import _alphabet_rows
    from tinyplaces.recognition.decision import DEFAULT_THRESHOLD
    from tinyplaces.recognition.novelty import _first_layer, rotated_frames
    from tinyplaces.recognition.recognizer import DEFAULT_C, make_head

    tiny, labels, cells = data["tiny"].reshape(-1, 768), data["labels"], data["cells"]
    rows = _alphabet_rows(cells, 10000)
    rec = _recognizer(settings)
    t0 = time.perf_counter()
    rec.fit_features(tiny[rows])
    fit_s = time.perf_counter() - t0
    Path(cache).mkdir(parents=True, exist_ok=True)
    save(rec, Path(cache) / f"{settings}.model")
    held = rec._novelty_held_out(tiny[rows], tiny[rows])
    out = {"fit_features_s": np.float64(fit_s)}
    sets = {"fit": tiny[rows][~held], "held": tiny[rows][held]}
    te = np.unique(np.concatenate([np.concatenate([r for _, _, r in c["tests"]])
                                   for c in cells]))
    conds = np.empty(len(tiny), dtype=object)
    for c in cells:
        for _, cond, r in c["tests"]:
            conds[r] = cond
    sets["test"], out["cond_test"] = tiny[te], conds[te].astype(str)
    F = rec.transform(tiny)
    other = data.get("other")
    frames, names, unsure = [], [], []
    for i, cell in enumerate(cells):
        tr = cell["train"]
        head = make_head("softmax", C=DEFAULT_C["softmax"], max_iter=1000).fit(
            F[tr], labels[tr])
        cte = np.concatenate([r for _, _, r in cell["tests"]])
        others = None if other is None else other.reshape(len(other), -1)[i::len(cells)]
        for name, T in camera_faults(tiny[cte], other=others, max_frames=PER_CELL,
                                     random_state=i).items():
            T = T.reshape(len(T), -1)
            frames.append(T)
            names += [name] * len(T)
            unsure.append(head.predict_proba(rec.transform(T)).max(axis=1)
                          < DEFAULT_THRESHOLD)
    sets["fault"] = np.concatenate(frames).astype(np.float32)
    out["fault_name"], out["fault_unsure"] = np.asarray(names), np.concatenate(unsure)
    layer = _first_layer(rec._novelty_dbn())
    for key, T in sets.items():
        V = rec._novelty_whiten(T)
        R = rec._novelty_whiten(rotated_frames(T))
        out[f"V_{key}"], out[f"R_{key}"] = V, R
        out[f"H_{key}"] = expit(layer._hidden_input(V)).astype(np.float32)
        out[f"G_{key}"] = expit(layer._hidden_input(R)).astype(np.float32)
        out[f"S_{key}"] = rec._novelty_statistics(T)
        out[f"T_{key}"] = np.asarray(T, dtype=np.float32)
    np.savez(path, **out)
    return out


def load_other(root="../shared/data/places365-rooms/train"):
    """The other data set of the development world's report (``reproduce --other``): the
    Places365 train split's tiny images, or None where it is absent."""
    from tinyplaces.preprocessing.cache import load_tiny

    return load_tiny(root)[0] if Path(root).is_dir() else None


# -- the candidates ----------------------------------------------------------------------
# A candidate: fit(P) -> score, P the prepared dict; score(key) -> (n,) orientation
# statistic of the frame set ``key``, the log-odds of "upside down" (high: rotated).


def _standardised(T):
    """Each tiny image less its mean, over its standard deviation (brightness and
    contrast gone, the layout kept: what whitening flattens)."""
    T = np.asarray(T, dtype=np.float32)
    return (T - T.mean(1, keepdims=True)) / np.maximum(T.std(1, keepdims=True), 1e-3)


def _pairs(P, key, kind):
    """The inputs of a candidate for the frames of ``key`` and for their rotated copies:
    ``h1`` the first RBM's hidden probabilities, ``pixels`` the whitened frames,
    ``tiny`` the standardised tiny images, ``a+b`` both side by side."""
    if "+" in kind:
        parts = [_pairs(P, key, k) for k in kind.split("+")]
        return tuple(np.concatenate([p[i] for p in parts], axis=1) for i in (0, 1))
    if kind == "h1":
        return P[f"H_{key}"], P[f"G_{key}"]
    if kind == "tiny":
        from tinyplaces.recognition.novelty import rotated_frames

        X = _standardised(P[f"T_{key}"])
        return X, rotated_frames(X)
    return P[f"V_{key}"], P[f"R_{key}"]


def none_(P, **kw):
    return lambda key: np.zeros(len(P[f"S_{key}"]))


def present(P, **kw):
    """The library's own orientation column (whatever novelty.py computes now)."""
    return lambda key: P[f"S_{key}"][:, 7]


def linear(P, kind="h1", C=0.1, **kw):
    from sklearn.linear_model import LogisticRegression

    X, Y = _pairs(P, "fit", kind)
    D = (X - Y).astype(np.float64)
    w = LogisticRegression(C=C, fit_intercept=False, max_iter=1000).fit(
        np.concatenate([D, -D]), np.r_[np.zeros(len(D)), np.ones(len(D))]).coef_[0]
    return lambda key: (lambda X, Y: (X - Y) @ w)(*_pairs(P, key, kind))


def siamese(P, kind="h1", hidden=32, alpha=1e-3, seed=0, max_iter=300, **kw):
    """f(x) = a . tanh(W x + b), s = f(x) - f(x'), logistic loss on the training frames
    (label: not rotated; the rotated copy gives -s and the same loss), L2 ``alpha`` on
    W and a per frame, L-BFGS."""
    from scipy.optimize import minimize

    X, Y = (np.asarray(A, np.float64) for A in _pairs(P, "fit", kind))
    n, d = X.shape
    rng = np.random.default_rng(seed)
    theta0 = np.r_[rng.standard_normal(hidden * d) / np.sqrt(d), np.zeros(hidden),
                   rng.standard_normal(hidden) / np.sqrt(hidden)]

    def unpack(t):
        return t[:hidden * d].reshape(hidden, d), t[hidden * d:hidden * (d + 1)], t[-hidden:]

    def loss(t):
        W, b, a = unpack(t)
        A, B = np.tanh(X @ W.T + b), np.tanh(Y @ W.T + b)             # (n, k)
        s = (A - B) @ a                                               # (n,)
        p = expit(s)                                                  # d loss / d s
        L = np.logaddexp(0, s).mean() + alpha * ((W ** 2).sum() + (a ** 2).sum())
        gs = p / n
        ga = (A - B).T @ gs + 2 * alpha * a
        gA, gB = np.outer(gs, a) * (1 - A ** 2), -np.outer(gs, a) * (1 - B ** 2)
        gW = gA.T @ X + gB.T @ Y + 2 * alpha * W
        gb = gA.sum(0) + gB.sum(0)
        return L, np.r_[gW.ravel(), gb, ga]

    res = minimize(loss, theta0, jac=True, method="L-BFGS-B",
                   options={"maxiter": max_iter})
    W, b, a = unpack(res.x)

    def score(key):
        X, Y = _pairs(P, key, kind)
        return (np.tanh(X @ W.T + b) - np.tanh(Y @ W.T + b)) @ a
    return score


def sk_mlp(P, kind="h1", hidden=64, seed=0, **kw):
    """scikit-learn's MLPClassifier on the pair difference D (and -D), early stopping,
    antisymmetrised: s(D) = (g(D) - g(-D)) / 2, g its log-odds."""
    from scipy.special import logit
    from sklearn.neural_network import MLPClassifier

    X, Y = _pairs(P, "fit", kind)
    D = (X - Y).astype(np.float64)
    m = MLPClassifier(hidden_layer_sizes=(hidden,), early_stopping=True, random_state=seed,
                      max_iter=200).fit(np.concatenate([D, -D]),
                                        np.r_[np.zeros(len(D)), np.ones(len(D))])

    def g(D):
        return logit(np.clip(m.predict_proba(D)[:, 1], 1e-12, 1 - 1e-12))

    def score(key):
        X, Y = _pairs(P, key, kind)
        D = X - Y
        return (g(D) - g(-D)) / 2
    return score


def rff(P, kind="h1", n_features=1000, gamma=None, C=0.1, seed=0, **kw):
    """Random Fourier features phi(x) = cos(Omega x + beta) (RBF kernel, ``gamma``:
    1 / (d var) by default), a logistic regression without intercept on phi(x) - phi(x')."""
    from sklearn.linear_model import LogisticRegression

    X, Y = _pairs(P, "fit", kind)
    d = X.shape[1]
    g = 1.0 / (d * X.var()) if gamma is None else gamma
    rng = np.random.default_rng(seed)
    Om = rng.standard_normal((d, n_features)) * np.sqrt(2 * g)
    beta = rng.uniform(0, 2 * np.pi, n_features)

    def phi(X):
        return np.cos(X @ Om + beta)

    D = phi(X) - phi(Y)
    w = LogisticRegression(C=C, fit_intercept=False, max_iter=2000).fit(
        np.concatenate([D, -D]), np.r_[np.zeros(len(D)), np.ones(len(D))]).coef_[0]
    return lambda key: (lambda X, Y: (phi(X) - phi(Y)) @ w)(*_pairs(P, key, kind))


# What the rows named "OrientationMLP ..." were measured with: the network before the
# sixth session (no shifted copies of its own, 300 iterations); a candidate overrides them.
# (one strip of the whole frame until the ninth session)
_BEFORE = {"max_shift": 0, "max_iter": 300, "hidden": 32, "strip_width": 32}


def library(P, seed=0, augment=(), **kw):
    """The library's OrientationMLP as it was before the sixth session (``_BEFORE``, its
    defaults otherwise) but ``kw``; ``"OrientationMLP defaults"``: the sixth session's
    defaults (32 units, shifted copies, 150 iterations), ``"defaults 64 hidden 75 it"``:
    the seventh's (one strip of the whole frame; the ninth session's strips: the rows
    ``"library strips ..."``). Fitted by the library's optimizer of the day (SciPy's
    L-BFGS-B until the seventh session, then ``recognition._lbfgs``). ``augment`` adds
    upright copies of the training frames: ``"mirror"`` their mirror images (left to
    right: still upright), ``"shift"`` copies of the frames (and mirrors) shifted by up
    to 2 pixels each way; ``"shifted"`` replaces each frame by such a copy (as many
    frames as before)."""
    from tinyplaces.preprocessing import mirror_images
    from tinyplaces.recognition.finetune import shifted_frames
    from tinyplaces.recognition.novelty import OrientationMLP

    T = P["T_fit"]
    if "mirror" in augment:
        T = np.concatenate([T, mirror_images(T)])
    if "shift" in augment:
        T = np.concatenate([T, shifted_frames(T, np.random.default_rng(seed), 2)])
    if "shifted" in augment:   # each frame at a random offset instead (as many frames)
        T = shifted_frames(T, np.random.default_rng(seed), 2)
    net = OrientationMLP(random_state=seed, **{**_BEFORE, **kw}).fit(T)
    return lambda key: net.decision_function(P[f"T_{key}"])


def ensemble(P, seeds=(0, 1, 2), **kw):
    """The mean log-odds of OrientationMLPs from several random starts (still
    antisymmetric: each is)."""
    from tinyplaces.recognition.novelty import OrientationMLP

    nets = [OrientationMLP(random_state=s, **{**_BEFORE, **kw}).fit(P["T_fit"])
            for s in seeds]
    return lambda key: np.mean([n.decision_function(P[f"T_{key}"]) for n in nets], axis=0)


def _strip_patches(X, width, stride):
    """Full-height strips of the standardised frames ``X`` (n, 768): ``width`` columns
    every ``stride`` columns, (n, J, 24 * width) float32. The positions are symmetric
    (``stride`` divides ``32 - width``), so the strips of a rotated frame are the
    rotated strips of the frame in reverse order."""
    from numpy.lib.stride_tricks import sliding_window_view

    if (32 - width) % stride:
        raise ValueError("stride must divide 32 - width")
    T = np.asarray(X, np.float32).reshape(-1, 24, 32)
    S = sliding_window_view(T, width, axis=2)[:, :, ::stride, :]   # (n, 24, J, w)
    return np.ascontiguousarray(S.transpose(0, 2, 1, 3)).reshape(len(T), -1, 24 * width)

def _unpack(t, k, d):
    return t[:k * d].reshape(k, d), t[k * d:k * (d + 1)], t[-k:]


def _strips_loss(t, X2, n, J, k, alpha):
    """The strips network's loss and gradient; ``X2`` the strips (n J, d) float32."""
    d = X2.shape[1]
    W, b, a = _unpack(t, k, d)
    Z = X2 @ np.concatenate([W, W[:, ::-1]]).T.astype(np.float32)   # (nJ, 2k)
    AB = np.tanh(Z + np.r_[b, b].astype(np.float32))
    D = (AB[:, :k] - AB[:, k:]).reshape(n, J, k).sum(1).astype(np.float64)
    s = D @ a
    L = np.logaddexp(0, s).mean() + alpha * (np.vdot(W, W) + a @ a)
    g = expit(s) / n
    G = (np.repeat(g.astype(np.float32), J)[:, None]
         * np.r_[a, -a].astype(np.float32)) * (1 - AB * AB)       # (nJ, 2k)
    Pg = (G.T @ X2).astype(np.float64)
    gW = Pg[:k] + Pg[k:, ::-1] + 2 * alpha * W
    gb = G.sum(0, dtype=np.float64)
    ga = D.T @ g + 2 * alpha * a
    return L, np.concatenate([gW.ravel(), gb[:k] + gb[k:], ga])


def strips(P, width=4, stride=2, hidden=32, alpha=1e-4, max_iter=150, seed=0,
           max_shift=2, plus_mlp=False, **kw):
    """A network shared along the image's width: f(x) = sum_j a . tanh(W x_j + b), x_j
    the j-th full-height strip of the standardised frame, s = f(x) - f(rot x) (exactly
    antisymmetric: the strips of rot x are the rotated strips of x). Where the cue to
    "up" (ceiling, floor, the walls' horizon) sits left or right in a frame does not
    matter to it, so places the network never saw at one offset are scored as at
    another; the global network learns each position apart. The training frames and a
    shifted copy of each (as ``OrientationMLP``), L2 ``alpha`` on W and a, the library's
    L-BFGS. ``plus_mlp``: the sum with the library's network (both fitted apart)."""
    from tinyplaces.recognition._lbfgs import minimize_lbfgs
    from tinyplaces.recognition.finetune import shifted_frames
    from tinyplaces.recognition.novelty import OrientationMLP

    T = P["T_fit"]
    rng = np.random.default_rng(seed)
    T = np.concatenate([T, shifted_frames(T, rng, max_shift)]) if max_shift else T
    Xp = _strip_patches(_standardised(T), width, stride)            # (n, J, d)
    n, J, d = Xp.shape
    X2 = Xp.reshape(n * J, d)
    k = hidden
    theta0 = np.r_[rng.standard_normal(k * d) / np.sqrt(d), np.zeros(k),
                   rng.standard_normal(k) / np.sqrt(k * J)]

    x, _, _ = minimize_lbfgs(lambda t: _strips_loss(t, X2, n, J, k, alpha), theta0,
                             max_iter=max_iter)
    W, b, a = _unpack(x, k, d)
    W2 = np.concatenate([W, W[:, ::-1]]).T.astype(np.float32)
    bb, aa = np.r_[b, b].astype(np.float32), np.r_[a, -a]
    net = None
    if plus_mlp:
        net = OrientationMLP(random_state=seed).fit(P["T_fit"])

    def score(key):
        Xq = _strip_patches(_standardised(P[f"T_{key}"]), width, stride)
        m = len(Xq)
        s = np.tanh(Xq.reshape(m * J, d) @ W2 + bb).reshape(m, J, 2 * k).sum(1) @ aa
        return s + (net.decision_function(P[f"T_{key}"]) if net is not None else 0)
    return score


CANDIDATES = {
    "none": (none_, {}),
    "OrientationMLP": (library, {}),
    "OrientationMLP defaults": (library, {"max_shift": 2, "max_iter": 150}),
    "OrientationMLP seed 1": (library, {"seed": 1}),
    "OrientationMLP seed 2": (library, {"seed": 2}),
    "OrientationMLP ensemble of 3": (ensemble, {}),
    "OrientationMLP 64 hidden": (library, {"hidden": 64}),
    "OrientationMLP 1000 it": (library, {"max_iter": 1000}),
    "OrientationMLP 1000 frames": (library, {"max_frames": 1000}),
    "OrientationMLP 2000 frames": (library, {"max_frames": 2000}),
    "OrientationMLP 3000 frames": (library, {"max_frames": 3000}),
    "OrientationMLP 100 it": (library, {"max_iter": 100}),
    "OrientationMLP + mirrors": (library, {"augment": ("mirror",)}),
    "OrientationMLP + mirrors + shifts": (library, {"augment": ("mirror", "shift")}),
    "OrientationMLP + shifts": (library, {"augment": ("shift",)}),
    "OrientationMLP on shifted frames": (library, {"augment": ("shifted",)}),
    "OrientationMLP + shifts 100 it": (library, {"augment": ("shift",), "max_iter": 100}),
    "OrientationMLP + shifts 150 it": (library, {"augment": ("shift",), "max_iter": 150}),
    "OrientationMLP + mirrors 64 hidden": (library, {"augment": ("mirror",),
                                                      "hidden": 64}),
    # seventh session: the development world of seed 3 (92.3 % with the defaults)
    "defaults alpha 1e-3": (library, {"max_shift": 2, "max_iter": 150, "alpha": 1e-3}),
    "defaults alpha 1e-2": (library, {"max_shift": 2, "max_iter": 150, "alpha": 1e-2}),
    "defaults 16 hidden": (library, {"max_shift": 2, "max_iter": 150, "hidden": 16}),
    "defaults 64 hidden": (library, {"max_shift": 2, "max_iter": 150, "hidden": 64}),
    "defaults 64 hidden 100 it": (library, {"max_shift": 2, "max_iter": 100, "hidden": 64}),
    "defaults 64 hidden 75 it": (library, {"max_shift": 2, "max_iter": 75, "hidden": 64}),
    "defaults 50 it": (library, {"max_shift": 2, "max_iter": 50}),
    "defaults 300 it": (library, {"max_shift": 2, "max_iter": 300}),
    "defaults shift 1": (library, {"max_shift": 1, "max_iter": 150}),
    "defaults shift 4": (library, {"max_shift": 4, "max_iter": 150}),
    "defaults ensemble of 3": (ensemble, {"max_shift": 2, "max_iter": 150}),
    # ninth session: a network shared along the width (strips)
    "strips 4/2 32": (strips, {}),
    "strips 4/2 64": (strips, {"hidden": 64}),
    "strips 8/4 32": (strips, {"width": 8, "stride": 4}),
    "strips 8/4 64": (strips, {"width": 8, "stride": 4, "hidden": 64}),
    "strips 2/2 32": (strips, {"width": 2, "stride": 2}),
    "strips 4/2 32 + MLP": (strips, {"plus_mlp": True}),
    "strips 8/4 32 alpha 1e-3": (strips, {"width": 8, "stride": 4, "alpha": 1e-3}),
    "strips 4/2 32 300 it": (strips, {"max_iter": 300}),
    "strips 16/8 32": (strips, {"width": 16, "stride": 8}),
    "strips 8/2 32": (strips, {"width": 8, "stride": 2}),
    "strips 8/4 16": (strips, {"width": 8, "stride": 4, "hidden": 16}),
    "strips 8/4 32 75 it": (strips, {"width": 8, "stride": 4, "max_iter": 75}),
    "strips 8/4 32 no shift": (strips, {"width": 8, "stride": 4, "max_shift": 0}),
    # the library's OrientationMLP with its strips (ninth session)
    "library strips 8/4 64 75 it": (library, {"max_shift": 2, "max_iter": 75, "hidden": 64,
                                              "strip_width": 8, "strip_stride": 4}),
    "library strips 8/4 32 75 it": (library, {"max_shift": 2, "max_iter": 75, "hidden": 32,
                                              "strip_width": 8, "strip_stride": 4}),
    "library strips 8/4 32 150 it": (library, {"max_shift": 2, "max_iter": 150,
                                               "hidden": 32, "strip_width": 8,
                                               "strip_stride": 4}),
    "library strips 8/4 64 150 it": (library, {"max_shift": 2, "max_iter": 150,
                                               "hidden": 64, "strip_width": 8,
                                               "strip_stride": 4}),
    "present": (present, {}),
    "linear h1 C=0.1": (linear, {}),
    "siamese h1 16": (siamese, {"hidden": 16}),
    "siamese h1 32": (siamese, {"hidden": 32}),
    "siamese h1 64": (siamese, {"hidden": 64}),
    "siamese h1 32 alpha 1e-4": (siamese, {"hidden": 32, "alpha": 1e-4}),
    "siamese h1 32 alpha 1e-2": (siamese, {"hidden": 32, "alpha": 1e-2}),
    "siamese pixels 32": (siamese, {"kind": "pixels", "hidden": 32}),
    "siamese pixels 32 alpha 1e-4": (siamese, {"kind": "pixels", "hidden": 32,
                                               "alpha": 1e-4}),
    "siamese pixels 64 alpha 1e-4": (siamese, {"kind": "pixels", "hidden": 64,
                                               "alpha": 1e-4}),
    "siamese tiny 32": (siamese, {"kind": "tiny", "hidden": 32}),
    "siamese tiny 32 alpha 1e-4": (siamese, {"kind": "tiny", "hidden": 32, "alpha": 1e-4}),
    "siamese tiny+pixels 32 alpha 1e-4": (siamese, {"kind": "tiny+pixels", "hidden": 32,
                                                    "alpha": 1e-4}),
    "siamese pixels 32 alpha 1e-4 1000 it": (siamese, {"kind": "pixels", "hidden": 32,
                                                       "alpha": 1e-4, "max_iter": 1000}),
    "siamese tiny 16 alpha 1e-4": (siamese, {"kind": "tiny", "hidden": 16, "alpha": 1e-4}),
    "siamese tiny 64 alpha 1e-4": (siamese, {"kind": "tiny", "hidden": 64, "alpha": 1e-4}),
    "siamese tiny 32 alpha 1e-5": (siamese, {"kind": "tiny", "hidden": 32, "alpha": 1e-5}),
    "siamese tiny 32 alpha 1e-2": (siamese, {"kind": "tiny", "hidden": 32, "alpha": 1e-2}),
    "linear tiny C=0.1": (linear, {"kind": "tiny"}),
    "sklearn MLP h1 64": (sk_mlp, {"hidden": 64}),
    "sklearn MLP h1 16": (sk_mlp, {"hidden": 16}),
    "RFF h1 1000": (rff, {}),
    "RFF h1 2000 C=1": (rff, {"n_features": 2000, "C": 1.0}),
}


# -- measuring ---------------------------------------------------------------------------

def measure(P, name):
    from tinyplaces.recognition.novelty import STATISTICS, NoveltyDetector

    fn, kw = CANDIDATES[name]
    t0 = time.perf_counter()
    score = fn(P, **kw)
    fit_s = time.perf_counter() - t0
    cols = {}
    for key in ("held", "test", "fault"):
        t0 = time.perf_counter()
        cols[key] = score(key)
        if key == "test":
            per_frame_ms = 1e3 * (time.perf_counter() - t0) / len(cols[key])
    # the candidate in the orientation column; the statistics after it as cached (an
    # alphabet cached before they existed: zeros, i.e. absent)
    k_or = list(STATISTICS).index("orientation")
    S = {}
    for k in cols:
        cached = P[f"S_{k}"][:, :len(STATISTICS)]
        S[k] = np.zeros((len(cached), len(STATISTICS)))
        S[k][:, :cached.shape[1]] = cached
        S[k][:, k_or] = cols[k]
    det = NoveltyDetector().fit(S["held"])
    novel_test = det.predict(S["test"])
    novel_fault = det.predict(S["fault"])
    row = {"candidate": name, "fit_s": fit_s, "score_ms_per_frame_batch": per_frame_ms,
           # pairs told apart (the frame scored more upright than its rotated copy)
           "pair_accuracy": {k: float((cols[k] < 0).mean()) for k in ("held", "test")},
           # the training loss on the frames held out of it (chooses the settings)
           "held_logloss": float(np.logaddexp(0, cols["held"]).mean()),
           # the upright frames' upper tail, which sets the statistic's scale: on the
           # held-out frames (new to the network) and on the test frames
           "upright_q99": {k: float(np.quantile(cols[k], 0.99)) for k in ("held", "test")},
           "false_novel": {"all": float(novel_test.mean())}}
    for c in sorted(set(P["cond_test"].tolist())):
        row["false_novel"][c] = float(novel_test[P["cond_test"] == c].mean())
    row["faults"] = {}
    for f in dict.fromkeys(P["fault_name"].tolist()):
        m = P["fault_name"] == f
        row["faults"][f] = float((novel_fault[m] | P["fault_unsure"][m]).mean())
    # the orientation statistic alone: its AUROC (upright test frames against upside-down
    # ones) and its share of the upside-down frames above the cut of its scale
    up = P["fault_name"] == "upside_down"
    from sklearn.metrics import roc_auc_score

    row["auroc_alone"] = float(roc_auc_score(
        np.r_[np.zeros(len(cols["test"])), np.ones(int(up.sum()))],
        np.r_[cols["test"], cols["fault"][up]]))
    z = det._z(S["fault"][up])
    row["upside_down_by_orientation"] = float((z[:, k_or] > det.novelty_threshold_).mean())
    row["upside_down_novel"] = float(novel_fault[up].mean())
    return row


def _others(r, faults):
    """The other faults below 100 %, ``name %``."""
    low = [f"{f} {100 * r['faults'][f]:.1f}" for f in faults if r["faults"][f] < 1]
    return ", ".join(low) or "all 100"


def _table(rows):
    faults = [f for f in rows[0]["faults"] if f != "upside_down"]
    head = ("| settings | candidate | upside-down | novel | false-novel (cloudy/night/sunny) "
            "| other faults < 100 % | AUROC alone | fit s | score ms/frame |")
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        fn = r["false_novel"]
        lines.append(
            f"| {r['settings']} | {r['candidate']} | {100 * r['faults']['upside_down']:.1f} "
            f"| {100 * r['upside_down_novel']:.1f} "
            f"| {100 * fn['all']:.2f} ({100 * fn.get('cloudy', np.nan):.1f}/"
            f"{100 * fn.get('night', np.nan):.1f}/{100 * fn.get('sunny', np.nan):.1f}) "
            f"| {_others(r, faults)} "
            f"| {r['auroc_alone']:.4f} | {r['fit_s']:.1f} "
            f"| {r['score_ms_per_frame_batch']:.4f} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settings", default=",".join(SETTINGS))
    ap.add_argument("--candidates", default=None)
    ap.add_argument("--cache", default=None)
    ap.add_argument("--out", default="benchmarks/results")
    ap.add_argument("--force", action="store_true")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--world-seed", type=int, default=1,
                    help="the development world (1, or another; never 0)")
    a = ap.parse_args(argv)
    if a.list:
        print("\n".join(CANDIDATES))
        return
    cache = Path(a.cache or Path(os.environ.get("TINYPLACES_CACHE", ".")) / "study_orientation")
    suffix = "" if a.world_seed == 1 else f"_seed{a.world_seed}"
    cache = cache if a.world_seed == 1 else cache / f"seed{a.world_seed}"
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    js = out / f"study_orientation{suffix}.json"
    rows = json.loads(js.read_text()) if js.exists() else []
    names = list(CANDIDATES) if a.candidates is None else a.candidates.split(",")
    data = None
    for settings in a.settings.split(","):
        if not (cache / f"{settings}.npz").exists() and data is None:
            import sys

            sys.path.insert(0, str(Path(__file__).parent))
            from study_alphabet import load_sim
            data = load_sim(a.world_seed)
            data["other"] = load_other()
        P = prepare(data, settings, cache)
        for name in names:
            done = [r for r in rows if r["settings"] == settings and r["candidate"] == name]
            if done and not a.force:
                continue
            rows = [r for r in rows if r not in done]
            row = {"settings": settings, **measure(P, name)}
            rows.append(row)
            print(_table([row]).splitlines()[-1], flush=True)
            js.write_text(json.dumps(rows, indent=1))
            (out / f"study_orientation{suffix}.md").write_text(_table(rows))


if __name__ == "__main__":
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    main()
