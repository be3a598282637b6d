"""RBM formulas against brute-force enumeration, finite differences and exact integrals."""

import numpy as np
import pytest
from rbm_oracle import bernoulli_joint, energy, exact_gradient_bernoulli, states
from scipy import integrate
from scipy.special import logsumexp

from tinyplaces import BernoulliRBM, GaussianBernoulliRBM
from tinyplaces.rbm import _partition


def _random_rbm(cls, n_vis, n_hid, seed, scale=1.0, **kw):
    """An RBM with given random parameters (fit with n_iter=0 only initialises it)."""
    rng = np.random.default_rng(seed)
    X = rng.random((10, n_vis)) if cls is BernoulliRBM else rng.standard_normal((10, n_vis))
    rbm = cls(n_components=n_hid, n_iter=0, validation_fraction=0, random_state=seed, **kw)
    rbm.fit(X)
    rbm.components_ = scale * rng.standard_normal((n_hid, n_vis))
    rbm.intercept_hidden_ = 0.5 * rng.standard_normal(n_hid)
    rbm.intercept_visible_ = 0.5 * rng.standard_normal(n_vis)
    if cls is GaussianBernoulliRBM:
        rbm.sigma_ = rng.uniform(0.5, 1.5, n_vis)
    return rbm


@pytest.mark.parametrize("cls", [BernoulliRBM, GaussianBernoulliRBM])
def test_hidden_conditional_and_free_energy_match_enumeration(cls):
    rbm = _random_rbm(cls, 5, 4, seed=1)
    rng = np.random.default_rng(2)
    X = rng.random((6, 5)) if cls is BernoulliRBM else 2 * rng.standard_normal((6, 5))
    H = states(4)
    for v, p_model, f_model in zip(X, rbm.transform(X), rbm.free_energy(X), strict=True):
        log_joint = -energy(rbm, v, H)                       # (16,)
        p = np.exp(log_joint - logsumexp(log_joint))
        np.testing.assert_allclose(p_model, p @ H, rtol=1e-10)
        np.testing.assert_allclose(f_model, -logsumexp(log_joint), rtol=1e-10)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_softplus_is_log_one_plus_exp_without_overflow(dtype):
    """The free energy's softplus, max(x, 0) + log1p(exp(-|x|)), against log1p(exp(x))
    in float64 (x + log1p(exp(-x)) where exp(x) would lose digits or overflow);
    infinities and NaN exactly."""
    from tinyplaces.rbm._base import _softplus

    x = np.concatenate([np.linspace(-120, 120, 24001), [0.0, -0.0, 1e30, -1e30, 1e-30]])
    x = x.astype(dtype)
    got = _softplus(x)
    assert got.dtype == dtype
    x64 = x.astype(np.float64)
    want = np.where(x64 < 30, np.log1p(np.exp(np.minimum(x64, 30))),
                    x64 + np.log1p(np.exp(-np.abs(x64))))
    np.testing.assert_allclose(got, want, rtol=4 * np.finfo(dtype).eps,
                               atol=np.finfo(dtype).tiny)
    special = np.array([np.inf, -np.inf, np.nan], dtype=dtype)
    np.testing.assert_array_equal(_softplus(special), np.array([np.inf, 0, np.nan], dtype))
    assert _softplus(np.asarray(dtype(0.5))) == pytest.approx(np.logaddexp(0, 0.5), rel=1e-6)


def test_bernoulli_visible_conditional_matches_enumeration():
    rbm = _random_rbm(BernoulliRBM, 4, 3, seed=3)
    V, H, logp = bernoulli_joint(rbm)                          # (16, 8)
    p_v_given_h = np.exp(logp - logsumexp(logp, axis=0))       # columns: h
    np.testing.assert_allclose(rbm._visible_mean(H), (p_v_given_h.T @ V), rtol=1e-10)


def test_gaussian_visible_conditional_is_the_minimum_of_the_energy():
    """E(v, h) is quadratic in v: its gradient vanishes at E[v|h] and its curvature is
    1/sigma^2 (finite differences)."""
    rbm = _random_rbm(GaussianBernoulliRBM, 4, 3, seed=4)
    H = states(3)
    mean = rbm._visible_mean(H)
    eps = 1e-5
    for h, m in zip(H, mean, strict=True):
        for i in range(4):
            e = np.zeros(4)
            e[i] = eps
            f_plus = energy(rbm, m + e, h[None])[0]
            f_minus = energy(rbm, m - e, h[None])[0]
            f0 = energy(rbm, m, h[None])[0]
            assert abs(f_plus - f_minus) / (2 * eps) < 1e-6
            curvature = (f_plus - 2 * f0 + f_minus) / eps**2
            np.testing.assert_allclose(curvature, 1 / rbm.sigma_[i] ** 2, rtol=1e-3)


