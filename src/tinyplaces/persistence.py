"""Save and load fitted estimators without pickle.

A model file is one `safetensors <https://github.com/huggingface/safetensors>`_ file:
every array of the model is a tensor, and the header's metadata holds a JSON tree that
describes the estimator (class name, ``get_params``, fitted attributes), a format
version, and a SHA-256 digest of the tree and all tensor bytes.

Loading parses JSON and raw arrays only. The classes it may construct are allow-listed
(public estimators defined in ``tinyplaces`` modules and a few scikit-learn ones); their
``__init__`` only stores keyword arguments, and only names of the fitted-attribute form
(``coef_``) are set on them. Nothing in the file is ever executed. A truncated, altered or
foreign file raises ``ValueError`` saying which. The digest detects damage, not malice:
whoever forges a file can recompute it (the allow-list is what keeps a forged file
harmless). What a file's values must satisfy to work is checked on load by the classes
that hold them (``_check_loaded``: a positive temperature, a filter's probabilities, a
numeric novelty cut, a recognizer's probe of three frames), so an edited file is refused
naming the part, not answered wrongly.

What is saved of an estimator: ``get_params(deep=False)`` and every public attribute
ending in ``_`` (scikit-learn's fitted state). Private optimiser state (momentum
velocities, persistent chains) is not saved: ``partial_fit`` after ``load`` starts with
fresh velocities.
"""

import hashlib
import importlib
import json
import math
import re
from pathlib import Path

import numpy as np
import sklearn
from sklearn.base import BaseEstimator

from tinyplaces._atomic import write_bytes
from tinyplaces.exceptions import InputError, InputNotFoundError

__all__ = ["FORMAT_VERSION", "load", "save"]

FORMAT_NAME = "tinyplaces-model"
FORMAT_VERSION = 1

# scikit-learn classes a model may contain, by public import path
_SKLEARN_ALLOWED = {
    "sklearn.pipeline.Pipeline",
    "sklearn.linear_model.LogisticRegression",
    "sklearn.svm.LinearSVC",
    "sklearn.preprocessing.StandardScaler",
    "sklearn.preprocessing.LabelEncoder",
}
_SAFE_DTYPES = {"b", "i", "u", "f"}

# The tinyplaces modules that define the estimators a model may contain. Only these are
# imported by name from a file: importing any other module a file names (a script's
# ``__main__``, a module with import-time work) would run its code before any check
# (``tests/test_persistence.py`` holds this set to the package's estimator modules).
_ESTIMATOR_MODULES = frozenset({
    "tinyplaces.experiments.baselines",
    "tinyplaces.preprocessing.tinyimages",
    "tinyplaces.preprocessing.whitening",
    "tinyplaces.rbm.bernoulli",
    "tinyplaces.rbm.dbn",
    "tinyplaces.rbm.gaussian",
    "tinyplaces.recognition.calibration",
    "tinyplaces.recognition.cnn",
    "tinyplaces.recognition.novelty",
    "tinyplaces.recognition.recognizer",
    "tinyplaces.recognition.temporal",
})


def _class_path(cls):
    for public in _SKLEARN_ALLOWED:
        module, name = public.rsplit(".", 1)
        if cls.__name__ == name and cls.__module__.startswith(module):
            return public
    return f"{cls.__module__}.{cls.__qualname__}"


def _resolve_class(path):
    """The estimator class named ``path``, if it is allowed.

    Allowed: the listed scikit-learn classes, and public estimator classes *defined* in
    one of tinyplaces' estimator modules (not names merely imported there). Nothing else
    is imported.
    """
    if not isinstance(path, str) or "." not in path:
        raise InputError(f"model file names an invalid class {path!r}")
    module, name = path.rsplit(".", 1)
    ours = module in _ESTIMATOR_MODULES and not name.startswith("_")
    if not (ours or path in _SKLEARN_ALLOWED):
        raise InputError(f"model file names class {path!r}, which is not allowed: only "
                         "tinyplaces estimators and " + ", ".join(sorted(_SKLEARN_ALLOWED))
                         + " can be loaded")
    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise InputError(f"model file names class {path!r}, which this version of "
                         "tinyplaces does not have") from exc
    if not (isinstance(cls, type) and issubclass(cls, BaseEstimator)):
        raise InputError(f"model file names {path!r}, which is not an estimator class")
    if ours and cls.__module__ != module:
        raise InputError(f"model file names class {path!r}, which is not allowed: it is "
                         f"defined in {cls.__module__}, not in a tinyplaces module")
    return cls


_FITTED_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*_$")


