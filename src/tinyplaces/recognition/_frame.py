"""The one-frame path of a DBN recognizer: its probabilities and novelty score of one
tiny image, with what does not change between frames kept.

A robot classifies one frame at a time. For one frame the general path (written for
arrays of frames: ``PlaceRecognizer._proba``, ``novelty._statistics_and_codes``) spends
more in its Python layers and NumPy calls than in its products: each RBM call gathers
the layer's parameters anew (``_params``, 5 us, three to five times a frame), and each
statistic is a reduction along the rows of an (n, 768) matrix, which for one row costs
several times the same reduction of a vector. Measured (``benchmarks/bench_predict.py``,
the recommended model, one tiny image with novelty on): 0.75 ms through the general
path, 0.54 ms through this one, of which the products are about 0.27 ms.

A :class:`FramePlan` keeps each layer's parameters and runs the layers' own formulas on
them (``_hidden_input``, ``_free_energy``, ``_mean_hiddens`` given the parameters) and
the head's (``PlaceRecognizer._softmax``): the same operations in the same order as the
general path. The frame's statistics (:func:`_statistics`) and the detector's score
(:func:`_score`) are the general path's formulas (``novelty._statistics_matrix``,
``NoveltyDetector.score_samples``) written again for one frame, on a vector and
scalars, with the same sums (``einsum`` where the general path has it: a ``dot`` adds in
another order, which the variance of a near-uniform frame, a difference of two close
sums, showed at 1e-10). Probabilities, statistics and scores equal the general path's
to the bit. A change to a statistic is made in both places (and in
``tinyplaces.export``'s graph): ``tests/recognition/test_frame.py`` compares every
statistic of both paths on normal and faulty frames of recognizers of every kind, and
fails until they agree. Novelty parts of other classes (a subclass of the detector, say)
are left to the general path, which calls their own methods.

A plan is made on a recognizer's first frame and kept with the objects it was made from
(the DBNs, their layers and the layers' arrays); it is made again when any of them is
replaced (a refit, a model loaded, a layer set by hand) or a Gaussian layer's
``sigma_`` changes (compared by value: the plan keeps ``1 / sigma``). Other arrays
edited in place are read as they are where the plan holds them (the weights and biases)
and not seen where a cache holds a copy (the float32 whitening, the scaled head), as
the recognizer's caches always did. What is read on every frame (the whitening, the
temperature, the head, the orientation network, the code bank, the detector and its
cut) is read from the recognizer then. The objects kept with a replaced plan stay in
memory until the next frame makes its new one.
"""

import numpy as np
from scipy.special import expit

from tinyplaces._validation import check_fitted
from tinyplaces.recognition.novelty import (
    _CLIPPED,
    _COLUMN,
    _DETAIL_FLOOR,
    _TOP_MINUS_BOTTOM,
    _VAR_FLOOR,
    STATISTICS,
    CodeNeighbours,
    NoveltyDetector,
    OrientationMLP,
    _strip_index,
)

__all__ = ["FramePlan", "frame_plan"]


def _layers(dbn):
    """A DBN's layers (or a list of layers, which the novelty model also takes)."""
    return list(getattr(dbn, "layers_", dbn))


def _layer_sources(dbn):
    """The objects a plan of ``dbn``'s layers depends on (a Gaussian layer's ``sigma_``
    is compared by value: :meth:`FramePlan.fresh`)."""
    out = [dbn, getattr(dbn, "layers_", None)]
    for layer in _layers(dbn):
        out += [layer, layer.components_, layer.intercept_hidden_, layer.intercept_visible_]
    return out


def _sources(rec):
    """The objects the plan of ``rec`` depends on: its DBN's and its novelty model's."""
    dbn = rec._step("dbn")
    novelty = rec._novelty_dbn()
    out = _layer_sources(dbn)
    return out if novelty is dbn else out + _layer_sources(novelty)


