"""Estimator contract, input checks, determinism, dtypes and the training options."""

import numpy as np
import pytest
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import GridSearchCV
from sklearn.pipeline import Pipeline
from sklearn.utils.estimator_checks import check_estimator

from tinyplaces import DBN, BernoulliRBM, GaussianBernoulliRBM
from tinyplaces._progress import listening
from tinyplaces.rbm import TrainingDivergedError


class _SquashedBernoulliRBM(BernoulliRBM):
    """BernoulliRBM behind a logistic squashing of its input.

    scikit-learn's generic checks feed real-valued data, which BernoulliRBM rejects by
    design (its input must lie in [0, 1]). Squashing after validation runs every contract
    check on the real training and inference code.
    """

    def _check_input(self, X, reset=False):
        from sklearn.utils.validation import validate_data

        X = validate_data(self, X, reset=reset, dtype=[np.float32, np.float64])
        return (1 / (1 + np.exp(-X))).astype(X.dtype)


def _small_gaussian(**kw):
    return GaussianBernoulliRBM(n_components=4, n_iter=3, batch_size=10, random_state=0, **kw)


def test_gaussian_rbm_passes_check_estimator():
    check_estimator(_small_gaussian())


def test_dbn_passes_check_estimator():
    check_estimator(DBN(hidden_layer_sizes=(4, 3), n_iter=2, batch_size=10, random_state=0))


def test_bernoulli_rbm_passes_check_estimator_on_squashed_input():
    check_estimator(_SquashedBernoulliRBM(n_components=4, n_iter=2, batch_size=10,
                                          random_state=0))


@pytest.mark.parametrize("make", [_small_gaussian,
                                  lambda: BernoulliRBM(n_components=4, n_iter=2,
                                                       random_state=0),
                                  lambda: DBN((4, 3), n_iter=2, random_state=0)])
@pytest.mark.parametrize("bad,match", [
    (np.array([[0.1, np.nan, 0.2]] * 5), "Input X contains NaN"),
    (np.array([[0.1, np.inf, 0.2]] * 5), "Input X contains infinity"),
    (np.array([0.1, 0.2, 0.3]), "Expected 2D array, got 1D array"),
    (np.zeros((0, 3)), "0 sample\\(s\\)"),
    (np.array([["a", "b", "c"]] * 5), "could not convert string to float"),
])
def test_bad_input_raises_value_error_naming_the_problem(make, bad, match):
    with pytest.raises(ValueError, match=match):
        make().fit(bad)


@pytest.mark.parametrize("make", [_small_gaussian, lambda: DBN((4, 3), n_iter=2)])
def test_wrong_number_of_features_is_named(make):
    X = np.random.default_rng(0).random((30, 5))
    est = make().fit(X)
    with pytest.raises(ValueError, match="X has 4 features, but .* is expecting 5 features"):
        est.transform(X[:, :4])


def test_parameter_errors_use_the_one_message_form():
    with pytest.raises(ValueError, match="The 'learning_rate' parameter of "
                       "GaussianBernoulliRBM must be a float in the range \\(0.0, inf\\). "
                       "Got -1 instead."):
        GaussianBernoulliRBM(learning_rate=-1).fit(np.zeros((5, 3)))


def test_bernoulli_rejects_values_outside_the_unit_interval():
    with pytest.raises(ValueError, match="values in \\[0, 1\\]"):
        BernoulliRBM().fit(np.array([[0.0, 2.0]] * 4))


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_same_seed_same_result_different_seed_different_result(backend):
    pytest.importorskip("torch") if backend == "torch" else None
    X = np.random.default_rng(0).standard_normal((300, 10)).astype(np.float32)
    fit = [GaussianBernoulliRBM(n_components=6, n_iter=4, backend=backend,
                                random_state=s).fit(X) for s in (1, 1, 2)]
    np.testing.assert_array_equal(fit[0].components_, fit[1].components_)
    assert fit[0].history_ == fit[1].history_
    assert not np.allclose(fit[0].components_, fit[2].components_)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("cls", [GaussianBernoulliRBM, BernoulliRBM])
