"""save/load: round trips, and truncated, altered, foreign or hostile files."""

import json
import os
import pickle
import random
import signal
import time

import numpy as np
import pytest
from child_process import exit_code, in_child, litter, signalled_before
from safetensors.numpy import save_file
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import Pipeline

from tinyplaces import DBN, BernoulliRBM, GaussianBernoulliRBM, load, save
from tinyplaces.persistence import FORMAT_NAME, _digest


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((200, 10)).astype(np.float32)
    y = np.array(["corridor", "kitchen", "office"])[rng.integers(0, 3, 200)]
    return X, y


@pytest.mark.parametrize("make", [
    lambda: GaussianBernoulliRBM(n_components=5, n_iter=2, learn_sigma=True, random_state=0),
    lambda: DBN((6, 4), n_iter=2, layer_params=[{"learning_rate": 0.01}, {}],
                random_state=0),
])
def test_round_trip_keeps_params_fitted_state_and_outputs(make, data, tmp_path):
    X, _ = data
    est = make().fit(X)
    back = load(save(est, tmp_path / "m.safetensors"))
    assert type(back) is type(est)
    assert back.get_params() == est.get_params()
    np.testing.assert_array_equal(back.transform(X), est.transform(X))
    assert back.transform(X).dtype == np.float32


def test_round_trip_of_a_bernoulli_rbm_keeps_history(data, tmp_path):
    X = (data[0] > 0).astype(np.float32)
    est = BernoulliRBM(n_components=3, n_iter=3, random_state=0).fit(X)
    back = load(save(est, tmp_path / "b.safetensors"))
    assert back.history_.keys() == est.history_.keys()
    for key, values in est.history_.items():
        np.testing.assert_array_equal(back.history_[key], values)   # NaN == NaN here
    assert back.n_epochs_ == 3 and back.n_features_in_ == 10


def test_round_trip_of_a_pipeline_with_string_classes(data, tmp_path):
    X, y = data
    pipe = Pipeline([("dbn", DBN((6, 4), n_iter=2, random_state=0)),
                     ("clf", LogisticRegression())]).fit(X, y)
    back = load(save(pipe, tmp_path / "p.safetensors"))
    np.testing.assert_array_equal(back.predict(X), pipe.predict(X))
    np.testing.assert_array_equal(back.classes_, pipe.classes_)


def test_unfitted_estimator_round_trips(tmp_path):
    back = load(save(GaussianBernoulliRBM(n_components=7), tmp_path / "u.safetensors"))
    assert back.n_components == 7 and not hasattr(back, "components_")


def test_truncated_file_is_reported(data, tmp_path):
    path = save(GaussianBernoulliRBM(n_components=3, n_iter=1).fit(data[0]),
                tmp_path / "m.safetensors")
    raw = path.read_bytes()
    for cut in (4, len(raw) // 3, len(raw) - 10):
        bad = tmp_path / f"cut{cut}.safetensors"
        bad.write_bytes(raw[:cut])
        with pytest.raises(ValueError, match="truncated|not a readable"):
            load(bad)


def test_altered_file_is_reported(data, tmp_path):
    path = save(GaussianBernoulliRBM(n_components=3, n_iter=1).fit(data[0]),
                tmp_path / "m.safetensors")
    raw = bytearray(path.read_bytes())
    raw[-3] ^= 0x01                                  # flip one bit of the weights
    path.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="altered"):
        load(path)


def test_foreign_files_are_reported(tmp_path):
    other = tmp_path / "other.safetensors"
    save_file({"w": np.zeros(3, dtype=np.float32)}, str(other))
    with pytest.raises(ValueError, match="not a tinyplaces model"):
        load(other)
    pickled = tmp_path / "model.pkl"
    pickled.write_bytes(pickle.dumps({"a": 1}))
    with pytest.raises(ValueError, match="not a readable"):
        load(pickled)
    with pytest.raises(FileNotFoundError, match="no model file"):
        load(tmp_path / "missing.safetensors")


