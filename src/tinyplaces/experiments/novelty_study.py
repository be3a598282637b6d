"""Knowing when it does not know: calibration, false-novel rate, camera faults, open set.

On the protocol's cells (:mod:`tinyplaces.experiments.protocol`), with the alphabet the
protocol learned (its recognizer carries the novelty model):

- :func:`run_calibration`: the expected calibration error (15 bins) of each cell's
  softmax and pooled, and the confidence threshold's gain and acceptance, for the raw
  softmax (the protocol's) and for the softmax with a temperature fitted on held-out
  blocks of the cell's training run
  (:func:`tinyplaces.recognition.calibration.fit_with_temperature`: the same as
  ``PlaceRecognizer(calibration="temperature")``).
- :func:`run_false_novel`: the share of each test illumination's normal frames called
  novel.
- :func:`run_fault_suite`: per camera fault (:mod:`tinyplaces.experiments.faults`, made
  from each cell's test frames), the share of faulty frames answered novel or unknown by
  the cell's softmax at the threshold.
- :func:`run_novelty`: all of them (and :func:`tinyplaces.experiments.openset.run_openset`
  when asked), one results dict for ``results.json``.
"""

import numpy as np
from scipy.special import softmax

from tinyplaces.datasets import run_lengths
from tinyplaces.experiments.faults import camera_faults
from tinyplaces.recognition.calibration import (
    N_BINS,
    expected_calibration_error,
    fit_with_temperature,
    head_logits,
    reliability_diagram,
)
from tinyplaces.recognition.decision import DEFAULT_THRESHOLD, threshold_scores
from tinyplaces.recognition.recognizer import DEFAULT_C, make_head

__all__ = ["run_calibration", "run_false_novel", "run_fault_suite", "run_novelty"]

_CONDITION_ORDER = {"cloudy": 0, "night": 1, "sunny": 2}


def _flat(tiny):
    tiny = np.asarray(tiny)
    if tiny.dtype == np.uint8:
        tiny = tiny.astype(np.float32) / 255
    return tiny.reshape(len(tiny), -1).astype(np.float32, copy=False)


def _tests(cell):
    te = np.concatenate([rows for _, _, rows in cell["tests"]])
    conds = np.concatenate([[c] * len(rows) for _, c, rows in cell["tests"]])
    return te, conds


def _diagram(conf, correct):
    d = reliability_diagram(conf, correct)
    return {k: [None if not np.isfinite(v) else float(v) for v in d[k]]
            if k != "count" else d[k].tolist() for k in d}


def run_calibration(features, labels, cells, *, sequence_ids=None, C=None, max_iter=1000,
                    threshold=DEFAULT_THRESHOLD):
    """ECE and the threshold's gain and acceptance, raw and with a temperature.

    Parameters
    ----------
    features : ndarray of shape (n, d)
        The protocol's standardised DBN features of every frame.
    labels : array-like of shape (n,)
    cells : list of dict
        From :func:`~tinyplaces.experiments.protocol.cold_cells` or ``folder_cells``.
    sequence_ids : array-like of shape (n,) or None
        Sequence of every frame (time order) for the held-out blocks; None: every frame
        its own sequence (photographs).
    C, max_iter, threshold
        The softmax head's settings and the confidence threshold.

    Returns
    -------
    dict
        ``cells``: per cell ``raw`` and ``temperature`` (``ece``, ``no_threshold``,
        ``threshold``, ``acceptance``, ``threshold_gain``; ``temperature`` also the fitted
        ``T``); ``pooled``: pooled ECE and mean rates of both; ``reliability``: the pooled
        reliability diagrams; ``n_bins``.
    """
    F = np.asarray(features)
    labels = np.asarray(labels)
    C = DEFAULT_C["softmax"] if C is None else C
    out_cells, pooled = [], {"raw": ([], []), "temperature": ([], [])}
    for cell in cells:
        tr = cell["train"]
        te, _ = _tests(cell)
        y = labels[te]
        lengths = (run_lengths(np.asarray(sequence_ids)[tr]) if sequence_ids is not None
                   else np.ones(len(tr), dtype=np.int64))
        raw = make_head("softmax", C=C, max_iter=max_iter).fit(F[tr], labels[tr])
        cal, t = fit_with_temperature(make_head("softmax", C=C, max_iter=max_iter),
                                      F[tr], labels[tr], lengths)
        entry = {"lab": cell["lab"], "train_condition": cell["train_condition"]}
        for name, P, classes in (
                ("raw", raw.predict_proba(F[te]), raw.classes_),
                ("temperature", softmax(head_logits(cal, F[te]) / t, axis=1), cal.classes_)):
            conf, right = P.max(axis=1), classes[P.argmax(axis=1)] == y
            acc, accept = threshold_scores(y, P, classes, threshold)
            entry[name] = {"ece": expected_calibration_error(conf, right),
                           "no_threshold": float(right.mean()), "threshold": acc,
                           "acceptance": accept, "threshold_gain": acc - right.mean()}
            pooled[name][0].append(conf)
            pooled[name][1].append(right)
        entry["temperature"]["T"] = t
        out_cells.append(entry)
    summary, diagrams = {}, {}
    for name, (conf, right) in pooled.items():
        conf, right = np.concatenate(conf), np.concatenate(right)
        rates = {k: [c[name][k] for c in out_cells] for k in
                 ("ece", "no_threshold", "threshold", "acceptance", "threshold_gain")}
        summary[name] = {"pooled_ece": expected_calibration_error(conf, right),
                         **{f"mean_{k}": float(np.nanmean(v)) for k, v in rates.items()}}
        diagrams[name] = _diagram(conf, right)
    return {"cells": out_cells, "pooled": summary, "reliability": diagrams,
            "n_bins": N_BINS, "threshold": threshold}