class _Encoder:
    """Turns an object tree into JSON-able values plus a dict of named arrays."""

    def __init__(self):
        self.arrays = {}   # "a<k>" -> array; the tree says where each one belongs

    def encode(self, obj, where):
        if obj is None or isinstance(obj, (bool, str)):
            return obj
        if isinstance(obj, (int, np.integer)) and not isinstance(obj, np.bool_):
            return int(obj) if isinstance(obj, int) else {"__npscalar__": obj.dtype.str,
                                                          "value": int(obj)}
        if isinstance(obj, float):
            return obj if math.isfinite(obj) else {"__float__": repr(obj)}
        if isinstance(obj, (np.floating, np.bool_)):
            value = obj.item()
            if isinstance(value, float) and not math.isfinite(value):
                value = {"__float__": repr(value)}
            return {"__npscalar__": obj.dtype.str, "value": value}
        if isinstance(obj, np.ndarray):
            return self._encode_array(obj, where)
        if isinstance(obj, BaseEstimator):
            return self._encode_estimator(obj, where)
        if isinstance(obj, (list, tuple)):
            items = [self.encode(x, f"{where}.{i}") for i, x in enumerate(obj)]
            return {"__tuple__": items} if isinstance(obj, tuple) else items
        if isinstance(obj, dict):
            if not all(isinstance(k, str) for k in obj):
                raise InputError(f"cannot save {where}: dict keys must be strings")
            return {"__dict__": {k: self.encode(v, f"{where}.{k}") for k, v in obj.items()}}
        raise InputError(f"cannot save {where}: values of type {type(obj).__name__} are not "
                         "supported (arrays, numbers, strings, lists, dicts and estimators "
                         "are; give random_state as an int or None)")

    def _encode_array(self, arr, where):
        if arr.dtype.kind in _SAFE_DTYPES:
            key = f"a{len(self.arrays)}"
            self.arrays[key] = np.ascontiguousarray(arr)
            return {"__array__": key, "at": where}
        if arr.dtype.kind in "UO":
            flat = arr.ravel().tolist()
            if not all(isinstance(x, (str, int, float, bool)) for x in flat):
                raise InputError(f"cannot save {where}: object array holds values other "
                                 "than strings and numbers")
            return {"__textarray__": flat, "shape": list(arr.shape), "kind": arr.dtype.kind}
        raise InputError(f"cannot save {where}: arrays of dtype {arr.dtype} are not supported")

    def _encode_estimator(self, est, where):
        path = _class_path(type(est))
        try:
            _resolve_class(path)        # refuse now what load would refuse later
        except ValueError as exc:
            raise InputError(f"cannot save {where}: {exc}") from None
        params = est.get_params(deep=False)
        fitted = {k: v for k, v in vars(est).items()
                  if k.endswith("_") and not k.startswith("_") and k not in params}
        return {"__estimator__": path,
                "params": self.encode(params, f"{where}.params"),
                "fitted": self.encode(fitted, f"{where}.fitted")}


def _decode(node, arrays):
    if isinstance(node, list):
        return [_decode(x, arrays) for x in node]
    if not isinstance(node, dict):
        return node
    if "__array__" in node:
        try:
            return arrays[node["__array__"]]
        except KeyError:
            raise InputError(f"model file lacks array {node['__array__']!r}") from None
    if "__float__" in node:
        return float(node["__float__"])
    if "__npscalar__" in node:
        dtype = np.dtype(node["__npscalar__"])
        if dtype.kind not in _SAFE_DTYPES:
            raise InputError(f"model file holds a scalar of unsupported dtype {dtype}")
        return dtype.type(node["value"])
    if "__tuple__" in node:
        return tuple(_decode(x, arrays) for x in node["__tuple__"])
    if "__dict__" in node:
        return {k: _decode(v, arrays) for k, v in node["__dict__"].items()}
    if "__textarray__" in node:
        dtype = object if node.get("kind") == "O" else None
        return np.array(node["__textarray__"], dtype=dtype).reshape(node["shape"])
    if "__estimator__" in node:
        cls = _resolve_class(node["__estimator__"])
        params = _decode(node.get("params"), arrays)
        fitted = _decode(node.get("fitted"), arrays)
        if not isinstance(params, dict) or not isinstance(fitted, dict):
            raise InputError(f"model file describes {node['__estimator__']} without a "
                             "dict of params and a dict of fitted attributes")
        valid = set(cls._get_param_names())        # from the signature of __init__
        unknown = set(params) - valid
        if unknown and node["__estimator__"] in _SKLEARN_ALLOWED:
            # a parameter scikit-learn has since removed, saved at the value it gives
            # parameters on their way out ("deprecated": the default, which changes
            # nothing): LogisticRegression's multi_class, as scikit-learn 1.6 saved it
            for name in [k for k in unknown if params[k] == "deprecated"]:
                del params[name]
                unknown.discard(name)
        if unknown:
            raise InputError(f"model file gives {node['__estimator__']} unknown parameters "
                             f"{sorted(unknown)}")
        est = cls(**params)
        for key, value in fitted.items():
            if not _FITTED_NAME.match(key) or key in valid:
                raise InputError(f"model file sets {key!r} on {node['__estimator__']}, "
                                 "which is not a fitted-attribute name")
            setattr(est, key, value)
        check = getattr(est, "_check_loaded", None)  # the class's own invariants
        if check is not None:
            try:
                check()
            except InputError as exc:
                raise InputError(f"model file's {node['__estimator__'].rsplit('.', 1)[1]} "
                                 f"does not hold a working model: {exc} (a file written "
                                 "by other code than tinyplaces.save)") from exc
        return est
    raise InputError(f"model file holds an unknown node with keys {sorted(node)}")


