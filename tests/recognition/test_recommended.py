"""The recommended settings (issue 10's study) are valid PlaceRecognizer arguments and
reach the layers they name; the defaults stay the paper's."""

import copy

import numpy as np

from tinyplaces import PlaceRecognizer
from tinyplaces.recognition.recognizer import RECOMMENDED


def test_recommended_settings_reach_the_whitening_and_the_first_layer():
    before = copy.deepcopy(RECOMMENDED)
    rng = np.random.default_rng(0)
    X = rng.random((150, 24, 32), dtype=np.float32)
    y = np.repeat(["CR", "KT", "PA"], 50)
    rec = PlaceRecognizer(**{**RECOMMENDED, "n_iter": 1}, random_state=0).fit(X, y)
    zca = rec.pipeline_.named_steps["whiten"]
    assert (zca.epsilon, zca.unit_variance) == (0.001, True)
    first, second = rec.pipeline_.named_steps["dbn"].layers_
    assert first.components_.shape == (512, 768) and second.components_.shape == (128, 512)
    assert (first.learning_rate, first.weight_decay_l1, first.sparsity_target,
            first.sparsity_cost) == (0.01, 0.005, 0.05, 0.5)
    assert second.weight_decay_l1 == 0.0 and second.sparsity_target is None
    assert RECOMMENDED == before                      # fitting left the settings alone


def test_defaults_are_still_the_papers():
    rec = PlaceRecognizer()
    assert (tuple(rec.hidden_layer_sizes), rec.n_iter, rec.batch_size) == ((256, 128), 100,
                                                                            100)
    assert rec.whitening_params is None and rec.dbn_params is None