class FramePlan:
    """The probabilities and novelty score of one tiny image of a fitted DBN recognizer
    (``features="dbn"``, softmax head, float32 layers), with each RBM layer's
    parameters kept. Use :func:`frame_plan`, which keeps it and says when a recognizer
    has none."""

    def __init__(self, rec):
        self.dbn = rec._step("dbn")
        self.layers = [(layer, layer._params()) for layer in _layers(self.dbn)]
        novelty = rec._novelty_dbn()
        self.shared = novelty is self.dbn     # the classifier's DBN is the novelty model's
        self.novelty_layers = self.layers if self.shared else [
            (layer, layer._params()) for layer in _layers(novelty)]
        # a Gaussian layer's kept parameters hold 1 / sigma, or none where sigma is 1: a
        # sigma_ edited in place (not replaced) makes them stale, which fresh() sees
        self._sigmas = [(layer, layer.sigma_.tobytes()) for layer, _ in
                        self.layers + ([] if self.shared else self.novelty_layers)
                        if getattr(layer, "sigma_", None) is not None]

    def fresh(self):
        """Whether every Gaussian layer's ``sigma_`` holds what the plan was made with
        (its bytes: 1 us, against 5 us for ``np.array_equal``)."""
        return all(layer.sigma_.tobytes() == kept for layer, kept in self._sigmas)

    @staticmethod
    def _codes(layers, H):
        """Every layer's hidden probabilities of ``H`` (1, n_visible), first layer
        first."""
        codes = []
        for layer, P in layers:
            H = layer._mean_hiddens(H, P)
            codes.append(H)
        return codes

    def __call__(self, rec, t, novelty):
        """``(probabilities (1, n_classes), novelty score (1,) or None)`` of the tiny
        image ``t`` (1, 768) float32, as ``rec._proba_and_scores`` (``novelty``) or
        ``rec._proba`` compute them."""
        w = rec._whiten(t)                                           # (1, 768)
        if not novelty:
            return rec._softmax(self.dbn._joined(self._codes(self.layers, w))), None
        # the frame and its rotated copy, whitened apart (novelty._both_orientations)
        V = np.concatenate([w, rec._whiten(np.ascontiguousarray(t[:, ::-1]))])
        first, P = self.novelty_layers[0]
        X = first._hidden_input(V, P)                                # (2, n_hidden)
        F = first._free_energy(V, P, hidden_input=X)                 # (2,)
        H = expit(X, out=X)
        codes = [H[:1]]
        for layer, Q in self.novelty_layers[1:]:
            codes.append(layer._mean_hiddens(codes[-1], Q))
        S = _statistics(t[0], F, H, codes[-1][0], getattr(rec, "novelty_orientation_", None),
                        getattr(rec, "novelty_neighbours_", None))
        if not self.shared:
            codes = self._codes(self.layers, w)
        return (rec._softmax(self.dbn._joined(codes)),
                np.array([_score(rec.novelty_, S)]))


