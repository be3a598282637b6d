"""A fitted PlaceRecognizer as a standard ONNX graph, for robots without tinyplaces.

The graph maps tiny images to room probabilities, exactly as
:meth:`PlaceRecognizer.predict_proba` does after the tiny images are made::

    tiny (n, 768) float32 in [0, 1]                       input "tiny"
      -> ZCA whitening        (x - mean) @ Z.T             Sub, MatMul
      -> DBN, per layer       sigmoid(v @ (W / sigma).T + c)  MatMul, Add, Exp, ...
      (-> every layer's codes side by side, DBN(output="all")     Concat)
      -> scaling + softmax    softmax(h @ A + b), float64   Cast, MatMul, Add, Softmax
                                                           output "probabilities" (n, k)
                                                           float32

The logistic function is written out, ``1 / (1 + exp(-z))``: ONNX Runtime's float32
``Sigmoid`` is an approximation that gives 0 from ``z`` about -18 down (SciPy's
``expit(-20)`` is 2.1e-9), and a unit the DBN leaves nearly dead on every training
frame, which the feature scaler divides by its tiny spread, then moved the
probabilities by 0.06 (``tests/test_export.py``). The feature standardisation is folded
into the softmax's weights (``A = (coef / scale).T``,
``b = intercept - mean @ A``) and the Gaussian layer's ``1 / sigma`` into its
weights, so the graph holds four products for the paper's 768-256-128 model. The room
names (column order), the confidence threshold and the tiny-image convention travel in
the model's metadata (``classes`` as JSON, ``threshold``, ``input``), and the HMM filter
of the image sequence, which holds a state from frame to frame that a graph does not,
as JSON (``hmm``: ``transmat``, ``startprob``, ``class_prior``, ``emission``,
``emission_floor``) for the few lines of its forward step (README).

A recognizer with a novelty model (every one trained by tinyplaces 0.1) also gets its
novelty model, as :meth:`PlaceRecognizer.novelty_score` computes it
(:mod:`tinyplaces.recognition.novelty`): the eleven statistics of each frame (the DBN's
free energy of the frame and of its rotated copy, the orientation network's strips, the
distance of the DBN's code to the bank of training codes, the frame's own brightness,
contrast, roughness, top-bottom contrast (upright), clipping and darkest pixel), the
detector's one-sided scaling, its most unusual statistic and the squashed sum under the
cut::

      -> output "novelty" (n,) float64     the novelty score
      -> output "novel"   (n,) bool        score > novelty_threshold (metadata too)

The frame's own statistics, the orientation network and the detector run in float64 as
they do in tinyplaces; the whitening and the DBN in float32 and the softmax head in
float64, as they do there (a float32 head, before the twelfth session, differed from
``predict_proba`` by up to 7e-4 on a briefly trained model: its folded scaling makes the
logits sums of large terms that cancel). Where
the novelty model's DBN is the classifier's (every DBN recognizer but a fine-tuned one),
the graph codes each frame once for both.

Built with the ``onnx`` package (the extra ``tinyplaces[onnx]``); checked against
ONNX Runtime in the tests (probabilities within 1e-5 of ``predict_proba``, novelty
statistics within 1e-4 of their scale, scores within 1e-4 of ``novelty_score``, the
same novel frames).
"""

import json
from pathlib import Path

import numpy as np

from tinyplaces._atomic import write_bytes
from tinyplaces.exceptions import InputError

__all__ = ["OPSET", "to_onnx"]

OPSET = 17

INPUT_CONVENTION = ("tiny images (n, 768) float32 in [0, 1]: 8-bit ITU-R 601 gray, the "
                    "centred 4:3 crop area-averaged to 32x24, row-major, divided by 255")


def _onnx():
    try:
        import onnx
    except ImportError:
        raise InputError("ONNX export needs the onnx package: pip install "
                         "'tinyplaces[onnx]'.") from None
    return onnx


