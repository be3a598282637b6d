"""The torch backend (on the CPU here) against the NumPy backend."""

import numpy as np
import pytest

from tinyplaces import DBN, BernoulliRBM, GaussianBernoulliRBM
from tinyplaces.rbm._backend import NumpyBackend, get_backend

torch = pytest.importorskip("torch", reason="the torch backend needs PyTorch")


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_backend_primitives_agree_with_numpy_formulas(dtype):
    rng = np.random.default_rng(0)
    a, b = rng.random((6, 4)).astype(dtype), rng.random((6, 5)).astype(dtype)
    c0 = rng.random((4, 5)).astype(dtype)
    for be in (NumpyBackend(dtype), get_backend("torch", dtype)):
        d0 = np.ascontiguousarray(c0[::-1])
        W, dW = be.copy(c0), be.copy(d0)
        be.momentum_step_(W, dW, be.asarray(a), be.asarray(b), 0.3, 0.7, 0.1)
        step = 0.7 * d0 + 0.3 * a.T @ b - 0.1 * c0
        np.testing.assert_allclose(be.to_numpy(dW), step, rtol=1e-5)
        np.testing.assert_allclose(be.to_numpy(W), c0 + step, rtol=1e-5)
        y = be.copy(c0)
        be.axpy_(y, be.asarray(c0), -0.5)
        np.testing.assert_allclose(be.to_numpy(y), 0.5 * c0, rtol=1e-6)
        x = be.asarray(a - 0.5)
        np.testing.assert_allclose(be.to_numpy(be.sigmoid_(x)), 1 / (1 + np.exp(0.5 - a)),
                                   rtol=1e-6)


def test_numpy_momentum_step_is_the_reference_update_bit_for_bit():
    """The one-buffer update does the reference arithmetic in its order, in float32:
    dW = fl(fl(mu dW) + P) - fl(decay W), P = (alpha H)^T V; then W + dW."""
    rng = np.random.default_rng(3)
    H, V = rng.random((20, 7), dtype=np.float32), rng.standard_normal((20, 9), np.float32)
    W0, dW0 = rng.standard_normal((2, 7, 9), np.float32)
    alpha, mu, decay = 0.002 / 20, 0.9, 0.002 * 0.0002
    prod = (H * np.float32(alpha)).T @ V
    ref_dW = dW0 * np.float32(mu) + prod + W0 * np.float32(-decay)
    W, dW = W0.copy(), dW0.copy()
    NumpyBackend(np.float32).momentum_step_(W, dW, H, V, alpha, mu, decay)
    assert W.dtype == dW.dtype == np.float32
    np.testing.assert_array_equal(dW, ref_dW)
    np.testing.assert_array_equal(W, W0 + ref_dW)


def test_bernoulli_sampling_has_the_right_mean_on_both_backends():
    p0 = np.linspace(0.05, 0.95, 10, dtype=np.float32)[None].repeat(20000, 0)
    for be in (NumpyBackend(np.float32), get_backend("torch", np.float32)):
        p, out, scratch = be.asarray(p0), be.empty(p0.shape), be.empty(p0.shape)
        be.bernoulli_(be.generator(1), p, out, scratch)
        np.testing.assert_allclose(be.to_numpy(out).mean(0), p0[0], atol=0.015)


@pytest.mark.parametrize("cls,kw", [(GaussianBernoulliRBM, {"learning_rate": 0.01}),
                                    (BernoulliRBM, {"learning_rate": 0.05}),
                                    (GaussianBernoulliRBM, {"learning_rate": 0.005,
                                                            "persistent": True,
                                                            "learn_sigma": True,
                                                            "sparsity_target": 0.1})])
