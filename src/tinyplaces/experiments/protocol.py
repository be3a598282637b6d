"""The paper's protocol (Table 1) on tiny-image arrays, plus what the paper only proposed.

1. The DBN alphabet (tiny images -> ZCA whitening -> DBN) is learned **once, without
   labels**, from the training images (the union of every cell's training sequence).
2. Per lab and per training illumination (one *cell* of Table 1), the classifier is trained
   on **one** sequence of that illumination and tested on the **other** sequences of that
   lab (same part, i.e. same rooms) under each illumination.
3. Per cell and per test illumination are measured: softmax accuracy without threshold
   (``no_threshold``), the linear-SVM head on the same features (``svm``), the softmax with
   the confidence threshold (``threshold``: accuracy on accepted frames, with
   ``acceptance``), the forward HMM filter over each test sequence (``temporal``, plus
   ``temporal_threshold`` / ``temporal_acceptance``; ``temporal_scaled_likelihood`` is the
   same filter fed scaled likelihoods instead of posteriors, an ablation), the
   visit majority vote (``visit_vote_oracle``: each true room visit takes the majority
   of its single-frame decisions; it knows the true visits, so it is a reference, not a
   method nor an upper bound, see :func:`visit_vote`), and the same softmax on the
   whitened pixels without the DBN
   (``pixels_softmax``). Rates are pooled over frames; ``per_test_condition_mean``
   also gives each rate as the mean over the test illuminations, the statistic of the
   paper's Table 1 cells.
4. The accuracy-coverage curve pools every cell's test frames.
5. :func:`summarize` averages each rate over the cells, saying over how many: a cell
   where the threshold accepted nothing has no accuracy with threshold and is left out
   of that mean (and named in ``dropped_cells``).

Everything works on arrays already decoded (a tiny-image store), so each frame is decoded
once however many cells see it. Rendering is in :mod:`tinyplaces.experiments.report`.

Reference: A. Hasasneh, E. Frenoux, P. Tarroux, "Semantic Place Recognition based on Deep
Belief Networks and Tiny Images", ICINCO 2012; M. M. Ullah et al., ICRA 2008 (the COLD
protocol: train on one sequence, test on the others of the same lab).
"""

import time

import numpy as np
from sklearn.metrics import confusion_matrix
from sklearn.preprocessing import StandardScaler

from tinyplaces._progress import report
from tinyplaces.datasets import run_lengths
from tinyplaces.exceptions import InputError
from tinyplaces.experiments.alphabet import locality_summary
from tinyplaces.recognition.decision import (
    DEFAULT_THRESHOLD,
    accuracy,
    curve_from_confidence,
    decide,
    threshold_scores,
)
from tinyplaces.recognition.finetune import DEFAULT_FINE_TUNE
from tinyplaces.recognition.recognizer import DEFAULT_C, PlaceRecognizer, make_head
from tinyplaces.recognition.temporal import HMMFilter, check_lengths

__all__ = ["cell_name", "cold_cells", "folder_cells", "run_protocol", "settings_rows",
           "summarize", "visit_vote"]

_CONDITION_ORDER = {"cloudy": 0, "night": 1, "sunny": 2}


def visit_vote(y, pred, lengths=None):
    """Majority-vote reference for temporal integration: every *true* room visit (a run of
    equal labels ``y`` inside one sequence) takes the most frequent of the single-frame
    decisions ``pred`` over its frames (ties: the label sorted first).

    It cuts the visits with the true labels, so it is a reference, not a method: what
    voting inside perfectly known visits gives. It is not an upper bound: a visit whose
    majority is wrong scores 0 % even when some of its frames were right, so on some
    cells single frames or the HMM filter beat it.

    Parameters
    ----------
    y, pred : array-like of shape (n_frames,)
        True rooms (in time order within each sequence) and single-frame decisions.
    lengths : array-like of int, default=None
        Sequence lengths (hmmlearn's ``lengths``); visits never cross a sequence boundary.
        None: one sequence.

    Returns
    -------
    ndarray of shape (n_frames,)
    """
    y, pred = np.asarray(y), np.asarray(pred)
    if y.ndim != 1 or pred.shape != y.shape:
        raise InputError(f"visit_vote needs y and pred of the same 1-D shape; got "
                         f"{y.shape} and {pred.shape}.")
    out = pred.copy()
    t = 0
    for n in check_lengths(lengths, len(y)) if len(y) else []:
        cut = np.r_[0, np.cumsum(run_lengths(y[t:t + n]))] + t
        for a, b in zip(cut[:-1], cut[1:], strict=True):
            vals, counts = np.unique(pred[a:b], return_counts=True)
            out[a:b] = vals[counts.argmax()]
        t += n
    return out