def test_dtype_is_kept_throughout_and_input_is_left_unchanged(cls, dtype):
    X = np.random.default_rng(0).random((200, 8)).astype(dtype)
    X0 = X.copy()
    rbm = cls(n_components=5, n_iter=2, random_state=0).fit(X)
    rbm.partial_fit(X)
    np.testing.assert_array_equal(X, X0)
    for arr in (rbm.components_, rbm.intercept_hidden_, rbm.intercept_visible_,
                rbm.transform(X), rbm.reconstruct(X), rbm.gibbs(X, n_steps=2)):
        assert arr.dtype == dtype
    assert rbm.n_epochs_ == 3


def test_partial_fit_returns_self_keeps_float32_and_initialises_once():
    X = np.random.default_rng(0).standard_normal((120, 6)).astype(np.float32)
    rbm = GaussianBernoulliRBM(n_components=3, random_state=0)
    assert rbm.partial_fit(X) is rbm
    W1 = rbm.components_.copy()
    rbm.partial_fit(X)
    assert rbm.components_.dtype == np.float32 and rbm.n_epochs_ == 2
    assert not np.array_equal(W1, rbm.components_)


def test_transform_of_a_row_depends_on_that_row_alone():
    X = np.random.default_rng(0).standard_normal((50, 7))
    rbm = _small_gaussian().fit(X)
    full = rbm.transform(X)
    for i in (0, 17, 49):
        np.testing.assert_allclose(rbm.transform(X[i:i + 1])[0], full[i], rtol=1e-12)
    np.testing.assert_allclose(rbm.transform(X[::-1]), full[::-1], rtol=1e-12)


def test_history_records_reconstruction_error_and_free_energy_gap():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((500, 12))
    rbm = GaussianBernoulliRBM(n_components=8, n_iter=6, learning_rate=0.01,
                               random_state=0).fit(X)
    h = rbm.history_
    assert h["epoch"] == [1, 2, 3, 4, 5, 6]
    assert all(np.isfinite(h["free_energy_gap"]))
    assert h["reconstruction_error"][-1] < h["reconstruction_error"][0]
    no_valid = GaussianBernoulliRBM(n_components=8, n_iter=2, validation_fraction=0,
                                    random_state=0).fit(X)
    assert all(np.isnan(no_valid.history_["free_energy_gap"]))


def test_free_energy_gap_grows_when_a_small_training_set_is_overfitted():
    rng = np.random.default_rng(1)
    X = (rng.random((120, 30)) < 0.5).astype(np.float64)
    rbm = BernoulliRBM(n_components=60, n_iter=150, learning_rate=0.1, batch_size=10,
                       weight_decay=0, validation_fraction=0.5, random_state=0).fit(X)
    gap = rbm.history_["free_energy_gap"]
    assert np.mean(gap[-10:]) > np.mean(gap[:10]) + 1.0


def test_sparsity_target_pulls_the_mean_activation_towards_it():
    X = np.random.default_rng(2).standard_normal((1000, 16))
    common = dict(n_components=20, n_iter=15, learning_rate=0.01, random_state=0)
    plain = GaussianBernoulliRBM(**common).fit(X)
    sparse = GaussianBernoulliRBM(sparsity_target=0.05, sparsity_cost=1.0, **common).fit(X)
    a_plain = plain.transform(X).mean()
    a_sparse = sparse.transform(X).mean()
    assert abs(a_sparse - 0.05) < abs(a_plain - 0.05)
    assert a_sparse < 0.15


def test_learned_sigma_follows_the_data_scale():
    rng = np.random.default_rng(3)
    scale = np.array([0.5, 1.0, 2.0, 3.0])
    X = rng.standard_normal((3000, 4)) * scale
    rbm = GaussianBernoulliRBM(n_components=3, n_iter=10, learning_rate=0.005,
                               learn_sigma=True, random_state=0).fit(X)
    assert np.all(np.diff(rbm.sigma_) > 0)
    np.testing.assert_allclose(rbm.sigma_, scale, rtol=0.25)
    fixed = GaussianBernoulliRBM(n_components=3, n_iter=1, random_state=0).fit(X)
    np.testing.assert_array_equal(fixed.sigma_, 1.0)


