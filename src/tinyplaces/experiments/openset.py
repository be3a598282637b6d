"""Open-set protocol: leave one room out, and ask whether its frames are called novel.

For every room ``R`` of the data (a category: ``CR``, ``2PO``, ...):

1. The alphabet (tiny images -> whitening -> DBN) and the novelty model are learned,
   without labels, from every cell's training frames **except R's**, exactly as the
   protocol learns them from all training frames.
2. Each cell of a lab that has ``R`` trains its softmax on its training run without
   ``R``'s frames and is tested on its usual test runs: ``R``'s frames there are the
   novel ones, the other rooms' frames the known ones.
3. Measured per cell and averaged per room: the AUROC of separating novel from known
   frames by :meth:`PlaceRecognizer.novelty_score` and by the peer's score, one minus
   the top softmax probability (Hendrycks & Gimpel 2017), and by two scores that know
   the classes, in the softmax's features: the energy of its logits (Liu et al. 2020)
   and the Mahalanobis distance to the nearest class mean with a shared covariance (Lee
   et al. 2018); at the recognizer's cut, the
   share of ``R``'s frames called novel, the share of known frames called novel, and the
   accuracy on the known rooms when novel answers count as errors.

The AUROC is also given on the test runs the alphabet never saw (the protocol lets it see
the other illuminations' training runs, unlabelled, which makes known frames look more
familiar than a new run's).

References: D. Hendrycks, K. Gimpel, "A baseline for detecting misclassified and
out-of-distribution examples in neural networks", ICLR 2017; those of
:mod:`tinyplaces.recognition.novelty` for the energy and Mahalanobis scores.
"""

import numpy as np
from sklearn.metrics import roc_auc_score

from tinyplaces._progress import report
from tinyplaces.recognition.calibration import head_logits
from tinyplaces.recognition.decision import DEFAULT_THRESHOLD
from tinyplaces.recognition.novelty import ClassMahalanobis, energy_score
from tinyplaces.recognition.recognizer import DEFAULT_C, PlaceRecognizer, make_head

__all__ = ["run_openset"]


def _auroc(novel, score):
    """AUROC of ``score`` for ``novel`` (None when one class is absent)."""
    novel = np.asarray(novel, dtype=bool)
    if novel.all() or not novel.any():
        return None
    return float(roc_auc_score(novel, score))