def cold_cells(index):
    """The cells of Table 1 for a COLD-like frame index (real or simulated).

    Per lab and condition, the training sequence is the first (by name) sequence of that
    condition in that lab; the test sequences are all *other* sequences of that lab whose
    ``part`` (hence rooms) is the training sequence's.

    Parameters
    ----------
    index : tinyplaces.datasets.FrameIndex

    Returns
    -------
    list of dict
        ``lab``, ``train_condition``, ``train_sequence``, ``train`` (row indices) and
        ``tests``: list of ``(sequence_id, condition, row indices)``.
    """
    seq_ids = np.asarray(index["sequence_id"])
    labs, conds, parts = (np.asarray(index[c]) for c in ("lab", "condition", "part"))
    if not len(seq_ids):
        raise InputError("The frame index is empty: no frames to run the protocol on.")
    seqs = {}
    for s in dict.fromkeys(seq_ids.tolist()):
        rows = np.flatnonzero(seq_ids == s)
        seqs[s] = {"lab": labs[rows[0]], "condition": conds[rows[0]],
                   "part": parts[rows[0]], "rows": rows}
    cells = []
    for lab in sorted({v["lab"] for v in seqs.values()}):
        mine = {s: v for s, v in seqs.items() if v["lab"] == lab}
        for cond in sorted({v["condition"] for v in mine.values()},
                           key=lambda c: (_CONDITION_ORDER.get(c, 9), c)):
            train = sorted(s for s, v in mine.items() if v["condition"] == cond)[0]
            part = mine[train]["part"]
            tests = [(s, v["condition"], v["rows"]) for s, v in sorted(mine.items())
                     if s != train and v["part"] == part]
            if not tests:
                continue
            cells.append({"lab": lab, "train_condition": cond, "train_sequence": train,
                          "train": mine[train]["rows"], "tests": tests})
    if not cells:
        raise InputError("No cell of Table 1 can be formed: every lab needs at least two "
                         "sequences of the same part (one to train on, others to test on); "
                         f"found sequences {sorted(seqs)}.")
    return cells


def folder_cells(n_train, n_eval, name="folder", held="eval"):
    """The single cell of an image-folder data set: train on ``train/``, test on the
    folder's evaluation split ``held`` (``eval/``, ``test/``, ``val/`` or
    ``validation/``).

    Rows ``0 .. n_train-1`` are the training images and the next ``n_eval`` the test
    images (no illuminations, no time order).
    """
    return [{"lab": name, "train_condition": "", "train_sequence": "train",
             "train": np.arange(n_train),
             "tests": [(held, "", np.arange(n_train, n_train + n_eval))]}]


# The rates measured per cell (see the module docstring) and the gains, each the mean over
# the cells where both of its rates are measured of (first - second).
RATES = ("no_threshold", "svm", "threshold", "acceptance", "temporal", "temporal_threshold",
         "temporal_acceptance", "temporal_scaled_likelihood", "visit_vote_oracle",
         "pixels_softmax")
GAINS = {"threshold_gain": ("threshold", "no_threshold"),
         "temporal_gain": ("temporal", "no_threshold"),
         "visit_vote_gain": ("visit_vote_oracle", "no_threshold"),
         "svm_minus_softmax": ("svm", "no_threshold"),
         "dbn_minus_pixels": ("no_threshold", "pixels_softmax")}


def cell_name(cell):
    """``"<lab> trained on <condition>"`` (``train/`` for an image folder's cell)."""
    return f"{cell['lab']} trained on {cell['train_condition'] or 'train/'}"