@pytest.mark.parametrize("n_vis,n_hid", [(6, 4), (4, 6)])
def test_bernoulli_exact_log_partition_enumerates_either_side(n_vis, n_hid):
    rbm = _random_rbm(BernoulliRBM, n_vis, n_hid, seed=5)
    _, _, logp = bernoulli_joint(rbm)
    np.testing.assert_allclose(_partition.exact_log_partition(rbm), logsumexp(logp),
                               rtol=1e-12)


def test_gaussian_exact_log_partition_matches_numerical_integration():
    rbm = _random_rbm(GaussianBernoulliRBM, 2, 3, seed=6, scale=0.7)
    H = states(3)

    def density(v1, v0):
        return np.exp(-energy(rbm, np.array([v0, v1]), H)).sum()

    z, _ = integrate.dblquad(density, -15, 15, -15, 15, epsabs=1e-11)
    np.testing.assert_allclose(rbm.log_partition(method="exact")[0], np.log(z), rtol=1e-7)


def test_exact_log_likelihood_is_a_normalised_density():
    rbm = _random_rbm(BernoulliRBM, 5, 3, seed=7)
    V = states(5)
    np.testing.assert_allclose(np.exp(rbm.score_samples(V)).sum(), 1.0, rtol=1e-10)


def test_exact_gradient_matches_finite_differences_of_the_log_likelihood():
    rbm = _random_rbm(BernoulliRBM, 5, 3, seed=8)
    X = (np.random.default_rng(9).random((40, 5)) < 0.3).astype(np.float64)
    dW, db, dc = exact_gradient_bernoulli(rbm, X)
    eps = 1e-6
    for name, grad in [("components_", dW), ("intercept_visible_", db),
                       ("intercept_hidden_", dc)]:
        param = getattr(rbm, name)
        numeric = np.zeros_like(param)
        for idx in np.ndindex(param.shape):
            old = param[idx]
            param[idx] = old + eps
            up = rbm.log_likelihood(X, method="exact")
            param[idx] = old - eps
            down = rbm.log_likelihood(X, method="exact")
            param[idx] = old
            numeric[idx] = (up - down) / (2 * eps)
        np.testing.assert_allclose(grad, numeric, atol=1e-7)


def _cd_gradient(rbm, X, k, n_rep, seed):
    """The training loop's own gradient estimate: one batch of all rows with lr = 1e-3,
    no momentum, no weight decay, so the parameter change is lr * (CD-k gradient)."""
    lr = 1e-3
    Xr = np.repeat(X, n_rep, axis=0)
    est = BernoulliRBM(n_components=rbm.n_components, learning_rate=lr, batch_size=len(Xr),
                       n_iter=0, n_gibbs_steps=k, momentum=0.0, initial_momentum=0.0,
                       weight_decay=0.0, validation_fraction=0, random_state=seed,
                       visible_reconstruction="sample").fit(Xr)
    for name in ("components_", "intercept_visible_", "intercept_hidden_"):
        setattr(est, name, getattr(rbm, name).copy())
    before = est.components_.copy()
    est.partial_fit(Xr)
    return (est.components_ - before) / lr


def test_cd_k_approaches_the_exact_gradient_as_k_grows():
    """With sampled visible states CD-k is a Gibbs chain: its bias vanishes as k grows.
    (Mean-field reconstructions, the default, are not a Gibbs chain and stay biased.)"""
    rbm = _random_rbm(BernoulliRBM, 6, 4, seed=10, scale=2.0)
    X = (np.random.default_rng(11).random((20, 6)) < 0.5).astype(np.float64)
    exact, _, _ = exact_gradient_bernoulli(rbm, X)
    errors = {k: np.abs(_cd_gradient(rbm, X, k, n_rep=2000, seed=12) - exact).mean()
              for k in (1, 3, 30)}
    assert errors[30] < errors[3] < errors[1]
    assert errors[30] < 0.1 * errors[1]
    assert errors[30] < 0.002


def _prototype_data(seed, n=400, n_vis=8):
    rng = np.random.default_rng(seed)
    protos = (rng.random((3, n_vis)) < 0.5).astype(np.float64)
    X = protos[rng.integers(0, 3, n)]
    flip = rng.random(X.shape) < 0.05
    return np.abs(X - flip)