def _forge(tmp_path, tree, version="1"):
    tree_json = json.dumps(tree)
    meta = {"format": FORMAT_NAME, "format_version": version, "tree": tree_json,
            "sha256": _digest(tree_json, {})}
    path = tmp_path / "forged.safetensors"
    save_file({}, str(path), metadata=meta)
    return path


def test_a_file_naming_another_class_is_refused_without_executing_it(tmp_path,
                                                                     monkeypatch):
    called = []
    monkeypatch.setattr("os.system", lambda *a: called.append(a))
    path = _forge(tmp_path, {"__estimator__": "os.system",
                             "params": {"__dict__": {}}, "fitted": {"__dict__": {}}})
    with pytest.raises(ValueError, match="not allowed"):
        load(path)
    assert called == []


@pytest.mark.parametrize("module", ["tinyplaces.cli.__main__", "tinyplaces.cli"])
def test_a_file_naming_a_class_of_another_tinyplaces_module_imports_nothing(tmp_path,
                                                                          module):
    """A forged file (its digest recomputed) naming a class in a tinyplaces module that
    defines no estimator is refused before that module is imported: importing the CLI's
    ``__main__`` ran the command line with the process's arguments."""
    import sys

    sys.modules.pop("tinyplaces.cli.__main__", None)
    before = set(sys.modules)
    path = _forge(tmp_path, {"__estimator__": f"{module}.X",
                             "params": {"__dict__": {}}, "fitted": {"__dict__": {}}})
    with pytest.raises(ValueError, match="not allowed"):
        load(path)
    assert "tinyplaces.cli.__main__" not in set(sys.modules) - before


def test_the_modules_load_may_import_are_those_that_define_estimators():
    """``persistence._ESTIMATOR_MODULES`` is every tinyplaces module that defines a
    public estimator (so that no model of a new one fails to load), and no other."""
    import importlib
    import pkgutil

    from sklearn.base import BaseEstimator

    import tinyplaces
    from tinyplaces.persistence import _ESTIMATOR_MODULES

    found = set()
    for info in pkgutil.walk_packages(tinyplaces.__path__, "tinyplaces."):
        if info.name.endswith("__main__"):
            continue
        try:
            module = importlib.import_module(info.name)
        except ImportError:          # an extra that is not installed (rospy)
            continue
        if any(isinstance(c, type) and issubclass(c, BaseEstimator)
               and c.__module__ == info.name and not n.startswith("_")
               for n, c in vars(module).items()):
            found.add(info.name)
    assert found == set(_ESTIMATOR_MODULES)


def test_newer_format_versions_are_refused(tmp_path):
    with pytest.raises(ValueError, match="format version '99'"):
        load(_forge(tmp_path, None, version="99"))


def test_unsaveable_values_are_named(tmp_path):
    rbm = GaussianBernoulliRBM(random_state=np.random.default_rng(0))
    with pytest.raises(ValueError, match="random_state.*Generator|type Generator"):
        save(rbm, tmp_path / "x.safetensors")


def _forge_model(tmp_path, node):
    return _forge(tmp_path, node)


def _rbm_node(**over):
    node = {"__estimator__": "tinyplaces.rbm.bernoulli.BernoulliRBM",
            "params": {"__dict__": {"n_components": 3}}, "fitted": {"__dict__": {}}}
    node.update(over)
    return node


@pytest.mark.parametrize("node,match", [
    (_rbm_node(params={"__dict__": {"n_compnents": 3}}), "unknown parameters"),
    (_rbm_node(params=None), "without a dict of params"),
    (_rbm_node(fitted=[1, 2]), "without a dict of params"),
    (_rbm_node(fitted={"__dict__": {"__dict__": {"__dict__": {}}}}),
     "not a fitted-attribute name"),
    (_rbm_node(fitted={"__dict__": {"transform": 1}}), "not a fitted-attribute name"),
    (_rbm_node(fitted={"__dict__": {"n_components": 5}}), "not a fitted-attribute name"),
    ({"__npscalar__": "zzz", "value": 1}, "malformed|unsupported dtype|not understood"),
    ({"__float__": {"x": 1}}, "malformed"),
    ({"__textarray__": [1], "shape": "x"}, "malformed"),
    ({"__dict__": {"a": 1}}, "no estimator"),
    ({"__estimator__": "tinyplaces.persistence.BaseEstimator", "params": {"__dict__": {}},
      "fitted": {"__dict__": {}}}, "not allowed"),
    ({"__estimator__": "tinyplaces.rbm._base._BaseRBM", "params": {"__dict__": {}},
      "fitted": {"__dict__": {}}}, "not allowed"),
])
def test_crafted_model_descriptions_raise_value_error(node, match, tmp_path):
    with pytest.raises(ValueError, match=match):
        load(_forge_model(tmp_path, node))