@pytest.mark.parametrize("persistent,k,lr,mom", [(False, 1, 0.1, 0.9), (False, 3, 0.1, 0.9),
                                                  (True, 1, 0.05, 0.5)])
def test_cd_variants_learn(persistent, k, lr, mom):
    rng = np.random.default_rng(4)
    protos = (rng.random((2, 10)) < 0.5).astype(float)
    X = np.abs(protos[rng.integers(0, 2, 300)] - (rng.random((300, 10)) < 0.05))
    base = BernoulliRBM(n_components=4, n_iter=0, validation_fraction=0,
                        random_state=0).fit(X).log_likelihood(X)
    rbm = BernoulliRBM(n_components=4, n_iter=40, learning_rate=lr, momentum=mom,
                       batch_size=20, persistent=persistent, n_gibbs_steps=k,
                       validation_fraction=0, random_state=0).fit(X)
    # data entropy ~2.68 nats (2 prototypes, 5% flips)
    assert rbm.log_likelihood(X) > base + 1.0


def test_divergence_stops_with_a_clear_error_and_keeps_finite_weights():
    X = 10 * np.random.default_rng(5).standard_normal((200, 20)).astype(np.float32)
    rbm = GaussianBernoulliRBM(n_components=10, n_iter=50, learning_rate=10.0,
                               random_state=0)
    with pytest.raises(TrainingDivergedError, match="diverged in epoch .*lower learning_rate"):
        rbm.fit(X)
    assert np.isfinite(rbm.components_).all()


def test_works_in_a_pipeline_and_grid_search():
    rng = np.random.default_rng(6)
    y = rng.integers(0, 2, 300)
    X = rng.standard_normal((300, 10)) + 1.5 * y[:, None]
    pipe = Pipeline([("rbm", GaussianBernoulliRBM(n_components=8, n_iter=20,
                                                  learning_rate=0.01, random_state=0)),
                     ("clf", LogisticRegression())])
    search = GridSearchCV(pipe, {"rbm__n_components": [4, 8]}, cv=2).fit(X, y)
    assert search.best_score_ > 0.9
    # the RBM alone scores by exact log-likelihood (hidden side <= 20 units)
    search = GridSearchCV(GaussianBernoulliRBM(n_iter=3, random_state=0),
                          {"n_components": [2, 6]}, cv=2).fit(X)
    assert np.isfinite(search.best_score_)


def test_dbn_stacks_layers_on_hidden_probabilities():
    X = np.random.default_rng(7).standard_normal((300, 12)).astype(np.float32)
    dbn = DBN((8, 5, 3), n_iter=3, layer_params=[{"learning_rate": 0.01},
                                                 {"sparsity_target": 0.1}, {}],
              random_state=0).fit(X)
    types = [type(layer) for layer in dbn.layers_]
    assert types == [GaussianBernoulliRBM, BernoulliRBM, BernoulliRBM]
    assert [layer.n_features_in_ for layer in dbn.layers_] == [12, 8, 5]
    assert dbn.layers_[0].learning_rate == 0.01 and dbn.layers_[1].sparsity_target == 0.1
    H = X
    for layer in dbn.layers_:
        H = layer.transform(H)
    np.testing.assert_array_equal(dbn.transform(X), H)
    assert dbn.transform(X).dtype == np.float32
    # output="all": every layer's probabilities side by side, bottom first; the same
    # training (set_params changes only what transform returns)
    codes, H = [], X
    for layer in dbn.layers_:
        H = layer.transform(H)
        codes.append(H)
    np.testing.assert_array_equal(dbn.set_params(output="all").transform(X),
                                  np.hstack(codes))
    assert dbn.transform(X).shape == (300, 8 + 5 + 3)
    dbn.set_params(output="top")
    # layer 2 was trained on layer 1's probabilities: refitting it on them reproduces it
    again = BernoulliRBM(**dbn.layers_[1].get_params()).fit(dbn.layers_[0].transform(X))
    np.testing.assert_array_equal(again.components_, dbn.layers_[1].components_)