def test_training_raises_the_exact_log_likelihood():
    X = _prototype_data(13)
    before = BernoulliRBM(n_components=6, n_iter=0, validation_fraction=0,
                          random_state=0).fit(X).log_likelihood(X, method="exact")
    rbm = BernoulliRBM(n_components=6, n_iter=60, learning_rate=0.1, batch_size=20,
                       validation_fraction=0, random_state=0).fit(X)
    after = rbm.log_likelihood(X, method="exact")
    # the data entropy is about 2.69 nats (3 prototypes, 5% flips): the optimum
    assert after > before + 1.0, (before, after)
    assert after > -3.0


def test_gaussian_training_raises_the_exact_log_likelihood():
    rng = np.random.default_rng(14)
    centres = 2 * rng.standard_normal((3, 6))
    X = centres[rng.integers(0, 3, 600)] + 0.5 * rng.standard_normal((600, 6))
    X = (X - X.mean(0)) / X.std(0)
    before = GaussianBernoulliRBM(n_components=5, n_iter=0, validation_fraction=0,
                                  random_state=0).fit(X).log_likelihood(X)
    rbm = GaussianBernoulliRBM(n_components=5, n_iter=50, learning_rate=0.01,
                               batch_size=20, validation_fraction=0, random_state=0).fit(X)
    assert rbm.log_likelihood(X) > before + 0.5


@pytest.mark.parametrize("cls,n_vis,n_hid", [(BernoulliRBM, 14, 12),
                                             (GaussianBernoulliRBM, 20, 10),
                                             (GaussianBernoulliRBM, 768, 16)])
def test_ais_agrees_with_exact_log_partition_within_its_error(cls, n_vis, n_hid):
    rbm = _random_rbm(cls, n_vis, n_hid, seed=15, scale=0.3 / np.sqrt(n_vis / 20))
    exact = rbm.log_partition(method="exact")[0]
    est, se = rbm.log_partition(method="ais", n_runs=200, n_betas=1000, random_state=0)
    assert 0 < se < 0.1
    assert abs(est - exact) < 3 * se + 1e-3, (est, exact, se)


def test_persistent_chains_converge_to_the_exact_model_statistics():
    """PCD with a negligible learning rate: once the chains have mixed, the training
    loop's gradient estimate is the exact gradient (the model is reset after each
    epoch, the chains carry over)."""
    rbm = _random_rbm(BernoulliRBM, 6, 4, seed=10, scale=2.0)
    X = (np.random.default_rng(11).random((20, 6)) < 0.5).astype(np.float64)
    exact, _, _ = exact_gradient_bernoulli(rbm, X)
    lr = 1e-7
    Xr = np.repeat(X, 2000, axis=0)
    est = BernoulliRBM(n_components=4, learning_rate=lr, batch_size=len(Xr), n_iter=0,
                       persistent=True, momentum=0.0, initial_momentum=0.0,
                       weight_decay=0.0, validation_fraction=0, random_state=12,
                       visible_reconstruction="sample").fit(Xr)
    names = ("components_", "intercept_visible_", "intercept_hidden_")
    errors = []
    for _ in range(12):
        for name in names:
            setattr(est, name, getattr(rbm, name).copy())
        est.partial_fit(Xr)
        errors.append(np.abs((est.components_ - rbm.components_) / lr - exact).mean())
    assert errors[0] > 0.01          # chains start at the data: CD-1-like bias
    assert max(errors[-4:]) < 0.003  # mixed: exact up to Monte Carlo noise


def _fd_gradient(rbm, X, name, log=False, eps=1e-5):
    """Finite differences of the exact mean log-likelihood w.r.t. one parameter array
    (w.r.t. its log when ``log``)."""
    param = getattr(rbm, name)
    grad = np.zeros_like(param)
    for idx in np.ndindex(param.shape):
        old = param[idx]
        param[idx] = old * np.exp(eps) if log else old + eps
        up = rbm.log_likelihood(X, method="exact")
        param[idx] = old * np.exp(-eps) if log else old - eps
        down = rbm.log_likelihood(X, method="exact")
        param[idx] = old
        grad[idx] = (up - down) / (2 * eps)
    return grad


