"""Baselines on exactly the tiny images and cells of the protocol (issue 10, item 5).

Each baseline is a classifier fitted on a cell's training rows and scored on its test
rows, timed; every one sees the same (n, 768) tiny images in [0, 1]:

==========================  ===========================================================
``pixels_softmax``          ZCA whitening (epsilon 0.01) -> standardisation -> softmax
                            (C = 0.01): the paper-style baseline without the DBN
``pca_rbf_svm``             PCA (whitened, 64 components) -> RBF-kernel SVM (C = 1)
``hog_linear_svm``          HOG (scikit-image; 9 orientations, 4x4-pixel cells, 2x2
                            blocks: 1,260 values) -> standardisation -> linear SVM
``gist_linear_svm``         a GIST-like descriptor (:class:`GistDescriptor`: Gabor
                            energies, 3 scales x 8 orientations on a 4x4 grid: 384
                            values) -> standardisation -> linear SVM
``sklearn_rbm_logistic``    scikit-learn's ``BernoulliRBM`` (256 units) ->
                            ``LogisticRegression``, the pipeline of scikit-learn's own
                            RBM example, the peer a scikit-learn user reaches for
``cnn``                     :class:`tinyplaces.recognition.cnn.TinyCNN` with its
                            defaults (PyTorch; skipped with a note without it)
==========================  ===========================================================

Unlike the protocol's ``pixels_softmax`` column, whose whitening is learned once from all
training runs (with the DBN alphabet), every step of a baseline here is fitted on the
cell's training rows only.

References
----------
N. Dalal, B. Triggs, "Histograms of oriented gradients for human detection", CVPR 2005.
A. Oliva, A. Torralba, "Modeling the shape of the scene: a holistic representation of the
spatial envelope", IJCV 42, 2001 (GIST).
A. Torralba, R. Fergus, W. T. Freeman, "80 million tiny images", PAMI 30, 2008.
"""

import time

import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin

from tinyplaces.exceptions import InputError
from tinyplaces.recognition.decision import accuracy

__all__ = ["BASELINES", "GistDescriptor", "HOGDescriptor", "gabor_bank", "make_baseline",
           "run_baselines"]

TINY_SHAPE = (24, 32)


# -- descriptors --------------------------------------------------------------------------

def gabor_bank(shape, frequencies=(0.25, 0.125, 0.0625), n_orientations=8, bandwidth=0.5):
    """Transfer functions of a Gabor filter bank on the FFT grid of an image.

    Filter ``(f0, theta)`` is a Gaussian in the frequency plane centred on the one point
    ``f0 * (cos theta, sin theta)`` (cycles per pixel), so that its response to an image is
    complex (an analytic signal) and its modulus the local energy of that frequency and
    orientation::

        G(u, v) = exp(-(u' - f0)^2 / (2 (bandwidth f0)^2) - v'^2 / (2 s_v^2)),
        u' = u cos(theta) + v sin(theta),  v' = -u sin(theta) + v cos(theta),
        s_v = f0 tan(pi / (2 n_orientations))   (half the angle between orientations)

    Parameters
    ----------
    shape : (H, W)
    frequencies : tuple of float, default=(0.25, 0.125, 0.0625)
        Centre frequencies in cycles per pixel (periods of 4, 8 and 16 pixels).
    n_orientations : int, default=8
        Orientations ``theta = pi k / n_orientations``.
    bandwidth : float, default=0.5
        Radial standard deviation as a fraction of ``f0``.

    Returns
    -------
    ndarray of shape (len(frequencies) * n_orientations, H, W), float64
        Ordered scale-major: all orientations of the first frequency first.
    """
    H, W = shape
    v = np.fft.fftfreq(H)[:, None]     # (H, 1) cycles per pixel, vertical
    u = np.fft.fftfreq(W)[None, :]     # (1, W) horizontal
    bank = []
    for f0 in frequencies:
        s_u, s_v = bandwidth * f0, f0 * np.tan(np.pi / (2 * n_orientations))
        for k in range(n_orientations):
            theta = np.pi * k / n_orientations
            ur = u * np.cos(theta) + v * np.sin(theta)
            vr = -u * np.sin(theta) + v * np.cos(theta)
            bank.append(np.exp(-0.5 * ((ur - f0) / s_u) ** 2 - 0.5 * (vr / s_v) ** 2))
    return np.stack(bank)