def _mean(values):
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def run_openset(tiny, labels, cells, *, rooms=None, hidden_layer_sizes=(256, 128),
                n_iter=100, batch_size=100, dbn_params=None, backend="numpy", C=None,
                whitening_params=None, max_iter=1000, max_dbn_frames=None,
                novelty_quantile=None, threshold=DEFAULT_THRESHOLD, random_state=0):
    """Leave-one-room-out novelty on decoded tiny images (see the module docstring).

    Parameters
    ----------
    tiny : ndarray of shape (n, 24, 32) or (n, 768), float32 in [0, 1]
    labels : array-like of shape (n,)
        Room (category) of every frame.
    cells : list of dict
        From :func:`tinyplaces.experiments.protocol.cold_cells`.
    rooms : list of str or None
        The rooms to leave out in turn; None: every room some cell trains on.
    hidden_layer_sizes, n_iter, batch_size, dbn_params, backend, C, whitening_params,
    max_iter, max_dbn_frames, random_state
        As for :func:`tinyplaces.experiments.protocol.run_protocol`.
    novelty_quantile : float or None
        The recognizer's cut; None: its default.
    threshold : float, default=0.55
        Only recorded; the open-set rates do not use it.

    Returns
    -------
    results : dict
        JSON-able: ``per_room`` (room -> its rates, ``cells`` with each cell's), ``mean``
        (over rooms), ``config``.
    scores : dict
        ``novel`` and ``known``: the novelty scores of the left-out rooms' test frames
        and of the known rooms' (each under its model), divided by that model's cut (1 is
        the cut), for the report's histogram.
    """
    tiny = np.asarray(tiny)
    if tiny.dtype == np.uint8:
        tiny = tiny.astype(np.float32) / 255
    tiny = tiny.reshape(len(tiny), -1).astype(np.float32, copy=False)
    labels = np.asarray(labels)
    C = DEFAULT_C["softmax"] if C is None else C
    train_all = np.unique(np.concatenate([c["train"] for c in cells]))
    if rooms is None:
        rooms = sorted(set(labels[train_all].tolist()))
    extra = {} if novelty_quantile is None else {"novelty_quantile": novelty_quantile}
    per_room, hist_novel, hist_known = {}, [], []
    for r_i, room in enumerate(rooms):
        report("open set: rooms left out", r_i, len(rooms))
        rows = train_all[labels[train_all] != room]
        if max_dbn_frames is not None and len(rows) > max_dbn_frames:
            rows = rows[np.linspace(0, len(rows) - 1, max_dbn_frames).round().astype(int)]
        rec = PlaceRecognizer(hidden_layer_sizes=hidden_layer_sizes, n_iter=n_iter,
                              batch_size=batch_size, dbn_params=dbn_params,
                              backend=backend, whitening_params=whitening_params, C=C,
                              max_iter=max_iter, augment="none", random_state=random_state,
                              **extra)
        rec.fit_features(tiny[rows])
        F = rec.transform(tiny)                                   # (n, d) DBN features
        score = rec.novelty_score(tiny)                           # (n,)
        novel_all = score > rec.novelty_threshold_
        seen = np.zeros(len(tiny), dtype=bool)
        seen[rows] = True
        entries = []
        for cell in cells:
            tr = cell["train"][labels[cell["train"]] != room]
            te = np.concatenate([r for _, _, r in cell["tests"]])
            is_novel_room = labels[te] == room
            if not is_novel_room.any() or len(np.unique(labels[tr])) < 2:
                continue
            head = make_head("softmax", C=C, max_iter=max_iter).fit(F[tr], labels[tr])
            P = head.predict_proba(F[te])
            msp = 1 - P.max(axis=1)
            energy = energy_score(head_logits(head, F[te]))
            maha = ClassMahalanobis().fit(F[tr], labels[tr]).score_samples(F[te])
            known = ~is_novel_room
            right = head.classes_[P.argmax(axis=1)] == labels[te]
            new_run = ~seen[te]
            entries.append({
                "lab": cell["lab"], "train_condition": cell["train_condition"],
                "n_novel": int(is_novel_room.sum()), "n_known": int(known.sum()),
                "auroc": _auroc(is_novel_room, score[te]),
                "auroc_max_softmax": _auroc(is_novel_room, msp),
                "auroc_new_runs": _auroc(is_novel_room[new_run], score[te][new_run]),
                "auroc_max_softmax_new_runs": _auroc(is_novel_room[new_run], msp[new_run]),
                "auroc_energy": _auroc(is_novel_room, energy),
                "auroc_mahalanobis": _auroc(is_novel_room, maha),
                "novel_called_novel": float(novel_all[te][is_novel_room].mean()),
                "known_called_novel": float(novel_all[te][known].mean()),
                "known_accuracy": float(right[known].mean()),
                "known_accuracy_at_cut": float((right & ~novel_all[te])[known].mean()),
            })
            hist_novel.append(score[te][is_novel_room] / rec.novelty_threshold_)
            hist_known.append(score[te][known] / rec.novelty_threshold_)
        if not entries:
            continue
        keys = [k for k in entries[0] if k not in ("lab", "train_condition")]
        per_room[room] = {k: _mean([e[k] for e in entries]) for k in keys}
        per_room[room]["n_cells"] = len(entries)
        per_room[room]["cells"] = entries
    report("open set: rooms left out", len(rooms), len(rooms))
    keys = [k for k in next(iter(per_room.values()), {}) if k not in ("cells", "n_cells")]
    mean = {k: _mean([v[k] for v in per_room.values()]) for k in keys}
    if mean:
        mean["auroc_gain"] = None if mean["auroc"] is None or \
            mean["auroc_max_softmax"] is None else mean["auroc"] - mean["auroc_max_softmax"]
    results = {"per_room": per_room, "mean": mean,
               "config": {"rooms": list(rooms), "n_iter": int(n_iter),
                          "max_dbn_frames": max_dbn_frames, "threshold": threshold}}
    scores = {"novel": np.concatenate(hist_novel) if hist_novel else np.zeros(0),
              "known": np.concatenate(hist_known) if hist_known else np.zeros(0)}
    return results, scores
