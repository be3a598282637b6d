"""L1 weight decay and the learning-rate schedule: exact update steps, both backends."""

import numpy as np
import pytest

from tinyplaces import BernoulliRBM, GaussianBernoulliRBM

_BACKENDS = ["numpy", pytest.param("torch", marks=pytest.mark.skipif(
    __import__("importlib").util.find_spec("torch") is None, reason="torch not installed"))]


def _fit(cls, X, backend, n_iter, **kw):
    """Full-batch, no momentum, no held-out rows: each epoch is one exact step."""
    return cls(n_components=3, learning_rate=0.05, batch_size=len(X), n_iter=n_iter,
               momentum=0.0, initial_momentum=0.0, validation_fraction=0,
               backend=backend, random_state=0, **kw).fit(X)


@pytest.mark.parametrize("backend", _BACKENDS)
@pytest.mark.parametrize("cls", [BernoulliRBM, GaussianBernoulliRBM])
def test_l1_weight_decay_moves_each_weight_by_lr_l1_towards_zero(cls, backend):
    X = (np.random.default_rng(1).random((20, 6)) < 0.4).astype(np.float64)
    W0 = _fit(cls, X, backend, 0).components_
    plain = _fit(cls, X, backend, 1, weight_decay=0.0).components_
    l1 = _fit(cls, X, backend, 1, weight_decay=0.0, weight_decay_l1=0.02).components_
    # same seed, same samples: the runs differ only by the penalty's step
    np.testing.assert_allclose(l1 - plain, -0.05 * 0.02 * np.sign(W0), atol=1e-12)


def test_l1_weight_decay_makes_weights_sparse():
    X = np.random.default_rng(2).standard_normal((600, 20))
    common = dict(n_components=10, n_iter=30, learning_rate=0.01, random_state=0)
    dense = GaussianBernoulliRBM(**common).fit(X).components_
    sparse = GaussianBernoulliRBM(weight_decay_l1=0.05, **common).fit(X).components_
    assert np.mean(np.abs(sparse) < 1e-3) > np.mean(np.abs(dense) < 1e-3) + 0.3


def test_linear_schedule_rates_by_epoch():
    rbm = GaussianBernoulliRBM(learning_rate=0.1, n_iter=4, learning_rate_schedule="linear")
    rates = [rbm._epoch_learning_rate(e) for e in range(6)]
    np.testing.assert_allclose(rates, [0.1, 0.075, 0.05, 0.025, 0.025, 0.025])
    const = GaussianBernoulliRBM(learning_rate=0.1, n_iter=4)
    assert [const._epoch_learning_rate(e) for e in range(6)] == [0.1] * 6


@pytest.mark.parametrize("backend", _BACKENDS)
def test_linear_schedule_halves_the_second_of_two_steps(backend):
    """Epoch 1 of 2 is a full step in either schedule (the same W_1); epoch 2 takes the
    same gradient at half the rate: W_2(linear) - W_1 = (W_2(constant) - W_1) / 2."""
    X = np.random.default_rng(3).standard_normal((20, 6))
    W1 = _fit(GaussianBernoulliRBM, X, backend, 1, weight_decay=0.0).components_
    const = _fit(GaussianBernoulliRBM, X, backend, 2, weight_decay=0.0).components_
    linear = _fit(GaussianBernoulliRBM, X, backend, 2, weight_decay=0.0,
                  learning_rate_schedule="linear").components_
    np.testing.assert_allclose(linear - W1, (const - W1) / 2, atol=1e-12)


def test_new_parameters_are_checked_in_the_one_message_form():
    with pytest.raises(ValueError, match="The 'weight_decay_l1' parameter of "
                       "GaussianBernoulliRBM must be a float in the range \\[0.0, inf\\)"):
        GaussianBernoulliRBM(weight_decay_l1=-1).fit(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="The 'learning_rate_schedule' parameter of "
                       "BernoulliRBM must be a str among"):
        BernoulliRBM(learning_rate_schedule="cosine").fit(np.zeros((5, 3)))