def test_deeply_nested_description_is_a_value_error(tmp_path):
    node = 1
    for _ in range(50000):
        node = [node]
    tree_json = "[" * 50000 + "1" + "]" * 50000
    meta = {"format": FORMAT_NAME, "format_version": "1", "tree": tree_json,
            "sha256": _digest(tree_json, {})}
    path = tmp_path / "deep.safetensors"
    save_file({}, str(path), metadata=meta)
    with pytest.raises(ValueError, match="malformed"):
        load(path)


def test_save_refuses_what_load_would_refuse(tmp_path):
    from sklearn.decomposition import PCA

    with pytest.raises(ValueError, match="cannot save model.*not allowed"):
        save(PCA(n_components=2).fit(np.eye(4)), tmp_path / "pca.safetensors")


def test_nested_dict_keys_with_dots_do_not_collide(tmp_path):
    rbm = GaussianBernoulliRBM(n_components=2)
    rbm.extra_ = {"a.b": np.zeros(3), "a": {"b": np.ones(3)}}
    back = load(save(rbm, tmp_path / "d.safetensors"))
    np.testing.assert_array_equal(back.extra_["a.b"], np.zeros(3))
    np.testing.assert_array_equal(back.extra_["a"]["b"], np.ones(3))


def test_partial_fit_after_load_continues_training(data, tmp_path):
    X = data[0]
    rbm = GaussianBernoulliRBM(n_components=4, n_iter=2, persistent=True,
                               random_state=0).fit(X)
    back = load(save(rbm, tmp_path / "m.safetensors"))
    back.partial_fit(X)
    assert back.n_epochs_ == 3 and np.isfinite(back.components_).all()


def _big_model(n_components=5000):
    """An RBM with 15 MB of weights (768 x 5000 float32), fitted state set by hand."""
    rbm = GaussianBernoulliRBM(n_components=n_components)
    rng = np.random.default_rng(0)
    rbm.components_ = rng.standard_normal((n_components, 768)).astype(np.float32)
    rbm.intercept_hidden_ = np.zeros(n_components, np.float32)
    rbm.intercept_visible_ = np.zeros(768, np.float32)
    return rbm


def test_saving_onto_a_folder_is_refused_before_anything_is_written(tmp_path):
    folder = tmp_path / "img"
    folder.mkdir()
    (folder / "keep.txt").write_text("keep me")
    with pytest.raises(ValueError, match=r"img: it is a folder; give a file name, such as "
                                         r".*img/model.safetensors"):
        save(_big_model(), folder)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["img"]  # no img.tmp
    assert [p.name for p in folder.iterdir()] == ["keep.txt"]


def test_a_failed_save_leaves_no_temporary_file(tmp_path, monkeypatch):
    model = tmp_path / "m.safetensors"
    save(_big_model(10), model)

    def fails(src, dst):
        raise OSError(5, "Input/output error", str(dst))

    monkeypatch.setattr(os, "replace", fails)  # the new file is written, then this fails
    with pytest.raises(OSError, match="Input/output error"):
        save(_big_model(20), model)
    monkeypatch.undo()
    assert litter(tmp_path, "m.safetensors") == []
    assert load(model).n_components == 10  # the old model, whole