def _layers(rec):
    """The recognizer's steps as ``(weight (d_in, d_out), bias (d_out,), activation)``,
    float32, with the scalings folded in."""
    from tinyplaces.recognition.recognizer import PlaceRecognizer

    if not isinstance(rec, PlaceRecognizer):
        raise InputError(f"to_onnx exports a PlaceRecognizer; got {type(rec).__name__}.")
    rec._head()                                          # NotFittedError when unfitted
    if rec.head != "softmax":
        raise InputError("only a softmax head can be exported: a linear SVM gives "
                         "margins, not probabilities (train with --head softmax).")
    if rec.features not in ("dbn", "pixels"):
        raise InputError(f"ONNX export supports features='dbn' and 'pixels'; this model "
                         f"has features={rec.features!r}.")
    steps = rec.pipeline_.named_steps
    zca = steps["whiten"]
    layers = [(zca.components_.T, zca.mean_, "centre")]    # (x - mean) Z^T: centred first,
    # as predict_proba does (folding the mean into a bias loses ~1e-5 to cancellation)
    if "dbn" in steps:
        layers += [(W, c, "Sigmoid") for W, c in _rbm_layers(steps["dbn"])]
    A, b = rec._scaled_head(rec._head())
    temperature = float(getattr(rec, "temperature_", 1.0) or 1.0)   # calibration, if any
    layers.append((A / temperature, b / temperature, "Softmax"))
    # the head in float64, as predict_proba computes it (float32 codes times float64
    # weights): the scaling folded into A makes its logits sums of large terms that
    # cancel, which float32 rounds by up to 7e-4 in the probabilities (measured)
    return [(np.ascontiguousarray(W, dt), np.ascontiguousarray(c, dt), act)
            for W, c, act in layers
            for dt in [np.float64 if act == "Softmax" else np.float32]]


def _rbm_layers(dbn):
    """A DBN's layers as ``(W (d_in, d_out), c (d_out,))``, the Gaussian layer's
    ``1 / sigma`` folded into its weights."""
    out = []
    for rbm in dbn.layers_:
        W = rbm.components_.T                                       # (d_in, d_out)
        sigma = getattr(rbm, "sigma_", None)
        if sigma is not None:
            W = W / np.asarray(sigma)[:, None]                      # v / sigma
        out.append((W, rbm.intercept_hidden_))
    return out


class _Graph:
    """Nodes and initializers of an ONNX graph under construction, each tensor named
    once; :meth:`const` gives one initializer per array object (and dtype), so that a
    constant asked for twice is stored once."""

    def __init__(self, helper, numpy_helper):
        self.helper, self.numpy_helper = helper, numpy_helper
        self.nodes, self.inits, self._consts, self._n = [], [], {}, 0

    def name(self, hint):
        self._n += 1
        return f"{hint}_{self._n}"

    def const(self, array, hint="c", dtype=None):
        a = np.asarray(array) if dtype is None else np.asarray(array, dtype=dtype)
        key = (id(array), a.dtype.str, a.shape)
        if key not in self._consts:
            name = self.name(hint)
            self.inits.append(self.numpy_helper.from_array(np.ascontiguousarray(a), name))
            self._consts[key] = (name, array)       # the array kept: its id stays its own
        return self._consts[key][0]

    def op(self, op_type, inputs, hint=None, out=None, **attrs):
        out = out or self.name(hint or op_type.lower())
        self.nodes.append(self.helper.make_node(op_type, list(inputs), [out], **attrs))
        return out

    def sigmoid(self, z, hint=None):
        """``1 / (1 + exp(-z))``, float32: within a few ulp from ``z`` = -88 up (below,
        0 where SciPy's ``expit`` gives a subnormal); see the module docstring: not ONNX
        Runtime's ``Sigmoid``."""
        e = self.op("Exp", [self.op("Neg", [z])])
        one = self.const(np.float32(1), "one", np.float32)
        return self.op("Reciprocal", [self.op("Add", [e, one])], hint)

    def layer(self, x, W, c, hint=None):
        """``sigmoid(x @ W + c)`` with the initializers named ``W``, ``c``: the
        pre-activation and the activation."""
        z = self.op("Add", [self.op("MatMul", [x, W]), c])
        return z, self.sigmoid(z, hint)