def _rates(y, proba, classes, svm_pred, pix_pred, hmm_proba, threshold, hmm_scaled=None,
           vote_pred=None):
    pred = np.asarray(classes)[proba.argmax(axis=1)]
    thr_acc, accept = threshold_scores(y, proba, classes, threshold)
    out = {"n_frames": int(len(y)), "no_threshold": accuracy(y, pred),
           "svm": accuracy(y, svm_pred), "threshold": thr_acc, "acceptance": accept,
           "temporal": None, "temporal_threshold": None, "temporal_acceptance": None,
           "pixels_softmax": accuracy(y, pix_pred)}
    if hmm_proba is not None:
        out["temporal"] = accuracy(y, np.asarray(classes)[hmm_proba.argmax(axis=1)])
        out["temporal_threshold"], out["temporal_acceptance"] = threshold_scores(
            y, hmm_proba, classes, threshold)
    if vote_pred is not None:
        out["visit_vote_oracle"] = accuracy(y, vote_pred)
    if hmm_scaled is not None:
        out["temporal_scaled_likelihood"] = accuracy(
            y, np.asarray(classes)[hmm_scaled.argmax(axis=1)])
    return out


def _mean(values):
    """Mean of the measured values: ``(mean or None, how many, positions left out)``.

    None is "not measured" (e.g. no HMM filter on image folders) and is not counted; NaN
    is "measured, but undefined" (nothing accepted by the threshold) and is left out of
    the mean, its position returned so that it can be named.
    """
    kept, dropped = [], []
    for i, v in enumerate(values):
        if v is None:
            continue
        if np.isfinite(v):
            kept.append(v)
        else:
            dropped.append(i)
    return (float(np.mean(kept)) if kept else None), len(kept), dropped