def test_torch_and_numpy_agree_in_distribution(cls, kw):
    rng = np.random.default_rng(1)
    centres = rng.standard_normal((4, 12))
    X = (centres[rng.integers(0, 4, 2000)] + 0.3 * rng.standard_normal((2000, 12)))
    if cls is BernoulliRBM:
        X = 1 / (1 + np.exp(-2 * X))
    X = X.astype(np.float32)
    results = {}
    for backend in ("numpy", "torch"):
        lls = []
        for seed in range(3):
            rbm = cls(n_components=8, n_iter=15, backend=backend, random_state=seed,
                      **kw).fit(X)
            assert rbm.components_.dtype == np.float32
            lls.append(rbm.log_likelihood(X))
        results[backend] = np.array(lls)
    # the two backends draw different random numbers; across seeds their results agree
    spread = max(results["numpy"].std(), results["torch"].std(), 0.02)
    assert abs(results["numpy"].mean() - results["torch"].mean()) < 4 * spread, results


def test_torch_dbn_trains_every_layer_and_matches_numpy_at_initialisation():
    X = np.random.default_rng(2).standard_normal((300, 6)).astype(np.float32)
    init_np = DBN((4, 3), n_iter=0, random_state=0).fit(X)
    init_torch = DBN((4, 3), n_iter=0, backend="torch", random_state=0).fit(X)
    np.testing.assert_array_equal(init_np.transform(X), init_torch.transform(X))
    trained = DBN((4, 3), n_iter=3, backend="torch", random_state=0).fit(X)
    for before, after in zip(init_torch.layers_, trained.layers_, strict=True):
        assert after.n_epochs_ == 3 and after.components_.dtype == np.float32
        assert not np.allclose(before.components_, after.components_)
    assert trained.transform(X).shape == (300, 3)


def test_cuda_request_without_a_gpu_is_a_clear_error():
    if torch.cuda.is_available():
        pytest.skip("a CUDA device is present")
    X = np.zeros((20, 3), dtype=np.float32)
    with pytest.raises(ValueError, match="no CUDA device"):
        GaussianBernoulliRBM(n_iter=1, backend="torch", device="cuda").fit(X)


def test_numpy_backend_refuses_a_gpu_device():
    with pytest.raises(ValueError, match="numpy backend runs on the CPU only"):
        GaussianBernoulliRBM(n_iter=1, device="cuda").fit(np.zeros((20, 3)))


def test_importing_tinyplaces_does_not_import_torch():
    import subprocess
    import sys

    code = ("import sys, numpy as np, tinyplaces; "
            "tinyplaces.GaussianBernoulliRBM(n_components=2, n_iter=1).fit(np.zeros((5, 2)));"
            " print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def test_numpy_momentum_step_in_fortran_order_is_the_same_update():
    """Training keeps W, its velocity and the product's scratch transposed (Fortran
    order, faster products): the same update bit for bit, and a fit publishes C-order
    parameters."""
    from tinyplaces import GaussianBernoulliRBM

    rng = np.random.default_rng(4)
    H, V = rng.random((20, 7), dtype=np.float32), rng.standard_normal((20, 9), np.float32)
    W0, dW0 = rng.standard_normal((2, 7, 9), np.float32)
    be = NumpyBackend(np.float32)
    W, dW = W0.copy(), dW0.copy()
    be.momentum_step_(W, dW, H, V, 1e-4, 0.9, 4e-7, 1e-5)
    Wf, dWf = be.copy_weights(W0), be.copy_weights(dW0)
    assert Wf.flags.f_contiguous and not Wf.flags.c_contiguous
    be.momentum_step_(Wf, dWf, H, V, 1e-4, 0.9, 4e-7, 1e-5)
    np.testing.assert_array_equal(Wf, W)
    np.testing.assert_array_equal(dWf, dW)
    X = rng.standard_normal((300, 12)).astype(np.float32)
    rbm = GaussianBernoulliRBM(5, n_iter=2, random_state=0).fit(X)
    assert rbm.components_.flags.c_contiguous
    assert rbm._opt_state["dW"].flags.c_contiguous