def _statistics(t, F, H, top, orientation, neighbours):
    """The row of ``novelty._statistics_matrix`` of one frame ``t`` (768,) float32, from
    the first RBM's free energies ``F`` (2,) and hidden probabilities ``H`` (2,
    n_hidden) of the frame and its rotated copy and the top layer's code ``top``: the
    same formulas, on vectors and scalars (a matrix's reductions along its rows cost
    several times a vector's for one frame). Each sum is the one of the general path
    (``einsum`` of a vector adds in the order of ``einsum`` of a matrix's row; a
    ``dot`` does not, and a variance of a near-uniform frame, a difference of two
    such sums, showed it at 1e-10). (11,) float64."""
    S = np.empty(len(STATISTICS))
    S[_COLUMN["free_energy"]] = F[0]
    S[_COLUMN["upside_down"]] = F[0] - F[1]
    x = t.astype(np.float64)
    mean = x.sum() / 768
    if orientation is None:
        S[_COLUMN["orientation"]] = 0
    elif isinstance(orientation, np.ndarray):             # the read-out of older models
        S[_COLUMN["orientation"]] = ((H[:1] - H[1:]).astype(np.float64) @ orientation)[0]
    else:                                                 # OrientationMLP.decision_function
        check_fitted(orientation, "coef_output_")
        WW, bb, aa, width, stride = orientation._scoring()
        d = x - mean                                      # novelty._standardised
        d /= np.sqrt(max(np.einsum("i,i->", d, d) / 768, _VAR_FLOOR))
        strips = d if width == 32 else d[_strip_index(width, stride)]
        S[_COLUMN["orientation"]] = (np.tanh(strips @ WW + bb) @ aa).sum()
    if neighbours is None:
        S[_COLUMN["neighbour"]] = 0
    else:                                                 # CodeNeighbours.distance
        check_fitted(neighbours, "bank_")
        z = (top.astype(np.float64) - neighbours.mean_) / neighbours.scale_
        z /= max(np.sqrt(np.einsum("i,i->", z, z)), 1e-12)
        best = float((z[None].astype(np.float32) @ neighbours.bank_.T).max())
        S[_COLUMN["neighbour"]] = np.sqrt(max(2 - 2 * best, 0))
    # novelty._frame_statistics
    var = max(np.einsum("i,i->", x, x) / 768 - mean**2, _VAR_FLOOR)
    T = x.reshape(24, 32)
    S[_COLUMN["mean"]] = mean
    S[_COLUMN["contrast"]] = 0.5 * np.log(var)
    S[_COLUMN["roughness_x"]] = np.log(
        _detail(T[:, 1:] - T[:, :-1]) / _detail(T[:, 2:] - T[:, :-2]))
    S[_COLUMN["roughness_y"]] = np.log(_detail(T[1:] - T[:-1]) / _detail(T[2:] - T[:-2]))
    S[_COLUMN["upright"]] = (x[None] @ _TOP_MINUS_BOTTOM)[0] / np.sqrt(var)
    S[_COLUMN["clipped"]] = (t >= _CLIPPED).sum() / 768
    S[_COLUMN["darkest"]] = x.min()
    return S


def _detail(d):
    """The mean squared difference ``d`` (rows, columns), floored."""
    return np.einsum("ij,ij->", d, d) / d.size + _DETAIL_FLOOR


def _score(det, S):
    """``NoveltyDetector.score_samples`` of one frame's statistics ``S`` (11,): a
    float."""
    check_fitted(det, "novelty_threshold_")
    S = S[:len(det.center_)]        # a detector saved before the later statistics existed
    d = S - det.center_
    Z = np.maximum(d / det.scale_high_, -d / det.scale_low_)
    top = Z.max()
    tau = det.novelty_threshold_
    # a detector saved before below_cut existed ranks by the max, as it did
    if getattr(det, "below_cut_", "max") == "max" or not np.isfinite(tau):
        return float(top)
    columns = det._ranked()         # an unknown below_cut_ raises, as score_samples does
    if top > tau or np.isnan(top):
        return float(top)
    t = Z[columns].sum()
    return float(tau * (t / (t + det.sum_median_)))


def frame_plan(rec):
    """The :class:`FramePlan` of a fitted recognizer (made on its first frame, then
    kept), or None where the general path serves it: features other than the DBN's, an
    SVM head, layers not in float32, or novelty parts of other classes than tinyplaces'
    own (a subclass's methods are the general path's to call)."""
    if rec.features != "dbn" or rec.head != "softmax" or rec._step("dbn") is None:
        return None
    parts = (type(getattr(rec, "novelty_", None)),
             type(getattr(rec, "novelty_orientation_", None)),
             type(getattr(rec, "novelty_neighbours_", None)))
    if parts[0] is not NoveltyDetector or parts[1] not in _ORIENTATIONS \
            or parts[2] not in _NEIGHBOURS:
        return None
    sources = _sources(rec)
    ids = tuple(map(id, sources))
    kept = getattr(rec, "_frame_plan", None)
    # the sources are kept with the plan, so their ids stay theirs
    if kept is None or kept[1] != ids or (kept[2] is not None and not kept[2].fresh()):
        float32 = all(s.components_.dtype == np.float32 for s in sources
                      if hasattr(s, "components_"))
        kept = rec._frame_plan = (sources, ids, FramePlan(rec) if float32 else None)
    return kept[2]


_ORIENTATIONS = (OrientationMLP, np.ndarray, type(None))
_NEIGHBOURS = (CodeNeighbours, type(None))