def _novelty_outputs(g, rec, whitening, whitened, coded):
    """Add the novelty model to graph ``g``: from the input ``tiny``, the classifier's
    whitening ``whitening`` (the names of its mean and matrix) and its whitened frames
    ``whitened`` (float32). ``coded``: where the novelty model's DBN is the classifier's,
    the classifier's DBN in the graph, ``(weights, pre, codes)``: per layer the names of
    its ``(W, c)``, of its pre-activation and of its codes; None: the novelty model's
    DBN is added. Outputs ``novelty`` (float64) and ``novel`` (bool)."""
    from tinyplaces.recognition import novelty as nv

    f32, f64 = np.float32, np.float64
    dbn = rec._novelty_dbn()
    first = dbn.layers_[0]
    if coded is None:
        names = [(g.const(W, f"nov_W{i}", f32), g.const(c, f"nov_c{i}", f32))
                 for i, (W, c) in enumerate(_rbm_layers(dbn), start=1)]
        x, h = g.layer(whitened, *names[0])
        pre, codes = [x], [h]
        for W, c in names[1:]:
            codes.append(g.layer(codes[-1], W, c)[1])
    else:
        names, pre, codes = coded

    sigma = getattr(first, "sigma_", None)
    inv_sigma = None if sigma is None or (np.asarray(sigma) == 1).all() else g.const(
        1 / np.asarray(sigma, f64), "nov_inv_sigma", f32)

    def free_energy(v, x):
        # sum_i ((v_i - b_i) / sigma_i)^2 / 2 - sum_j softplus(x_j), (n,) float32
        d = g.op("Sub", [v, g.const(first.intercept_visible_, "nov_b1", f32)])
        if inv_sigma is not None:
            d = g.op("Mul", [d, inv_sigma])
        vis = g.op("Div", [g.op("ReduceSum", [g.op("Mul", [d, d]), axis1], keepdims=0),
                           g.const(np.float32(2), "two", f32)])
        hid = g.op("ReduceSum", [g.op("Softplus", [x]), axis1], keepdims=0)
        return g.op("Sub", [vis, hid])

    axis1 = g.const(np.array([1], np.int64), "axis1")
    reverse = g.const(np.arange(767, -1, -1, dtype=np.int64), "reverse")
    rotated = g.op("Gather", ["tiny", reverse], axis=1)                 # (n, 768)
    whitened_r = g.op("MatMul", [g.op("Sub", [rotated, whitening[0]]), whitening[1]])
    x = pre[0]
    x_r, h_r = g.layer(whitened_r, *names[0])
    F, F_r = free_energy(whitened, x), free_energy(whitened_r, x_r)
    columns = {"free_energy": F, "upside_down": g.op("Sub", [F, F_r])}

    x64 = g.op("Cast", ["tiny"], to=11)             # the frames in float64, (n, 768)
    orientation = getattr(rec, "novelty_orientation_", None)
    if isinstance(orientation, np.ndarray):      # the linear read-out of older models
        d = g.op("Sub", [codes[0], h_r])
        columns["orientation"] = g.op("MatMul", [g.op("Cast", [d], to=11),
                                                 g.const(orientation, "orient_w", f64)])
    elif orientation is not None:
        columns["orientation"] = _orientation(g, orientation, x64, axis1)

    neighbours = getattr(rec, "novelty_neighbours_", None)
    if neighbours is not None:
        columns["neighbour"] = _neighbour(g, neighbours, codes[-1], axis1)

    columns.update(_frame_statistics(g, x64, axis1))
    S = []
    for name in list(nv.STATISTICS)[:len(rec.novelty_.center_)]:
        col = columns.get(name)
        if col is None:                                      # no model: the column is 0
            n = g.op("Slice", [g.op("Shape", ["tiny"]), g.const(np.array([0], np.int64), "s0"),
                               g.const(np.array([1], np.int64), "e1")])
            col = g.op("ConstantOfShape", [n], value=g.helper.make_tensor(
                "zero", 11, [1], [0.0]))
        elif name in ("free_energy", "upside_down", "clipped"):
            col = g.op("Cast", [col], to=11)                 # float32 -> float64
        S.append(g.op("Unsqueeze", [col, axis1]))
    # (n, 11) float64; named, so that a test can read it as an output
    S = g.op("Concat", S, out="novelty_statistics", axis=1)
    _detector(g, rec.novelty_, S, axis1)


def _orientation(g, mlp, x, axis1):
    """:meth:`OrientationMLP.decision_function` of the frames ``x`` (float64), (n,)
    float64."""
    from tinyplaces.recognition.novelty import _n_strips, _strip_index

    f64 = np.float64
    W = np.asarray(mlp.coef_hidden_, f64)
    width, stride = mlp._fitted_strips()
    WW = np.concatenate([W, W[:, ::-1]]).T                                 # (24 w, 2k)
    bb = np.r_[mlp.intercept_hidden_, mlp.intercept_hidden_]
    aa = np.r_[mlp.coef_output_, -mlp.coef_output_]
    X = _standardised(g, x, axis1)                                        # (n, 768)
    if width < 32:
        J = _n_strips(width, stride)
        index = g.const(_strip_index(width, stride).ravel().astype(np.int64), "strips")
        X = g.op("Reshape", [g.op("Gather", [X, index], axis=1),
                             g.const(np.array([-1, J, 24 * width], np.int64), "strip_shape")])
    H = g.op("Tanh", [g.op("Add", [g.op("MatMul", [X, g.const(WW, "orient_W", f64)]),
                                   g.const(bb, "orient_b", f64)])])
    s = g.op("MatMul", [H, g.const(aa, "orient_a", f64)])        # (n,) or (n, J)
    return g.op("ReduceSum", [s, axis1], keepdims=0) if width < 32 else s


