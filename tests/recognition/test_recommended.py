"""The recommended settings (issue 10's study) are valid PlaceRecognizer arguments, reach
the layers they name and are the defaults; the paper's settings (``PAPER``) reach the
layers as the paper states them."""

import copy

import numpy as np

from tinyplaces import PlaceRecognizer
from tinyplaces.recognition.recognizer import PAPER, RECOMMENDED


def _data():
    rng = np.random.default_rng(0)
    return rng.random((150, 24, 32), dtype=np.float32), np.repeat(["CR", "KT", "PA"], 50)


def test_recommended_settings_reach_the_whitening_and_the_first_layer():
    before = copy.deepcopy(RECOMMENDED)
    X, y = _data()
    rec = PlaceRecognizer(**{**RECOMMENDED, "n_iter": 1}, random_state=0).fit(X, y)
    zca = rec.pipeline_.named_steps["whiten"]
    assert (zca.epsilon, zca.unit_variance) == (0.001, True)
    first, second = rec.pipeline_.named_steps["dbn"].layers_
    assert first.components_.shape == (512, 768) and second.components_.shape == (128, 512)
    assert (first.learning_rate, first.weight_decay_l1, first.sparsity_target,
            first.sparsity_cost) == (0.01, 0.005, 0.05, 0.5)
    assert second.weight_decay_l1 == 0.0 and second.sparsity_target is None
    assert RECOMMENDED == before                      # fitting left the settings alone


def test_defaults_are_the_recommended_settings():
    X, y = _data()
    a = PlaceRecognizer(n_iter=1, random_state=0).fit(X, y)
    b = PlaceRecognizer(**{**RECOMMENDED, "n_iter": 1}, random_state=0).fit(X, y)
    np.testing.assert_array_equal(a.predict_proba(X), b.predict_proba(X))
    rec = PlaceRecognizer()
    assert (tuple(rec.hidden_layer_sizes), rec.n_iter, rec.batch_size) == ((512, 128), 100,
                                                                            100)


def test_paper_settings_reach_the_layers_as_the_paper_states_them():
    before = copy.deepcopy(PAPER)
    X, y = _data()
    rec = PlaceRecognizer(**{**PAPER, "n_iter": 1}, random_state=0).fit(X, y)
    zca = rec.pipeline_.named_steps["whiten"]
    assert (zca.epsilon, zca.unit_variance) == (0.01, False)
    dbn = rec.pipeline_.named_steps["dbn"]
    assert (dbn.n_iter, dbn.batch_size) == (1, 100)
    first, second = dbn.layers_
    assert first.components_.shape == (256, 768) and second.components_.shape == (128, 256)
    for layer in (first, second):
        assert (layer.learning_rate, layer.weight_decay, layer.momentum,
                layer.weight_decay_l1, layer.sparsity_target) == (0.002, 0.0002, 0.9, 0.0,
                                                                  None)
    assert PAPER == before


def test_default_dbn_params_fit_any_depth():
    X, y = _data()
    for sizes in ((16,), (16, 8, 4)):
        layers = PlaceRecognizer(hidden_layer_sizes=sizes, n_iter=1, random_state=0).fit(
            X, y).pipeline_.named_steps["dbn"].layers_
        assert [layer.weight_decay_l1 for layer in layers] == [0.005] + [0.0] * (len(sizes)
                                                                                 - 1)