def run_protocol(tiny, labels, cells, *, sequence_ids=None, temporal=True,
                 hidden_layer_sizes=(256, 128), n_iter=100, batch_size=100,
                 dbn_params=None, backend="numpy", C=None, svm_C=None,
                 whitening_params=None,
                 max_iter=1000, threshold=DEFAULT_THRESHOLD, smoothing=1.0, max_dbn_frames=None,
                 random_state=0):
    """Run the paper's protocol on decoded tiny images.

    Progress is reported through :func:`tinyplaces._progress.report`: the alphabet's
    training (the DBN reports its epochs), the features of every frame, and the cells
    done.

    Parameters
    ----------
    tiny : ndarray of shape (n, 24, 32) or (n, 768)
        Tiny images of every frame, float32 in [0, 1] (or uint8 0..255).
    labels : array-like of shape (n,)
        Room (category) label of every frame.
    cells : list of dict
        From :func:`cold_cells` or :func:`folder_cells`.
    sequence_ids : array-like of shape (n,), default=None
        Sequence of every frame, in time order, for the HMM filter's ``lengths``.
    temporal : bool, default=True
        Run the HMM filter (needs time order; False for unordered image folders).
    hidden_layer_sizes, n_iter, batch_size, dbn_params, backend
        DBN settings, see :class:`tinyplaces.PlaceRecognizer`.
    C : float or None, default=None
        Inverse L2 penalty of the softmax heads (on DBN features and on pixels); None:
        ``recognizer.DEFAULT_C["softmax"]``.
    svm_C : float or None, default=None
        Inverse L2 penalty of the SVM head; None: ``recognizer.DEFAULT_C["svm"]`` (see
        there why it is smaller than the softmax's).
    max_iter : int, default=1000
        Iterations of the classifiers' solvers.
    whitening_params : dict or None
        See :class:`tinyplaces.PlaceRecognizer` (None: ``recognizer.DEFAULT_WHITENING``).
    threshold : float, default=DEFAULT_THRESHOLD (0.55, the paper's)
    smoothing : float, default=1.0
        Additive smoothing of the HMM's transition counts.
    max_dbn_frames : int or None, default=None
        Learn the alphabet on at most this many training frames (evenly spaced); None: all.
    random_state : int, default=0

    Returns
    -------
    results : dict
        JSON-able: ``table1`` (one entry per cell), ``coverage``, ``summary`` (see
        :func:`summarize`), ``timings``, ``dbn`` (with ``locality``: the first layer's
        median filter spread beside random filters', see
        :func:`tinyplaces.experiments.alphabet.locality_summary`). The caller adds
        ``data``, ``config``, ``seeds`` and ``versions``.
    artifacts : dict
        ``filters`` (first-layer weights, (n_hidden, 768)), ``recognizer`` (the feature
        part, fitted) and ``predictions``: per cell, ``rows`` (test rows, (m,)),
        ``classes`` (k,), ``proba`` (m, k) softmax probabilities, ``svm`` and ``pixels``
        (m,) decisions, and with the filter ``temporal`` and ``temporal_scaled`` (m, k)
        filtered probabilities and ``visit_vote`` (m,).
    """
    C = DEFAULT_C["softmax"] if C is None else C
    svm_C = DEFAULT_C["svm"] if svm_C is None else svm_C
    tiny, labels = _as_tiny(tiny), np.asarray(labels)
    if len(labels) != len(tiny):
        raise InputError(f"labels has {len(labels)} entries for {len(tiny)} tiny images.")
    timings = {}

    # 1. the alphabet, once, without labels, on the training images
    t0 = time.perf_counter()
    train_rows = _alphabet_rows(cells, max_dbn_frames)
    # the DBN reports its epochs as stages of their own; this one times the whitening
    report(f"whitening {len(train_rows)} training frames (then the DBN)")
    rec = PlaceRecognizer(hidden_layer_sizes=hidden_layer_sizes, n_iter=n_iter,
                          batch_size=batch_size, dbn_params=dbn_params, backend=backend,
                          whitening_params=whitening_params, C=C, max_iter=max_iter,
                          threshold=threshold, augment="none",   # the paper's frames
                          random_state=random_state)
    rec.fit_features(tiny[train_rows])
    timings["dbn_fit_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    stage = f"features of all {len(tiny)} frames"
    report(stage, 0, 1)
    W = rec.pipeline_[:2].transform(tiny)            # (n, 768) whitened pixels
    F = rec.pipeline_[2:-1].transform(W)             # (n, d) DBN features, standardised
    W = StandardScaler().fit(W[train_rows]).transform(W)  # same standardisation for pixels
    report(stage, 1, 1)
    timings["features_s"] = time.perf_counter() - t0

    table, predictions, conf_all, correct_all = [], [], [], []
    t0 = time.perf_counter()
    stage = f"classifiers of the {len(cells)} cells (train, test)"
    report(stage, 0, len(cells))
    for i, cell in enumerate(cells):
        tr = cell["train"]
        te = np.concatenate([rows for _, _, rows in cell["tests"]])
        # the classifiers see the training rows only (tests/experiments/test_protocol.py
        # permutes the test rows' labels and checks that no probability moves)
        soft = make_head("softmax", C=C, max_iter=max_iter).fit(F[tr], labels[tr])
        svm = make_head("svm", C=svm_C, max_iter=max_iter,
                        random_state=random_state).fit(F[tr], labels[tr])
        pix = make_head("softmax", C=C, max_iter=max_iter).fit(W[tr], labels[tr])
        classes = soft.classes_
        hmm = hmm_scaled = None
        if temporal:
            tr_lengths = run_lengths(sequence_ids[tr]) if sequence_ids is not None else None
            hmm = HMMFilter(smoothing=smoothing, classes=classes).fit(labels[tr], tr_lengths)
            hmm_scaled = HMMFilter(smoothing=smoothing, emission="scaled",
                                   classes=classes).fit(labels[tr], tr_lengths)
        conds = np.concatenate([[c] * len(rows) for _, c, rows in cell["tests"]])
        y = labels[te]
        proba = soft.predict_proba(F[te])
        svm_pred, pix_pred = svm.predict(F[te]), pix.predict(W[te])
        hmm_proba = scaled_proba = vote = None
        if hmm is not None:
            lengths = np.concatenate([run_lengths(sequence_ids[rows]) if sequence_ids is not None
                                      else [len(rows)] for _, _, rows in cell["tests"]])
            hmm_proba = hmm.predict_proba(proba, lengths)
            scaled_proba = hmm_scaled.predict_proba(proba, lengths)
            vote = visit_vote(y, classes[proba.argmax(axis=1)], lengths)
        entry = {"lab": cell["lab"], "train_condition": cell["train_condition"],
                 "train_sequence": cell["train_sequence"], "n_train_frames": int(len(tr)),
                 "test_sequences": [s for s, _, _ in cell["tests"]]}
        entry.update(_rates(y, proba, classes, svm_pred, pix_pred, hmm_proba, threshold,
                            scaled_proba, vote))
        entry["per_test_condition"] = {}
        for c in sorted(set(conds.tolist()), key=lambda c: (_CONDITION_ORDER.get(c, 9), c)):
            m = conds == c
            entry["per_test_condition"][c] = _rates(
                y[m], proba[m], classes, svm_pred[m], pix_pred[m],
                None if hmm_proba is None else hmm_proba[m], threshold,
                None if scaled_proba is None else scaled_proba[m],
                None if vote is None else vote[m])
        entry["per_test_condition_mean"] = _condition_means(entry["per_test_condition"])
        pred = decide(proba, classes, threshold=None)
        cm_labels = sorted(set(classes.tolist()) | set(y.tolist()))
        entry["confusion"] = {"labels": cm_labels,
                              "matrix": confusion_matrix(y, pred, labels=cm_labels).tolist()}
        table.append(entry)
        predictions.append({"rows": te, "classes": classes, "proba": proba, "svm": svm_pred,
                            "pixels": pix_pred, "temporal": hmm_proba,
                            "temporal_scaled": scaled_proba, "visit_vote": vote})
        conf_all.append(proba.max(axis=1))
        correct_all.append(pred == y)
        report(stage, i + 1, len(cells))
    timings["cells_s"] = time.perf_counter() - t0

    curve = curve_from_confidence(np.concatenate(conf_all), np.concatenate(correct_all))
    keep = np.unique(np.linspace(0, len(curve["thresholds"]) - 1, 400).round().astype(int))
    curve = {k: v[keep].tolist() for k, v in curve.items()}
    filters = _first_layer(rec)
    return ({"table1": table, "coverage": curve, "summary": summarize(table),
             "timings": timings,
             "dbn": {"n_training_frames": int(len(train_rows)),
                     "hidden_layer_sizes": [int(h) for h in hidden_layer_sizes],
                     "n_iter": int(n_iter),
                     "locality": None if filters is None else locality_summary(filters)}},
            {"filters": filters, "recognizer": rec, "predictions": predictions})


def _as_tiny(tiny):
    """Tiny images as (n, 768) float32 in [0, 1] (uint8 0..255 scaled)."""
    tiny = np.asarray(tiny)
    if tiny.dtype == np.uint8:
        tiny = tiny.astype(np.float32) / 255.0
    return tiny.reshape(len(tiny), -1).astype(np.float32, copy=False)


def _alphabet_rows(cells, max_dbn_frames):
    """The rows the alphabet learns from: every cell's training rows, at most
    ``max_dbn_frames`` of them (evenly spaced)."""
    train_rows = np.unique(np.concatenate([c["train"] for c in cells]))
    if max_dbn_frames is not None and len(train_rows) > max_dbn_frames:
        train_rows = train_rows[np.linspace(0, len(train_rows) - 1, max_dbn_frames)
                                .round().astype(int)]
    return train_rows


def _condition_means(per_condition):
    """Each measured rate as the mean over the test illuminations (how the paper's Table 1
    states a cell), with ``n_conditions`` (over how many it was taken) and
    ``dropped_conditions`` (where it is undefined: nothing accepted by the threshold)."""
    columns = {k: [per.get(k) for per in per_condition.values()] for k in RATES}
    means, n, dropped = _means(list(per_condition), {
        k: v for k, v in columns.items() if any(x is not None for x in v)})
    return {**means, "n_conditions": n, "dropped_conditions": dropped}


def _means(names, columns):
    """:func:`_mean` of each column (key -> one value per name): the means, how many
    values each is over, and the names left out of each (only keys that left some out)."""
    means, counts, dropped = {}, {}, {}
    for k, values in columns.items():
        means[k], counts[k], out = _mean(values)
        if out:
            dropped[k] = [names[i] for i in out]
    return means, counts, dropped


def _first_layer(rec):
    dbn = rec.pipeline_.named_steps.get("dbn")
    return None if dbn is None else np.asarray(dbn.layers_[0].components_)


def summarize(table):
    """Means over cells, over how many cells each is taken, and the gains.

    Parameters
    ----------
    table : list of dict
        ``results["table1"]``.

    Returns
    -------
    dict
        Each rate of :data:`RATES`: its mean over the cells where it was measured (None
        where no cell measured it); each gain of :data:`GAINS`: the mean over the cells
        where both its rates are measured of their difference; ``n_cells`` (rate or gain
        -> how many cells its mean is over), ``n_cells_total``, ``dropped_cells`` (rate
        or gain -> the cells left out because the value is undefined there, e.g. the
        threshold accepted nothing; only rates with such cells) and
        ``per_test_condition_mean``: the rates as the paper states its cells (mean over
        the test illuminations), averaged over the cells, with their own ``n_cells``.
    """
    names = [cell_name(c) for c in table]
    columns = {k: [c.get(k) for c in table] for k in RATES}
    columns.update({k: [None if c.get(a) is None or c.get(b) is None else c[a] - c[b]
                        for c in table] for k, (a, b) in GAINS.items()})
    s, n_cells, dropped = _means(names, columns)
    s.update(n_cells=n_cells, n_cells_total=len(table), dropped_cells=dropped)
    means, n_cells, dropped = _means(names, {
        k: [c.get("per_test_condition_mean", {}).get(k) for c in table]
        for k in ("no_threshold", "svm", "threshold", "acceptance")})
    s["per_test_condition_mean"] = {**means, "n_cells": n_cells, "dropped_cells": dropped}
    return s


def settings_rows(tiny, labels, cells, settings, *, sequence_ids=None, paper=None, C=None,
                  max_iter=1000, threshold=DEFAULT_THRESHOLD, max_dbn_frames=None,
                  backend="numpy", fine_tune_params=None, random_state=0):
    """The paper's settings beside the recommended ones and the fine-tuned DBN, per cell.

    One alphabet is learned with ``settings`` (as :func:`run_protocol` learns its own:
    once, without labels, on the training frames); per cell, on the cell's training run
    only, the softmax on it gives the ``"recommended"`` row (the recommended alphabet's
    softmax alone, ``fine_tune=False``), and the DBN and the softmax fine-tuned together
    by back-propagation (``PlaceRecognizer(fine_tune=True)``: early stopping on
    time-contiguous blocks of that run held out from training; what the default
    ``PlaceRecognizer()`` does from 1,000 training frames) the ``"fine_tuned"`` row;
    ``"pixels"`` is the same softmax on the pixels whitened as the recommended alphabet
    whitens them. ``paper`` (the results of :func:`run_protocol`
    with the paper's settings) gives the ``"paper"`` row and its pixels
    (``"paper_pixels"``, whitened as the paper's run whitens them).

    Parameters
    ----------
    tiny, labels, cells, sequence_ids, C, max_iter, threshold, max_dbn_frames, backend
        As for :func:`run_protocol`.
    settings : dict
        ``hidden_layer_sizes``, ``n_iter``, ``batch_size``, ``whitening_params``,
        ``dbn_params`` (e.g. ``recognizer.RECOMMENDED``).
    paper : dict or None
        The results of :func:`run_protocol` with the paper's settings.
    fine_tune_params : dict or None
        See :class:`~tinyplaces.PlaceRecognizer`.
    random_state : int, default=0

    Returns
    -------
    results : dict
        JSON-able: ``cells``: per cell ``lab``, ``train_condition`` and for each row its
        ``no_threshold``, ``threshold``, ``acceptance`` (pooled over the test frames),
        ``per_test_condition_mean`` (the mean over the test illuminations of
        ``no_threshold``) and, for the fine-tuned row, ``train_s``, ``best_epoch`` and
        ``first_layer_median_spread`` (of the cell's fine-tuned first layer);
        ``summary``: the mean of each over the cells (as :func:`summarize` takes it);
        ``timings``: ``recommended_dbn_fit_s`` (the alphabet), ``recommended_cells_s``,
        ``fine_tune_cells_s``; ``settings``: what was run.
    artifacts : dict
        ``proba``: per cell, the test rows' probabilities (m, k) of each row
        (``"recommended"``, ``"fine_tuned"``, ``"pixels"``), in the order of the cell's
        test rows; ``filters``: the recommended alphabet's first-layer features
        (n_hidden, 768), for its Figure 2.
    """
    C = DEFAULT_C["softmax"] if C is None else C
    tiny, labels = _as_tiny(tiny), np.asarray(labels)
    t0 = time.perf_counter()
    train_rows = _alphabet_rows(cells, max_dbn_frames)
    report(f"the recommended alphabet on {len(train_rows)} training frames")
    rec = PlaceRecognizer(**settings, backend=backend, C=C, max_iter=max_iter,
                          threshold=threshold, fine_tune_params=fine_tune_params,
                          random_state=random_state).fit_features(tiny[train_rows])
    timings = {"recommended_dbn_fit_s": time.perf_counter() - t0,
               "recommended_cells_s": 0.0, "fine_tune_cells_s": 0.0}
    # the alphabet's own features, before any cell fine-tunes a copy of its DBN (until
    # the sixth session they were read after the loop: the last cell's fine-tuned DBN)
    filters = _first_layer(rec)
    W = rec.pipeline_[:2].transform(tiny)                          # (n, 768) whitened
    W = StandardScaler().fit(W[train_rows]).transform(W)
    out, probas = [], []
    stage = f"recommended and fine-tuned rows of the {len(cells)} cells"
    report(stage, 0, len(cells))
    for i, cell in enumerate(cells):
        tr = cell["train"]
        te = np.concatenate([rows for _, _, rows in cell["tests"]])
        conds = np.concatenate([[c] * len(rows) for _, c, rows in cell["tests"]])
        lengths = run_lengths(sequence_ids[tr]) if sequence_ids is not None else None
        if lengths is None or len(lengths) == len(tr):   # photographs: no time order
            lengths = np.ones(len(tr), dtype=int)
        entry = {"lab": cell["lab"], "train_condition": cell["train_condition"]}
        probas.append({})
        for name, tune in (("recommended", False), ("fine_tuned", True)):
            t1 = time.perf_counter()
            rec.set_params(fine_tune=tune).fit_head(tiny[tr], labels[tr], lengths)
            proba = probas[-1][name] = rec.predict_proba(tiny[te])
            dt = time.perf_counter() - t1
            timings["fine_tune_cells_s" if tune else "recommended_cells_s"] += dt
            entry[name] = _row_rates(labels[te], proba, rec.classes_, conds, threshold)
            entry[name]["train_s"] = dt
            if tune:
                entry[name]["best_epoch"] = rec.fine_tune_history_["best_epoch"]
                entry[name]["first_layer_median_spread"] = locality_summary(
                    _first_layer(rec))["median_spread"]
        pix = make_head("softmax", C=C, max_iter=max_iter).fit(W[tr], labels[tr])
        probas[-1]["pixels"] = pix.predict_proba(W[te])
        entry["pixels"] = _row_rates(labels[te], probas[-1]["pixels"], pix.classes_, conds,
                                     threshold)
        if paper is not None:
            p = paper["table1"][i]
            entry["paper"] = {k: p[k] for k in ("no_threshold", "threshold", "acceptance")}
            entry["paper"]["per_test_condition_mean"] = \
                p["per_test_condition_mean"]["no_threshold"]
            entry["paper_pixels"] = {"no_threshold": p["pixels_softmax"],
                                     "per_test_condition_mean":
                                     p["per_test_condition_mean"]["pixels_softmax"]}
        out.append(entry)
        report(stage, i + 1, len(cells))
    rows = [r for r in ("paper", "recommended", "fine_tuned", "pixels", "paper_pixels")
            if r in out[0]]
    summary = {r: {k: _mean([c[r].get(k) for c in out])[0]
                   for k in ("no_threshold", "threshold", "acceptance",
                             "per_test_condition_mean")} for r in rows}
    summary["n_cells"] = len(out)
    return ({"cells": out, "summary": summary, "timings": timings,
             "settings": {"recommended": _jsonable(settings),
                          "fine_tune_params": {**DEFAULT_FINE_TUNE,
                                               **(fine_tune_params or {})}},
             "dbn": {"n_training_frames": int(len(train_rows)),
                     "locality": locality_summary(filters),
                     "fine_tuned_median_spread": float(np.median(
                         [c["fine_tuned"]["first_layer_median_spread"] for c in out]))}},
            {"proba": probas, "filters": filters})


def _row_rates(y, proba, classes, conds, threshold):
    """No-threshold accuracy, accuracy with threshold and acceptance, pooled over the
    test frames, and the no-threshold accuracy as the mean over test illuminations."""
    pred = np.asarray(classes)[proba.argmax(axis=1)]
    thr_acc, accept = threshold_scores(y, proba, classes, threshold)
    per_cond = [accuracy(y[conds == c], pred[conds == c]) for c in dict.fromkeys(conds)]
    return {"no_threshold": accuracy(y, pred), "threshold": thr_acc, "acceptance": accept,
            "per_test_condition_mean": float(np.mean(per_cond))}


def _jsonable(settings):
    """Settings with tuples as lists (JSON)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in settings.items()}