def test_ctrl_c_during_save_leaves_the_old_or_new_model_and_no_temporary_file(tmp_path):
    rbm = _big_model()
    model = tmp_path / "out" / "m.safetensors"
    model.parent.mkdir()
    rng = random.Random(0)
    codes = []
    ready = tmp_path / "ready"

    def work():
        save(rbm, model)
        ready.touch()  # from here on it is writing again and again
        while True:
            save(rbm, model)

    # a few seconds of interrupts, and at least 3 of them however loaded the machine
    # (each needs a fork and a first save; give up after 120 s)
    start = time.monotonic()
    while time.monotonic() - start < 3.0 or (len(codes) < 3
                                              and time.monotonic() - start < 120):
        ready.unlink(missing_ok=True)
        pid = in_child(work, tmp_path)
        while not ready.exists():
            time.sleep(0.001)
        time.sleep(rng.uniform(0, 0.15))  # about one save
        os.kill(pid, signal.SIGINT)
        codes.append(exit_code(pid))
        assert litter(model.parent, model.name) == []
        if model.exists():
            assert np.array_equal(load(model).components_, rbm.components_)
    errors = [p.read_text() for p in tmp_path.glob("*.txt")]
    assert set(codes) == {130}, errors[:1]
    assert len(codes) >= 3


def test_ctrl_c_just_before_the_rename_is_held_until_the_model_is_in_place(tmp_path):
    rbm = _big_model(100)
    model = tmp_path / "out" / "m.safetensors"
    model.parent.mkdir()
    pid = in_child(signalled_before("replace", signal.SIGINT, lambda: save(rbm, model)), tmp_path)
    assert exit_code(pid) == 130  # interrupted, after the save
    assert litter(model.parent, model.name) == []
    assert np.array_equal(load(model).components_, rbm.components_)


def test_a_killed_save_s_temporary_file_is_removed_by_the_next_save(tmp_path):
    rbm = _big_model(100)
    model = tmp_path / "out" / "m.safetensors"
    model.parent.mkdir()
    pid = in_child(signalled_before("replace", signal.SIGKILL, lambda: save(rbm, model)), tmp_path)
    assert exit_code(pid) == -signal.SIGKILL
    (left,) = litter(model.parent)  # SIGKILL runs no cleanup
    assert left.startswith(".m.safetensors.tmp-")
    save(rbm, model)
    assert litter(model.parent, model.name) == []
    # a temporary file of a process that still runs (this one) is left alone
    from tinyplaces._atomic import temporary_sibling

    mine = temporary_sibling(model)
    mine.write_bytes(b"being written")
    save(rbm, model)
    assert litter(model.parent, model.name) == [mine.name]