def _standardised(g, x, axis1):
    """Each frame of ``x`` (float64) less its mean, over its standard deviation
    (floored)."""
    from tinyplaces.recognition.novelty import _VAR_FLOOR

    n_px = g.const(np.float64(768), "n_px", np.float64)
    d = g.op("Sub", [x, g.op("Div", [g.op("ReduceSum", [x, axis1], keepdims=1), n_px])])
    var = g.op("Max", [g.op("Div", [g.op("ReduceSum", [g.op("Mul", [d, d]), axis1],
                                         keepdims=1), n_px]),
                       g.const(np.float64(_VAR_FLOOR), "var_floor", np.float64)])
    return g.op("Div", [d, g.op("Sqrt", [var])])


def _neighbour(g, neighbours, code, axis1):
    """:meth:`CodeNeighbours.distance` of the top codes ``code`` (float32), (n,) float64."""
    f32, f64 = np.float32, np.float64
    z = g.op("Div", [g.op("Sub", [g.op("Cast", [code], to=11),
                                  g.const(neighbours.mean_, "nb_mean", f64)]),
                     g.const(neighbours.scale_, "nb_scale", f64)])
    norm = g.op("Sqrt", [g.op("ReduceSum", [g.op("Mul", [z, z]), axis1], keepdims=1)])
    u = g.op("Div", [z, g.op("Max", [norm, g.const(np.float64(1e-12), "tiny_norm", f64)])])
    best = g.op("ReduceMax", [g.op("MatMul", [g.op("Cast", [u], to=1),
                                              g.const(neighbours.bank_.T, "nb_bank", f32)])],
                axes=[1], keepdims=0)
    two = g.const(np.float32(2), "two", f32)
    gap = g.op("Max", [g.op("Sub", [two, g.op("Mul", [two, best])]),
                       g.const(np.float32(0), "zero32", f32)])
    # the root in float64, as tinyplaces takes it (of the float32 similarity)
    return g.op("Sqrt", [g.op("Cast", [gap], to=11)])


def _frame_statistics(g, x, axis1):
    """The frame's own statistics of ``tiny`` (``x``: in float64): mean, contrast,
    roughness_x/y, upright, clipped (float32), darkest; (n,) each, float64 but for
    clipped."""
    from tinyplaces.recognition import novelty as nv

    f64 = np.float64
    n_px = g.const(np.float64(768), "n_px", f64)
    mean = g.op("Div", [g.op("ReduceSum", [x, axis1], keepdims=0), n_px])
    square_mean = g.op("Div", [g.op("ReduceSum", [g.op("Mul", [x, x]), axis1], keepdims=0),
                               n_px])
    var = g.op("Max", [g.op("Sub", [square_mean, g.op("Mul", [mean, mean])]),
                       g.const(np.float64(nv._VAR_FLOOR), "var_floor", f64)])
    T = g.op("Reshape", [x, g.const(np.array([-1, 24, 32], np.int64), "frame_shape")])

    def shifted(axis, start, stop):
        return g.op("Slice", [T, g.const(np.array([start], np.int64), f"s{start}"),
                              g.const(np.array([stop], np.int64), f"e{stop}"),
                              g.const(np.array([axis], np.int64), f"axis{axis}")])

    def detail(axis, step):
        size = 32 if axis == 2 else 24
        d = g.op("Sub", [shifted(axis, step, size), shifted(axis, 0, size - step)])
        count = (24 if axis == 2 else 32) * (size - step)
        total = g.op("ReduceSum", [g.op("Mul", [d, d]),
                                   g.const(np.array([1, 2], np.int64), "axes12")], keepdims=0)
        return g.op("Add", [g.op("Div", [total, g.const(np.float64(count), f"n{count}", f64)]),
                            g.const(np.float64(nv._DETAIL_FLOOR), "detail_floor", f64)])

    def roughness(axis):
        return g.op("Log", [g.op("Div", [detail(axis, 1), detail(axis, 2)])])

    clipped = g.op("Div", [
        g.op("ReduceSum", [g.op("Cast", [g.op("GreaterOrEqual", [
            "tiny", g.const(np.float32(nv._CLIPPED), "clip_level", np.float32)])], to=1),
            axis1], keepdims=0),
        g.const(np.float32(768), "n_px32", np.float32)])
    return {
        "mean": mean,
        "contrast": g.op("Mul", [g.const(np.float64(0.5), "half", f64), g.op("Log", [var])]),
        "roughness_x": roughness(2),
        "roughness_y": roughness(1),
        "upright": g.op("Div", [g.op("MatMul", [x, g.const(nv._TOP_MINUS_BOTTOM, "tmb", f64)]),
                                g.op("Sqrt", [var])]),
        "clipped": clipped,
        "darkest": g.op("ReduceMin", [x], axes=[1], keepdims=0),
    }