def run_false_novel(recognizer, tiny, cells, conditions=None, seen=None):
    """Share of the protocol's normal test frames called novel, per test illumination.

    Each test frame counts once however many cells test on it. ``seen`` (bool, (n,)):
    the frames the alphabet was learned on; the rates on the others (``new_runs``) are
    given too.

    Returns
    -------
    dict
        ``all`` and per condition: ``{"rate", "n_frames", "rate_new_runs"}``;
        ``scores``: the novelty scores of the test frames (for the histogram, not JSON).
    """
    tiny = _flat(tiny)
    te = np.unique(np.concatenate([_tests(c)[0] for c in cells]))
    score = recognizer.novelty_score(tiny[te])
    novel = score > recognizer.novelty_threshold_
    conds = (np.asarray(conditions)[te] if conditions is not None
             else np.full(len(te), ""))
    new = ~np.asarray(seen)[te] if seen is not None else np.ones(len(te), dtype=bool)

    def rates(m):
        return {"rate": float(novel[m].mean()), "n_frames": int(m.sum()),
                "rate_new_runs": float(novel[m & new].mean()) if (m & new).any() else None}

    out = {"all": rates(np.ones(len(te), dtype=bool))}
    for c in sorted(set(conds.tolist()) - {""}, key=lambda c: (_CONDITION_ORDER.get(c, 9), c)):
        out[c] = rates(conds == c)
    return out, score