def test_a_model_saved_before_both_layers_codes_and_the_last_two_statistics_loads_as_it_was(
        tmp_path):
    """A file written before ``DBN(output=...)``, the ``neighbour`` and the ``clipped``
    statistics and ``NoveltyDetector(below_cut=...)`` (rewritten here as that version
    wrote it): its DBN reads the top layer, it has no neighbour bank, and its
    8-statistic detector scores the first 8 columns by their max, as it did."""
    from safetensors import safe_open
    from safetensors.numpy import save as st_save

    from tinyplaces import PlaceRecognizer
    from tinyplaces.recognition.recognizer import default_dbn_params

    rng = np.random.default_rng(1)
    protos = rng.random((3, 6, 8))
    X = np.concatenate([np.clip(np.kron(p, np.ones((4, 4))) + 0.2 * rng.standard_normal(
        (400, 24, 32)), 0, 1) for p in protos]).reshape(-1, 768).astype(np.float32)
    y = np.repeat(["CR", "KT", "PA"], 400)
    top = {"layer_params": default_dbn_params(2)["layer_params"]}    # output="top"
    rec = PlaceRecognizer(hidden_layer_sizes=(24, 12), n_iter=2, dbn_params=top,
                          whitening_params={"epsilon": 0.1, "unit_variance": True},
                          fine_tune=False, random_state=0).fit(X, y)   # as models were
    path = save(rec, tmp_path / "new.safetensors")
    with safe_open(str(path), framework="np") as f:
        meta, arrays = f.metadata(), {k: f.get_tensor(k) for k in f.keys()}
    tree = json.loads(meta["tree"])
    done = set()

    def older(node):
        if isinstance(node, dict):
            kind = node.get("__estimator__", "")
            if kind.endswith(".DBN"):
                del node["params"]["__dict__"]["output"]
                done.add("output")
            elif kind.endswith(".PlaceRecognizer"):
                del node["fitted"]["__dict__"]["novelty_neighbours_"]
                del node["fitted"]["__dict__"]["fine_tuned_"]   # before fine_tune="auto"
                done.add("bank")
            elif kind.endswith(".OrientationMLP"):   # before its shifted copies
                del node["params"]["__dict__"]["max_shift"]
                done.add("orientation")
            elif kind.endswith(".NoveltyDetector"):
                fitted = node["fitted"]["__dict__"]
                for name in ("center_", "scale_high_", "scale_low_"):
                    key = fitted[name]["__array__"]
                    arrays[key] = arrays[key][:8]
                fitted["statistic_names_"] = fitted["statistic_names_"][:8]
                del fitted["below_cut_"], fitted["sum_median_"]
                del node["params"]["__dict__"]["below_cut"]
                done.add("detector")
            for value in node.values():
                older(value)
        elif isinstance(node, list):
            for value in node:
                older(value)

    older(tree)
    assert done == {"output", "bank", "detector", "orientation"}
    meta["tree"] = json.dumps(tree, separators=(",", ":"))
    meta["sha256"] = _digest(meta["tree"], arrays)
    (tmp_path / "old.safetensors").write_bytes(st_save(arrays, metadata=meta))
    old = load(tmp_path / "old.safetensors")
    assert old.pipeline_.named_steps["dbn"].output == "top"
    assert not hasattr(old, "novelty_neighbours_") and len(old.novelty_.center_) == 8
    np.testing.assert_array_equal(old.predict_proba(X[:50]), rec.predict_proba(X[:50]))
    np.testing.assert_array_equal(old.novelty_orientation_.decision_function(X[:50]),
                                  rec.novelty_orientation_.decision_function(X[:50]))
    S = old._novelty_statistics(X[:50])                     # all columns; the bank's 0
    assert np.all(S[:, 8] == 0)
    np.testing.assert_allclose(old.novelty_score(X[:50]),
                               old.novelty_._z(S[:, :8]).max(axis=1))
    assert old.predict(X[:5], novelty=True).shape == (5,)


def _estimators(node, suffix):
    """The JSON nodes of the estimators whose class name ends with ``suffix``."""
    if isinstance(node, dict):
        if node.get("__estimator__", "").endswith(suffix):
            yield node
        for value in node.values():
            yield from _estimators(value, suffix)
    elif isinstance(node, list):
        for value in node:
            yield from _estimators(value, suffix)


def _fitted(tree, suffix):
    return next(_estimators(tree, suffix))["fitted"]["__dict__"]


def _negative_temperature(tree, arrays):
    _fitted(tree, ".PlaceRecognizer")["temperature_"] = -1.0


def _negative_transition(tree, arrays):
    key = _fitted(tree, ".HMMFilter")["transmat_"]["__array__"]
    t = arrays[key].copy()
    t[0, :2] = [2.0, -1.0 - t[0, 2:].sum()]
    arrays[key] = t


def _nan_cut(tree, arrays):
    _fitted(tree, ".NoveltyDetector")["novelty_threshold_"] = {"__float__": "nan"}


def _nan_centre(tree, arrays):
    key = _fitted(tree, ".NoveltyDetector")["center_"]["__array__"]
    arrays[key] = np.full_like(arrays[key], np.nan)


def _cut_whitening(tree, arrays):
    key = _fitted(tree, ".ZCAWhitening")["components_"]["__array__"]
    arrays[key] = arrays[key][:100]       # (100, 768): the product cannot be taken


def _infinite_weights(tree, arrays):
    key = _fitted(tree, ".LogisticRegression")["coef_"]["__array__"]
    arrays[key] = np.full_like(arrays[key], np.inf)