class GistDescriptor(TransformerMixin, BaseEstimator):
    """A GIST-like descriptor: Gabor energies averaged on a coarse grid (Oliva & Torralba).

    Each tiny image is standardised (mean 0, std 1), padded by ``pad`` pixels (mirrored),
    filtered by every filter of :func:`gabor_bank` through the FFT, and the modulus of each
    response averaged over the cells of a ``grid`` (rows x columns) of the image: (n, 768)
    -> (n, n_filters * rows * columns), 24 x 16 = 384 values by default.

    Parameters
    ----------
    frequencies, n_orientations, bandwidth
        Of the filter bank, see :func:`gabor_bank`.
    grid : (int, int), default=(4, 4)
        Cells over the image's height and width (they must divide 24 and 32).
    pad : int, default=8
        Mirror padding against the FFT's wrap-around (0: the image taken as periodic).

    Notes
    -----
    "GIST-like": the original prefilter (local contrast normalisation) is replaced by a
    per-image standardisation, and the filters are Cartesian Gaussians, not the original
    polar ones. Stateless: ``fit`` learns nothing.
    """

    def __init__(self, frequencies=(0.25, 0.125, 0.0625), n_orientations=8, bandwidth=0.5,
                 grid=(4, 4), pad=8):
        self.frequencies = frequencies
        self.n_orientations = n_orientations
        self.bandwidth = bandwidth
        self.grid = grid
        self.pad = pad

    def fit(self, X, y=None):
        return self

    def energies(self, X):
        """Gabor energy maps |response|, (n, n_filters, 24, 32), float32."""
        from scipy import fft

        X = _images(X)
        p = int(self.pad)
        shape = (TINY_SHAPE[0] + 2 * p, TINY_SHAPE[1] + 2 * p)
        bank = gabor_bank(shape, self.frequencies, self.n_orientations,
                          self.bandwidth).astype(np.float32)           # (k, H', W')
        out = np.empty((len(X), len(bank), *TINY_SHAPE), dtype=np.float32)
        for i in range(0, len(X), 256):
            x = X[i:i + 256]
            x = (x - x.mean(axis=(1, 2), keepdims=True)) / np.maximum(
                x.std(axis=(1, 2), keepdims=True), 1e-2)
            if p:
                x = np.pad(x, ((0, 0), (p, p), (p, p)), mode="symmetric")
            F = fft.fft2(x.astype(np.float32))                        # (b, H', W') complex64
            R = fft.ifft2(F[:, None] * bank[None])                    # (b, k, H', W')
            out[i:i + 256] = np.abs(R[:, :, p:p + TINY_SHAPE[0], p:p + TINY_SHAPE[1]])
        return out

    def transform(self, X):
        """(n, 768) or (n, 24, 32) -> (n, n_filters * rows * columns), float32."""
        gh, gw = (int(g) for g in self.grid)
        if TINY_SHAPE[0] % gh or TINY_SHAPE[1] % gw:
            raise InputError(f"grid {self.grid} must divide the tiny image's 24 x 32 "
                             "pixels.")
        E = self.energies(X)
        n, k = E.shape[:2]
        E = E.reshape(n, k, gh, TINY_SHAPE[0] // gh, gw, TINY_SHAPE[1] // gw)
        return E.mean(axis=(3, 5)).reshape(n, -1)


class HOGDescriptor(TransformerMixin, BaseEstimator):
    """Histograms of oriented gradients of each tiny image (scikit-image's ``hog``):
    (n, 768) -> (n, 1260) with the defaults (6 x 8 cells of 4 x 4 pixels, 5 x 7 blocks of
    2 x 2 cells, 9 orientations, L2-Hys block normalisation). Stateless."""

    def __init__(self, orientations=9, pixels_per_cell=(4, 4), cells_per_block=(2, 2)):
        self.orientations = orientations
        self.pixels_per_cell = pixels_per_cell
        self.cells_per_block = cells_per_block

    def fit(self, X, y=None):
        return self

    def transform(self, X):
        from skimage.feature import hog

        return np.stack([hog(x, orientations=self.orientations,
                             pixels_per_cell=tuple(self.pixels_per_cell),
                             cells_per_block=tuple(self.cells_per_block),
                             block_norm="L2-Hys", feature_vector=True)
                         for x in _images(X)]).astype(np.float32)


def _images(X):
    """(n, 24, 32) float32 from (n, 768) or (n, 24, 32)."""
    X = np.asarray(X, dtype=np.float32)
    return X.reshape(len(X), *TINY_SHAPE)


# -- the baselines --------------------------------------------------------------------------

def _pixels_softmax(random_state, quick, n_train):
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    from tinyplaces.preprocessing import ZCAWhitening
    from tinyplaces.recognition.recognizer import DEFAULT_C, PAPER, make_head

    # the whitening of the paper's row, beside which the report shows it
    return make_pipeline(ZCAWhitening(**PAPER["whitening_params"]), StandardScaler(),
                         make_head("softmax", C=DEFAULT_C["softmax"]))


def _pca_rbf_svm(random_state, quick, n_train):
    from sklearn.decomposition import PCA
    from sklearn.pipeline import make_pipeline
    from sklearn.svm import SVC

    n = 64 if n_train is None else max(1, min(64, n_train - 1))  # PCA needs n > components
    return make_pipeline(PCA(n_components=n, whiten=True, random_state=random_state),
                         SVC(kernel="rbf", C=1.0, gamma="scale"))


def _linear_svm_on(descriptor, random_state):
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    from tinyplaces.recognition.recognizer import make_head

    return make_pipeline(descriptor, StandardScaler(),
                         make_head("svm", max_iter=5000, random_state=random_state))


def _hog_linear_svm(random_state, quick, n_train):
    return _linear_svm_on(HOGDescriptor(), random_state)


def _gist_linear_svm(random_state, quick, n_train):
    return _linear_svm_on(GistDescriptor(), random_state)


def _sklearn_rbm_logistic(random_state, quick, n_train):
    from sklearn.linear_model import LogisticRegression
    from sklearn.neural_network import BernoulliRBM
    from sklearn.pipeline import make_pipeline

    # learning rate 0.05 and C = 100: 27.1 % on the dev split of the Places365 train/,
    # against 26.3 % at 0.01 and C = 1
    return make_pipeline(BernoulliRBM(n_components=256, learning_rate=0.05, batch_size=20,
                                      n_iter=5 if quick else 20, random_state=random_state),
                         LogisticRegression(C=100.0, max_iter=1000))


def _cnn(random_state, quick, n_train):
    from tinyplaces.recognition.cnn import TinyCNN

    return TinyCNN(n_epochs=10 if quick else 30, random_state=random_state)


# name -> (builder(random_state, quick, n_train) -> classifier, the module it needs or None)
BASELINES = {
    "pixels_softmax": (_pixels_softmax, None),
    "pca_rbf_svm": (_pca_rbf_svm, None),
    "hog_linear_svm": (_hog_linear_svm, "skimage"),
    "gist_linear_svm": (_gist_linear_svm, None),
    "sklearn_rbm_logistic": (_sklearn_rbm_logistic, None),
    "cnn": (_cnn, "torch"),
}
_EXTRA = {"skimage": "scikit-image (pip install 'tinyplaces[hog]')",
          "torch": "PyTorch (pip install 'tinyplaces[torch]')"}


def make_baseline(name, random_state=0, quick=False, n_train=None):
    """The unfitted classifier of baseline ``name`` (a key of :data:`BASELINES`), for
    ``n_train`` training frames (None: unknown; PCA keeps at most ``n_train - 1``
    components)."""
    if name not in BASELINES:
        raise InputError(f"Unknown baseline {name!r}; expected one of "
                         f"{', '.join(BASELINES)}.")
    return BASELINES[name][0](random_state, quick, n_train)


def _missing(name):
    """Why baseline ``name`` cannot run here (its extra is not installed), or None."""
    import importlib.util

    module = BASELINES[name][1]
    if module is not None and importlib.util.find_spec(module) is None:
        return f"skipped: needs {_EXTRA[module]}"
    return None


def run_baselines(tiny, labels, cells, *, names=None, sequence_ids=None, random_state=0,
                  quick=False, params=None):
    """Fit every baseline on each cell's training rows, score it on the cell's test rows.

    Parameters
    ----------
    tiny : ndarray of shape (n, 24, 32) or (n, 768)
        Tiny images of every frame, float32 in [0, 1] (or uint8 0..255): the protocol's.
    labels : array-like of shape (n,)
    cells : list of dict
        From :func:`tinyplaces.experiments.protocol.cold_cells` or ``folder_cells``.
    names : list of str or None, default=None
        Baselines to run (keys of :data:`BASELINES`); None: all.
    sequence_ids : array-like of shape (n,) or None, default=None
        Sequence of every frame (time order), for the CNN's time-contiguous held-out
        part; None: each cell's training rows are one sequence.
    random_state : int, default=0
    quick : bool, default=False
        Fewer epochs (CNN) and RBM iterations.
    params : dict or None, default=None
        Per baseline, parameters set on its classifier (``set_params``) after it is made,
        e.g. ``{"cnn": {"n_epochs": 2}}``; recorded in the results.

    Returns
    -------
    dict, JSON-able
        ``cells``: one entry per cell (``lab``, ``train_condition``, ``train_sequence``,
        ``n_train_frames``, ``n_test_frames``, and per baseline ``accuracy``,
        ``per_test_condition`` accuracies, ``fit_s``, ``predict_s``);
        ``summary``: per baseline the mean accuracy over cells, the total ``fit_s``, and
        ``predict_ms_per_frame``; for HOG and GIST also ``descriptor_s`` and
        ``descriptor_ms_per_frame``: their descriptors are computed once for all frames
        the cells use (they learn nothing), and a cell's ``fit_s`` / ``predict_s`` are
        then those of the classifier on them; ``skipped``: baseline -> why (a missing
        extra).
    """
    from tinyplaces._progress import report
    from tinyplaces.datasets import run_lengths

    tiny = np.asarray(tiny)
    if tiny.dtype == np.uint8:
        tiny = tiny.astype(np.float32) / np.float32(255)
    tiny = tiny.reshape(len(tiny), -1).astype(np.float32, copy=False)
    labels = np.asarray(labels)
    if len(labels) != len(tiny):
        raise InputError(f"labels has {len(labels)} entries for {len(tiny)} tiny images.")
    names = list(BASELINES) if names is None else list(names)
    for name in names:
        make_baseline(name)  # refuses an unknown name before any work
    skipped = {n: why for n in names if (why := _missing(n)) is not None}
    runnable = [n for n in names if n not in skipped]
    # A stateless descriptor (HOG, GIST) of a frame is the same in every cell: computed
    # once for every frame a cell uses, then each cell fits only the classifier on it.
    used = np.unique(np.concatenate([np.asarray(c["train"]) for c in cells]
                                    + [rows for c in cells for _, _, rows in c["tests"]]))
    described, descriptor_s = {}, {}
    for name in runnable:
        first = getattr(make_baseline(name), "steps", [(None, None)])[0][1]
        if isinstance(first, (HOGDescriptor, GistDescriptor)):
            report(f"baselines: {name} descriptors", 0, 1)
            t0 = time.perf_counter()
            D = first.transform(tiny[used])
            full = np.zeros((len(tiny), D.shape[1]), dtype=np.float32)
            full[used] = D
            described[name], descriptor_s[name] = full, time.perf_counter() - t0
    out_cells = []
    for i, cell in enumerate(cells):
        tr = np.asarray(cell["train"])
        te = np.concatenate([rows for _, _, rows in cell["tests"]])
        conds = np.concatenate([[c] * len(rows) for _, c, rows in cell["tests"]])
        entry = {"lab": cell["lab"], "train_condition": cell["train_condition"],
                 "train_sequence": cell["train_sequence"], "n_train_frames": int(len(tr)),
                 "n_test_frames": int(len(te)), "baselines": {}}
        for j, name in enumerate(runnable):
            report(f"baselines, cell {i + 1}/{len(cells)}", j, len(runnable))
            model = make_baseline(name, random_state, quick, len(tr))
            if (params or {}).get(name):
                model.set_params(**params[name])
            data = tiny
            if name in described:                  # the classifier on the descriptors
                model, data = model[1:], described[name]
            t0 = time.perf_counter()
            if name == "cnn":
                lengths = run_lengths(sequence_ids[tr]) if sequence_ids is not None else None
                model.fit(data[tr], labels[tr], lengths=lengths)
            else:
                model.fit(data[tr], labels[tr])
            fit_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            pred = model.predict(data[te])
            predict_s = time.perf_counter() - t0
            y = labels[te]
            entry["baselines"][name] = {
                "accuracy": accuracy(y, pred),
                "per_test_condition": {c: accuracy(y[conds == c], pred[conds == c])
                                       for c in dict.fromkeys(conds.tolist())},
                "fit_s": fit_s, "predict_s": predict_s}
        report(f"baselines, cell {i + 1}/{len(cells)}", len(runnable), len(runnable))
        out_cells.append(entry)
    summary = {}
    for name in runnable:
        rows = [c["baselines"][name] for c in out_cells]
        n_test = sum(c["n_test_frames"] for c in out_cells)
        summary[name] = {"accuracy": float(np.mean([r["accuracy"] for r in rows])),
                         "fit_s": float(sum(r["fit_s"] for r in rows)),
                         "predict_ms_per_frame": 1000 * sum(r["predict_s"] for r in rows)
                         / max(n_test, 1)}
        if name in descriptor_s:
            summary[name]["descriptor_s"] = descriptor_s[name]
            summary[name]["descriptor_ms_per_frame"] = 1000 * descriptor_s[name] / len(used)
    return {"cells": out_cells, "summary": summary, "skipped": skipped,
            "names": runnable, "random_state": int(random_state), "quick": bool(quick),
            "params": params or {}}