def _detector(g, det, S, axis1):
    """:meth:`NoveltyDetector.score_samples` of the statistics ``S`` (n, n_statistics)
    float64 into the outputs ``novelty`` and ``novel``."""
    f64 = np.float64
    d = g.op("Sub", [S, g.const(det.center_, "det_center", f64)])
    # d / inf is 0 where a side does not count, as in NumPy
    Z = g.op("Max", [g.op("Div", [d, g.const(det.scale_high_, "det_high", f64)]),
                     g.op("Div", [g.op("Neg", [d]), g.const(det.scale_low_, "det_low", f64)])])
    top = g.op("ReduceMax", [Z], axes=[1], keepdims=0)
    tau = float(det.novelty_threshold_)
    cut = g.const(np.float64(tau), "novelty_threshold", f64)
    if getattr(det, "below_cut_", "max") == "max" or not np.isfinite(tau):
        score = g.op("Identity", [top], out="novelty")
    else:
        columns = np.asarray(det._ranking_columns(), np.int64)
        t = g.op("ReduceSum", [g.op("Gather", [Z, g.const(columns, "det_ranked")], axis=1),
                               axis1], keepdims=0)
        squash = g.op("Mul", [cut, g.op("Div", [t, g.op("Add", [
            t, g.const(np.float64(det.sum_median_), "det_t50", f64)])])])
        # above the cut, or NaN: the most unusual statistic's z; else the squashed sum
        keep = g.op("Or", [g.op("Greater", [top, cut]), g.op("IsNaN", [top])])
        score = g.op("Where", [keep, top, squash], out="novelty")
    g.op("Greater", [score, cut], out="novel")


def _hmm_json(hmm):
    """The HMM filter as JSON for the metadata ``hmm``: a filter is a loop over frames
    with a state, which an ONNX graph (one call, no state) does not hold; its forward
    step is a few lines of NumPy (README), :meth:`HMMFilter.update`'s::

        e     = 1 (novel frame) or max(p, emission_floor) [/ class_prior if "scaled"]
        pred  = startprob (first frame) or alpha_prev @ transmat
        alpha = pred * e / sum(pred * e)      (pred / sum(pred) if that sum is 0)
    """
    from tinyplaces.recognition.temporal import _EMISSION_FLOOR

    return json.dumps({
        "transmat": np.asarray(hmm.transmat_, np.float64).tolist(),
        "startprob": np.asarray(hmm.startprob_, np.float64).tolist(),
        "class_prior": np.asarray(hmm.class_prior_, np.float64).tolist(),
        "emission": hmm.emission, "emission_floor": _EMISSION_FLOOR})