def test_gaussian_cd_gradient_of_every_parameter_matches_finite_differences():
    """The training loop's CD-50 step (sampled states, no momentum or decay) against
    finite differences of the exact log-likelihood, for W, b, c and log sigma."""
    rng = np.random.default_rng(1)
    rbm = _random_rbm(GaussianBernoulliRBM, 3, 2, seed=1, scale=0.8, learn_sigma=True)
    X = 1.2 * rng.standard_normal((10, 3))
    exact = {name: _fd_gradient(rbm, X, name) for name in
             ("components_", "intercept_visible_", "intercept_hidden_")}
    exact["log_sigma"] = _fd_gradient(rbm, X, "sigma_", log=True)
    lr = 1e-4
    Xr = np.repeat(X, 5000, axis=0)
    est = GaussianBernoulliRBM(n_components=2, n_iter=0, learning_rate=lr,
                               batch_size=len(Xr), n_gibbs_steps=50, momentum=0,
                               initial_momentum=0, weight_decay=0, validation_fraction=0,
                               learn_sigma=True, visible_reconstruction="sample",
                               random_state=3).fit(Xr)
    for name in ("components_", "intercept_visible_", "intercept_hidden_", "sigma_"):
        setattr(est, name, getattr(rbm, name).copy())
    est.partial_fit(Xr)
    loop = {name: (getattr(est, name) - getattr(rbm, name)) / lr for name in exact
            if name != "log_sigma"}
    loop["log_sigma"] = (np.log(est.sigma_) - np.log(rbm.sigma_)) / lr
    # The Monte Carlo error of this (correct) run, max |loop - exact|: W 0.0029, b 0.0021,
    # c 0.0008, log sigma 0.0078 (over random_state 3..10 at most 0.0096, 0.0090, 0.0010,
    # 0.028). The tolerances are about 10x this run's error, so that a wrong factor fails
    # (b's gradient without its 1 / sigma^2 is off by 0.69 here; |exact| is up to 3.5).
    atol = {"components_": 0.03, "intercept_visible_": 0.03, "intercept_hidden_": 0.01,
            "log_sigma": 0.08}
    for name in exact:
        np.testing.assert_allclose(loop[name], exact[name], rtol=0, atol=atol[name],
                                   err_msg=name)


def test_gaussian_persistent_chains_sample_the_model():
    """With W = 0 the model is N(b, sigma^2): the persistent chains must have that
    variance (visible noise added once, not twice), whatever the reconstruction mode."""
    X = np.random.default_rng(0).standard_normal((4000, 5))
    for mode in ("mean", "sample"):
        rbm = GaussianBernoulliRBM(n_components=3, n_iter=0, learning_rate=1e-12,
                                   batch_size=2000, persistent=True, init_scale=0,
                                   visible_reconstruction=mode, validation_fraction=0,
                                   random_state=0).fit(X)
        rbm.intercept_visible_[:] = 0
        for _ in range(3):
            rbm.partial_fit(X)
        chains = rbm._opt_state["chains"]
        np.testing.assert_allclose(chains.var(axis=0), 1.0, atol=0.1, err_msg=mode)


def test_one_update_step_applies_weight_decay_and_momentum_exactly():
    """Same seed, same batches: the runs differ only by the update rule, so
    dW_1 = lr g_1 - lr lambda W_0 and W_2(mu) - W_2(0) = mu (W_1 - W_0)."""
    X = (np.random.default_rng(1).random((20, 6)) < 0.4).astype(np.float64)
    lr, lam, mu = 0.05, 0.01, 0.7

    def run(weight_decay, momentum, n_batches):
        """n_batches calls of partial_fit, one batch of all 20 rows each."""
        rbm = BernoulliRBM(n_components=3, learning_rate=lr, batch_size=20, n_iter=0,
                           weight_decay=weight_decay, momentum=momentum,
                           n_initial_momentum_epochs=0, validation_fraction=0,
                           random_state=0).fit(X)
        W0 = rbm.components_.copy()
        for _ in range(n_batches):
            rbm.partial_fit(X)
        return W0, rbm.components_

    W0, plain = run(0.0, 0.0, 1)
    _, decayed = run(lam, 0.0, 1)
    np.testing.assert_allclose(decayed - plain, -lr * lam * W0, atol=1e-12)
    # step 2 samples the same states in both runs (same W_1, same random stream)
    _, one_step = run(0.0, mu, 1)
    _, no_mom = run(0.0, 0.0, 2)
    _, with_mom = run(0.0, mu, 2)
    np.testing.assert_allclose(with_mom - no_mom, mu * (one_step - W0), atol=1e-12)