def test_dbn_default_is_the_papers_network():
    dbn = DBN()
    assert dbn.hidden_layer_sizes == (256, 128)
    settings = dbn._layer_settings()
    assert settings[0][0] is GaussianBernoulliRBM and settings[1][0] is BernoulliRBM
    g = GaussianBernoulliRBM()
    assert (g.n_iter, g.batch_size, g.learning_rate, g.weight_decay) == (100, 100, 0.002,
                                                                         0.0002)


def test_dbn_rejects_bad_layer_settings():
    X = np.zeros((20, 4))
    with pytest.raises(ValueError, match="hidden_layer_sizes"):
        DBN(hidden_layer_sizes=(3, 0)).fit(X)
    with pytest.raises(ValueError, match="list of 2 dicts"):
        DBN(hidden_layer_sizes=(3, 2), layer_params=[{}]).fit(X)


def test_persistent_partial_fit_on_fewer_rows_than_the_batch_redraws_chains():
    X = np.random.default_rng(0).standard_normal((300, 6))
    rbm = GaussianBernoulliRBM(n_components=3, batch_size=100, persistent=True,
                               random_state=0)
    rbm.partial_fit(X)
    rbm.partial_fit(X[:50])
    assert rbm.n_epochs_ == 2 and rbm._opt_state["chains"].shape == (50, 6)


def test_divergence_with_learned_sigma_restores_sigma_too():
    X = 10 * np.random.default_rng(5).standard_normal((200, 3))
    rbm = GaussianBernoulliRBM(n_components=2, n_iter=50, learning_rate=5.0,
                               learn_sigma=True, random_state=0)
    with pytest.raises(TrainingDivergedError):
        rbm.fit(X)
    assert np.isfinite(rbm.sigma_).all() and np.isfinite(rbm.components_).all()


def test_real_bernoulli_rbm_fails_contract_checks_only_through_its_input_range():
    """On scikit-learn's generic real-valued data BernoulliRBM refuses values outside
    [0, 1] by design; every check it fails must fail for that reason and no other."""
    results = check_estimator(BernoulliRBM(n_components=4, n_iter=2, batch_size=10,
                                           random_state=0), on_fail=None)
    failed = [r for r in results if r["status"] == "failed"]
    assert failed, "scikit-learn's generic data now stays in [0, 1]: list no failures"
    for r in failed:
        assert "values in [0, 1]" in str(r["exception"]) or \
            "negative input values" in str(r["exception"]), (r["check_name"], r["exception"])


def test_dbn_layer_params_with_unknown_keys_are_named():
    with pytest.raises(ValueError, match="unknown keys \\['learnig_rate'\\] for layer 0"):
        DBN((3, 2), layer_params=[{"learnig_rate": 0.1}, {}]).fit(np.zeros((20, 4)))


def test_training_reports_each_epoch_as_progress():
    X = np.random.default_rng(8).standard_normal((120, 5)).astype(np.float32)
    seen = []
    with listening(lambda stage, done, total: seen.append((stage, done, total))):
        DBN((4, 3), n_iter=3, layer_params=[{}, {"n_iter": 2}], random_state=0).fit(X)
    one, two = "training the DBN, layer 1 of 2", "training the DBN, layer 2 of 2"
    assert seen == [(one, 1, 3), (one, 2, 3), (one, 3, 3), (two, 1, 2), (two, 2, 2)]
    seen.clear()
    with listening(lambda stage, done, total: seen.append((stage, done, total))):
        GaussianBernoulliRBM(n_components=3, n_iter=2, random_state=0).fit(X)
    assert seen == [("training the GaussianBernoulliRBM", 1, 2),
                    ("training the GaussianBernoulliRBM", 2, 2)]


def test_dbn_still_checks_the_parameters_of_its_layers():
    with pytest.raises(ValueError, match="The 'learning_rate' parameter of BernoulliRBM"):
        DBN((3, 2), layer_params=[{}, {"learning_rate": -1.0}]).fit(np.zeros((20, 4)))