def to_onnx(rec, path=None, novelty=True):
    """The ONNX model of a fitted softmax :class:`~tinyplaces.PlaceRecognizer`.

    Parameters
    ----------
    rec : PlaceRecognizer
        Fitted, ``head="softmax"``, ``features`` "dbn" or "pixels".
    path : str or Path, default=None
        Where to write it (written through a temporary file and renamed); None: not
        written.
    novelty : bool, default=True
        Include the novelty model (outputs ``novelty`` and ``novel``) where the
        recognizer has one.

    Returns
    -------
    onnx.ModelProto
        Input ``tiny`` (n, 768) float32, output ``probabilities`` (n, n_classes) float32,
        columns in the order of ``rec.classes_`` (also in the metadata ``classes``);
        with the novelty model, outputs ``novelty`` (n,) float64, the
        :meth:`~tinyplaces.PlaceRecognizer.novelty_score`, and ``novel`` (n,) bool,
        whether it exceeds the metadata's ``novelty_threshold``.

    Examples
    --------
    >>> import numpy as np, onnxruntime as ort                    # doctest: +SKIP
    >>> sess = ort.InferenceSession("places.onnx")                 # doctest: +SKIP
    >>> p, score, novel = sess.run(None, {"tiny": tiny.reshape(1, 768)})  # doctest: +SKIP
    """
    onnx = _onnx()
    from onnx import TensorProto, helper, numpy_helper

    layers = _layers(rec)
    two_rooms = len(rec.classes_) == 2 and layers[-1][0].shape[1] == 1
    dbn = rec.pipeline_.named_steps.get("dbn")
    all_layers = dbn is not None and dbn.output == "all"   # the head reads every layer
    with_novelty = novelty and getattr(rec, "novelty_", None) is not None
    g = _Graph(helper, numpy_helper)
    codes, pre, weights = [], [], []
    x = "tiny"
    for i, (W, c, act) in enumerate(layers):
        if act == "Softmax" and all_layers and len(codes) > 1:
            x = g.op("Concat", codes, "codes", axis=1)
        if two_rooms and act == "Softmax":
            # scikit-learn's binary head has one logit z: p = [1 - sigmoid(z), sigmoid(z)]
            # = softmax([0, z]); widen the weights so one Softmax serves both cases
            W = np.concatenate([np.zeros_like(W), W], axis=1)
            c = np.concatenate([np.zeros_like(c), c])
        Wn, cn = g.const(W, f"W{i}"), g.const(c, f"b{i}")
        if act == "centre":
            x = whitened = g.op("MatMul", [g.op("Sub", [x, cn]), Wn], "whitened")
            whitening = (cn, Wn)               # the novelty model's whitening too
            continue
        if act == "Sigmoid":
            z, x = g.layer(x, Wn, cn, f"h{i}")
            pre.append(z)
            codes.append(x)
            weights.append((Wn, cn))
        else:
            z = g.op("Add", [g.op("MatMul", [g.op("Cast", [x], to=11), Wn]), cn], f"z{i}")
            g.op("Cast", [g.op("Softmax", [z], axis=1)], out="probabilities", to=1)
    outputs = [helper.make_tensor_value_info("probabilities", TensorProto.FLOAT,
                                             ["n", len(rec.classes_)])]
    if with_novelty:
        shared = rec._novelty_shares_dbn() and pre
        _novelty_outputs(g, rec, whitening, whitened,
                         (weights, pre, codes) if shared else None)
        outputs += [helper.make_tensor_value_info("novelty", TensorProto.DOUBLE, ["n"]),
                    helper.make_tensor_value_info("novel", TensorProto.BOOL, ["n"])]
    graph = helper.make_graph(
        g.nodes, "tinyplaces_recognizer",
        [helper.make_tensor_value_info("tiny", TensorProto.FLOAT, ["n", layers[0][0].shape[0]])],
        outputs, initializer=g.inits)
    from tinyplaces import __version__

    model = helper.make_model(graph, producer_name="tinyplaces", producer_version=__version__,
                              opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = min(model.ir_version, 9)   # readable by ONNX Runtime >= 1.16
    meta = {"classes": json.dumps([str(c) for c in rec.classes_]),
            "threshold": "" if rec.threshold is None else repr(float(rec.threshold)),
            "unknown_label": rec.unknown_label, "input": INPUT_CONVENTION}
    if with_novelty:
        meta.update(novelty_threshold=repr(float(rec.novelty_threshold_)),
                    novelty_label=rec.novelty_label)
    hmm = getattr(rec, "hmm_", None)
    if hmm is not None:
        meta["hmm"] = _hmm_json(hmm)
    helper.set_model_props(model, meta)
    onnx.checker.check_model(model)
    if path is not None:
        _write(Path(path).expanduser(), model.SerializeToString())
    return model


def _write(path, data):
    """Write ``data`` to ``path`` whole or not at all (``tinyplaces._atomic``): an
    interrupted or killed export leaves no temporary file behind."""
    if path.is_dir():
        raise InputError(f"Cannot write the ONNX model to {path}: it is a folder; give a "
                         "file name, e.g. places.onnx.")
    if not path.parent.is_dir():
        raise InputError(f"Cannot write the ONNX model to {path}: the folder "
                         f"{path.parent} does not exist.")
    write_bytes(path, data)