def run_fault_suite(recognizer, features_of, tiny, labels, cells, *, features=None,
                    other=None, per_cell=200, C=None, max_iter=1000,
                    threshold=DEFAULT_THRESHOLD, random_state=0):
    """Per camera fault, the share of faulty frames answered novel or unknown.

    The faults are made from ``per_cell`` evenly spaced test frames of each cell and
    answered by that cell's softmax (trained as in the protocol) and the recognizer's
    novelty model.

    Parameters
    ----------
    recognizer : PlaceRecognizer
        With the protocol's alphabet and its novelty model.
    features_of : callable
        Tiny images (n, 768) -> the protocol's standardised features (n, d).
    tiny, labels, cells
        As for the protocol.
    features : ndarray of shape (n, d) or None
        ``features_of(tiny)`` when the caller has it (the heads' training features).
    other : ndarray of shape (m, 24, 32) or None
        Tiny images of another data set (the ``other_dataset`` fault).

    Returns
    -------
    dict
        Fault -> ``{"novel_or_unknown", "novel", "unknown", "n_frames"}``; and the
        novelty scores of the faulty frames (fault -> (n,) array, for the histogram).
    """
    tiny = _flat(tiny)
    labels = np.asarray(labels)
    C = DEFAULT_C["softmax"] if C is None else C
    counts, scores = {}, {}
    for i, cell in enumerate(cells):
        tr = cell["train"]
        F_tr = features_of(tiny[tr]) if features is None else features[tr]
        head = make_head("softmax", C=C, max_iter=max_iter).fit(F_tr, labels[tr])
        te, _ = _tests(cell)
        others = None if other is None else _flat(other)[i::len(cells)]
        faults = camera_faults(tiny[te], other=others, max_frames=per_cell,
                               random_state=random_state + i)
        for name, frames in faults.items():
            frames = frames.reshape(len(frames), -1)
            s = recognizer.novelty_score(frames)
            novel = s > recognizer.novelty_threshold_
            unsure = head.predict_proba(features_of(frames)).max(axis=1) < threshold
            c = counts.setdefault(name, np.zeros(4, dtype=np.int64))
            c += [int((novel | unsure).sum()), int(novel.sum()), int(unsure.sum()),
                  len(frames)]
            scores.setdefault(name, []).append(s)
    out = {name: {"novel_or_unknown": float(c[0] / c[3]), "novel": float(c[1] / c[3]),
                  "unknown": float(c[2] / c[3]), "n_frames": int(c[3])}
           for name, c in counts.items()}
    return out, {name: np.concatenate(s) for name, s in scores.items()}


def run_novelty(recognizer, tiny, labels, cells, *, sequence_ids=None, conditions=None,
                seen=None, other=None, openset=None, C=None, max_iter=1000,
                threshold=DEFAULT_THRESHOLD, random_state=0):
    """Calibration, false-novel rate, camera faults and (optionally) the open set.

    Parameters
    ----------
    recognizer : PlaceRecognizer
        The protocol's alphabet (``run_protocol``'s ``artifacts["recognizer"]``).
    tiny, labels, cells, sequence_ids
        As for the protocol.
    conditions : array-like of shape (n,) or None
        Illumination of every frame (false-novel rate per illumination).
    seen : array-like of bool, shape (n,), or None
        Frames the alphabet was learned on.
    other : ndarray or None
        Tiny images of another data set for the ``other_dataset`` fault.
    openset : dict or None
        Keyword arguments of :func:`tinyplaces.experiments.openset.run_openset` (DBN
        settings); None: the open-set protocol is not run.

    Returns
    -------
    results : dict
        JSON-able: ``calibration``, ``false_novel``, ``faults``, ``openset`` (or None),
        ``novelty_threshold``, ``novelty_quantile``, ``novelty_ranking`` (how the
        frames under the cut are ranked: the detector's ``below_cut_``).
    scores : dict
        Novelty scores divided by the cut, for the histogram: ``normal``, ``faults``
        (name -> array), ``openset`` (``novel``/``known``) when run.
    """
    tiny = _flat(tiny)

    def features_of(T):
        return recognizer.transform(T)

    F = features_of(tiny)
    calibration = run_calibration(F, labels, cells, sequence_ids=sequence_ids, C=C,
                                  max_iter=max_iter, threshold=threshold)
    false_novel, normal = run_false_novel(recognizer, tiny, cells, conditions, seen)
    faults, fault_scores = run_fault_suite(recognizer, features_of, tiny, labels, cells,
                                           features=F, other=other, C=C, max_iter=max_iter,
                                           threshold=threshold, random_state=random_state)
    cut = recognizer.novelty_threshold_
    scores = {"normal": normal / cut, "faults": {k: v / cut for k, v in fault_scores.items()}}
    open_results = None
    if openset is not None:
        from tinyplaces.experiments.openset import run_openset

        open_results, scores["openset"] = run_openset(
            tiny, labels, cells, C=C, max_iter=max_iter, threshold=threshold,
            novelty_quantile=recognizer.novelty_quantile, random_state=random_state,
            **openset)
    return ({"calibration": calibration, "false_novel": false_novel, "faults": faults,
             "openset": open_results, "novelty_threshold": float(cut),
             "novelty_quantile": float(recognizer.novelty_quantile),
             "novelty_ranking": str(getattr(recognizer.novelty_, "below_cut_", "max"))},
            scores)