def _digest(tree_json, arrays):
    h = hashlib.sha256(tree_json.encode())
    for key in sorted(arrays):
        arr = arrays[key]
        h.update(f"{key}|{arr.dtype.str}|{arr.shape}".encode())
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def save(obj, path):
    """Save a (fitted or not) estimator to ``path`` (a ``.safetensors`` file).

    Parameters
    ----------
    obj : estimator
        Any tinyplaces estimator, or a scikit-learn Pipeline / LogisticRegression /
        LinearSVC made of allowed parts.
    path : str or Path

    Returns
    -------
    path : Path

    Raises
    ------
    ValueError
        ``path`` is a folder (nothing is written), or ``obj`` holds what cannot be saved.
    FileNotFoundError
        The folder of ``path`` does not exist.

    Examples
    --------
    >>> import numpy as np, tempfile, os
    >>> from tinyplaces import BernoulliRBM, save, load
    >>> X = (np.random.default_rng(0).random((200, 6)) > 0.5).astype(np.float32)
    >>> rbm = BernoulliRBM(n_components=3, n_iter=2, random_state=0).fit(X)
    >>> f = os.path.join(tempfile.mkdtemp(), "rbm.safetensors")
    >>> np.allclose(load(save(rbm, f)).transform(X), rbm.transform(X))
    True
    """
    from safetensors.numpy import save as safetensors_bytes

    if not isinstance(obj, BaseEstimator):
        raise InputError(f"tinyplaces.save saves estimators; got {type(obj).__name__}")
    enc = _Encoder()
    tree = enc.encode(obj, "model")
    tree_json = json.dumps(tree, allow_nan=False, separators=(",", ":"))
    metadata = {"format": FORMAT_NAME, "format_version": str(FORMAT_VERSION),
                "tree": tree_json, "sha256": _digest(tree_json, enc.arrays)}
    try:
        from tinyplaces import __version__

        metadata["tinyplaces_version"] = __version__
    except ImportError:  # pragma: no cover
        pass
    metadata["sklearn_version"] = sklearn.__version__
    path = Path(path)
    if path.is_dir():
        raise InputError(f"cannot save to {path}: it is a folder; give a file name, such as "
                         f"{path / 'model.safetensors'}")
    if not path.parent.is_dir():
        raise InputNotFoundError(f"cannot save to {path}: the folder {path.parent} does not "
                                "exist")
    data = safetensors_bytes(enc.arrays, metadata=metadata)
    # written beside the file under a name of ours (safetensors' save_file would leave
    # its own .tmpXXXX when killed) and renamed onto it
    return write_bytes(path, data)


def load(path):
    """Load an estimator saved by :func:`save`.

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        The file is truncated, altered (digest mismatch), of another format or format
        version, or names a class that is not allowed.
    """
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"no model file at {path}")
    try:
        with safe_open(str(path), framework="np") as f:
            metadata = f.metadata() or {}
            arrays = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise InputError(f"{path} is not a readable tinyplaces model file (truncated, or "
                         f"not a safetensors file at all): {exc}") from exc
    if metadata.get("format") != FORMAT_NAME:
        raise InputError(f"{path} is a safetensors file but not a tinyplaces model (its "
                         f"metadata has no format={FORMAT_NAME!r})")
    version = metadata.get("format_version")
    if version != str(FORMAT_VERSION):
        raise InputError(f"{path} has model format version {version!r}; this tinyplaces "
                         f"reads version {FORMAT_VERSION}")
    tree_json = metadata.get("tree", "")
    if _digest(tree_json, arrays) != metadata.get("sha256"):
        raise InputError(f"{path} has been altered: its contents do not match the SHA-256 "
                         "digest recorded when it was saved")
    saved = metadata.get("sklearn_version")
    versions = (f" (saved with scikit-learn {saved}; this is scikit-learn "
                f"{sklearn.__version__})" if saved and saved != sklearn.__version__ else "")
    try:
        model = _decode(json.loads(tree_json), arrays)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}{versions}") from exc
    except (TypeError, KeyError, AttributeError, IndexError, RecursionError) as exc:
        raise InputError(f"{path} holds a malformed model description "
                         f"({type(exc).__name__}: {exc}){versions}") from exc
    if not isinstance(model, BaseEstimator):
        raise InputError(f"{path} holds no estimator at its top level")
    return model
