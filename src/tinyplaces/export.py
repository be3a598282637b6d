"""A fitted PlaceRecognizer as a standard ONNX graph, for robots without tinyplaces.

The graph maps tiny images to room probabilities, exactly as
:meth:`PlaceRecognizer.predict_proba` does after the tiny images are made::

    tiny (n, 768) float32 in [0, 1]                       input "tiny"
      -> ZCA whitening        (x - mean) @ Z.T             Sub, MatMul
      -> DBN, per layer       sigmoid(v @ (W / sigma).T + c)  MatMul, Add, Sigmoid
      (-> every layer's codes side by side, DBN(output="all")     Concat)
      -> scaling + softmax    softmax(h @ A + b)           MatMul, Add, Softmax
                                                           output "probabilities" (n, k)

The feature standardisation is folded into the softmax's weights (``A = (coef /
scale).T``, ``b = intercept - mean @ A``) and the Gaussian layer's ``1 / sigma`` into its
weights, so the graph holds four products for the paper's 768-256-128 model. The room
names (column order), the confidence threshold and the tiny-image convention travel in
the model's metadata (``classes`` as JSON, ``threshold``, ``input``).

Built with the ``onnx`` package (the extra ``tinyplaces[onnx]``); checked against
ONNX Runtime in the tests (within 1e-5 of ``predict_proba``).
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
        for rbm in steps["dbn"].layers_:
            W = rbm.components_.T                                   # (d_in, d_out)
            sigma = getattr(rbm, "sigma_", None)
            if sigma is not None:
                W = W / np.asarray(sigma)[:, None]                  # v / sigma
            layers.append((W, rbm.intercept_hidden_, "Sigmoid"))
    A, b = rec._scaled_head(rec._head())
    temperature = float(getattr(rec, "temperature_", 1.0) or 1.0)   # calibration, if any
    layers.append((A / temperature, b / temperature, "Softmax"))
    return [(np.ascontiguousarray(W, np.float32), np.ascontiguousarray(c, np.float32), act)
            for W, c, act in layers]


def to_onnx(rec, path=None):
    """The ONNX model of a fitted softmax :class:`~tinyplaces.PlaceRecognizer`.

    Parameters
    ----------
    rec : PlaceRecognizer
        Fitted, ``head="softmax"``, ``features`` "dbn" or "pixels".
    path : str or Path, default=None
        Where to write it (written through a temporary file and renamed); None: not
        written.

    Returns
    -------
    onnx.ModelProto
        Input ``tiny`` (n, 768) float32, output ``probabilities`` (n, n_classes) float32,
        columns in the order of ``rec.classes_`` (also in the metadata ``classes``).

    Examples
    --------
    >>> import numpy as np, onnxruntime as ort                    # doctest: +SKIP
    >>> sess = ort.InferenceSession("places.onnx")                 # doctest: +SKIP
    >>> p = sess.run(None, {"tiny": tiny.reshape(1, 768)})[0]      # doctest: +SKIP
    """
    onnx = _onnx()
    from onnx import TensorProto, helper, numpy_helper

    layers = _layers(rec)
    two_rooms = len(rec.classes_) == 2 and layers[-1][0].shape[1] == 1
    dbn = rec.pipeline_.named_steps.get("dbn")
    all_layers = dbn is not None and dbn.output == "all"   # the head reads every layer
    nodes, inits, codes = [], [], []
    x = "tiny"
    for i, (W, c, act) in enumerate(layers):
        if act == "Softmax" and all_layers and len(codes) > 1:
            nodes.append(helper.make_node("Concat", codes, ["codes"], axis=1))
            x = "codes"
        if two_rooms and act == "Softmax":
            # scikit-learn's binary head has one logit z: p = [1 - sigmoid(z), sigmoid(z)]
            # = softmax([0, z]); widen the weights so one Softmax serves both cases
            W = np.concatenate([np.zeros_like(W), W], axis=1)
            c = np.concatenate([np.zeros_like(c), c])
        inits += [numpy_helper.from_array(W, f"W{i}"), numpy_helper.from_array(c, f"b{i}")]
        if act == "centre":
            nodes.append(helper.make_node("Sub", [x, f"b{i}"], [f"c{i}"]))
            nodes.append(helper.make_node("MatMul", [f"c{i}", f"W{i}"], [f"h{i}"]))
            x = f"h{i}"
            continue
        nodes.append(helper.make_node("MatMul", [x, f"W{i}"], [f"z{i}m"]))
        out = f"z{i}" if act else f"h{i}"
        nodes.append(helper.make_node("Add", [f"z{i}m", f"b{i}"], [out]))
        if act == "Sigmoid":
            nodes.append(helper.make_node("Sigmoid", [out], [f"h{i}"]))
            out = f"h{i}"
            codes.append(out)
        elif act == "Softmax":
            nodes.append(helper.make_node("Softmax", [out], ["probabilities"], axis=1))
            out = "probabilities"
        x = out
    k = len(rec.classes_)
    graph = helper.make_graph(
        nodes, "tinyplaces_recognizer",
        [helper.make_tensor_value_info("tiny", TensorProto.FLOAT, ["n", layers[0][0].shape[0]])],
        [helper.make_tensor_value_info("probabilities", TensorProto.FLOAT, ["n", k])],
        initializer=inits)
    from tinyplaces import __version__

    model = helper.make_model(graph, producer_name="tinyplaces", producer_version=__version__,
                              opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = min(model.ir_version, 9)   # readable by ONNX Runtime >= 1.16
    meta = {"classes": json.dumps([str(c) for c in rec.classes_]),
            "threshold": "" if rec.threshold is None else repr(float(rec.threshold)),
            "unknown_label": rec.unknown_label, "input": INPUT_CONVENTION}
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