@pytest.fixture(scope="module")
def recognizer_file(tmp_path_factory):
    from tinyplaces import PlaceRecognizer

    rng = np.random.default_rng(2)
    protos = rng.random((3, 6, 8))
    X = np.concatenate([np.clip(np.kron(p, np.ones((4, 4))) + 0.2 * rng.standard_normal(
        (200, 24, 32)), 0, 1) for p in protos]).reshape(-1, 768).astype(np.float32)
    y = np.repeat(["CR", "KT", "PA"], 200)
    rec = PlaceRecognizer(hidden_layer_sizes=(24, 12), n_iter=2, fine_tune=False,
                          whitening_params={"epsilon": 0.1},
                          random_state=0).fit(X, y, lengths=[200, 200, 200])
    return save(rec, tmp_path_factory.mktemp("model") / "rec.safetensors"), X


@pytest.mark.parametrize("edit, match", [
    (_negative_temperature, r"PlaceRecognizer .*temperature_ must be a positive number; "
                            r"got -1\.0"),
    (_negative_transition, r"HMMFilter .*HMMFilter.transmat_ must hold probabilities"),
    (_nan_cut, r"NoveltyDetector .*novelty_threshold_ must be a number; got nan"),
    (_nan_centre, r"novelty score that is not a number"),
    (_cut_whitening, r"PlaceRecognizer cannot recognize a frame: "),
    (_infinite_weights, r"gives no probabilities of its 3 classes"),
])
def test_an_edited_model_whose_values_cannot_work_is_refused_naming_them(
        recognizer_file, edit, match, tmp_path):
    """A file whose arrays were edited and its digest recomputed loaded and then gave
    wrong answers without a word (a negative temperature turned every probability round;
    a NaN cut called no frame novel), or failed at the first frame with NumPy's own
    error; now load refuses it, naming the file, the part and what is wrong."""
    from safetensors import safe_open
    from safetensors.numpy import save as st_save

    path, X = recognizer_file
    assert load(path).predict(X[:3]).shape == (3,)      # the file as saved loads
    with safe_open(str(path), framework="np") as f:
        meta, arrays = f.metadata(), {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
    tree = json.loads(meta["tree"])
    edit(tree, arrays)
    meta["tree"] = json.dumps(tree, separators=(",", ":"))
    meta["sha256"] = _digest(meta["tree"], arrays)
    forged = tmp_path / "forged.safetensors"
    forged.write_bytes(st_save(arrays, metadata=meta))
    with pytest.raises(ValueError, match=match) as caught:
        load(forged)
    message = str(caught.value)
    assert message.startswith(f"{forged}: model file's ") and "\n" not in message


def test_a_model_saved_by_an_older_scikit_learn_loads_without_its_removed_parameters(
        data, tmp_path):
    """scikit-learn 1.6 saved LogisticRegression(multi_class="deprecated"); a later
    version removed the parameter and such files failed to load there. A removed
    parameter at scikit-learn's "deprecated" value (its default, which changes nothing)
    is dropped; at any other value the file is refused, naming both versions."""
    import sklearn
    from safetensors import safe_open
    from safetensors.numpy import save as st_save

    X, y = data
    clf = LogisticRegression(max_iter=200).fit(X, y)
    path = save(clf, tmp_path / "new.safetensors")
    with safe_open(str(path), framework="np") as f:
        meta, arrays = f.metadata(), {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
    assert meta["sklearn_version"] == sklearn.__version__

    def as_written_by(version, value):
        tree = json.loads(meta["tree"])
        tree["params"]["__dict__"]["a_removed_parameter"] = value
        old = {**meta, "tree": json.dumps(tree, separators=(",", ":")),
               "sklearn_version": version}
        old["sha256"] = _digest(old["tree"], arrays)
        out = tmp_path / f"{version}-{value}.safetensors"
        out.write_bytes(st_save(arrays, metadata=old))
        return out

    back = load(as_written_by("1.6.1", "deprecated"))
    np.testing.assert_array_equal(back.predict_proba(X), clf.predict_proba(X))
    with pytest.raises(ValueError, match=r"unknown parameters \['a_removed_parameter'\] "
                                         r"\(saved with scikit-learn 1\.6\.1; this is "
                                         rf"scikit-learn {sklearn.__version__}\)"):
        load(as_written_by("1.6.1", "ovr"))
