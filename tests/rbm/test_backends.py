"""The torch backend (on the CPU here) against the NumPy backend."""

import numpy as np
import pytest

from tinyplaces import DBN, BernoulliRBM, GaussianBernoulliRBM
from tinyplaces.rbm._backend import NumpyBackend, get_backend

torch = pytest.importorskip("torch", reason="the torch backend needs PyTorch")

# the warning of emulated bfloat16 products, on CPUs without them, is tested by name below
pytestmark = pytest.mark.filterwarnings(
    "ignore:training_precision='bfloat16' on a CPU without:UserWarning")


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


def _log_likelihoods(cls, kw, variants):
    """Clustered toy data X (2000, 12) and, per variant (name -> more RBM parameters),
    the log likelihoods of X under ``cls`` fitted with seeds 0-2 (each model float32)."""
    rng = np.random.default_rng(1)
    centres = rng.standard_normal((4, 12))
    X = (centres[rng.integers(0, 4, 2000)] + 0.3 * rng.standard_normal((2000, 12)))
    if cls is BernoulliRBM:
        X = 1 / (1 + np.exp(-2 * X))
    X = X.astype(np.float32)
    results = {}
    for name, extra in variants.items():
        lls = []
        for seed in range(3):
            rbm = cls(n_components=8, n_iter=15, random_state=seed, **kw, **extra).fit(X)
            assert rbm.components_.dtype == np.float32
            lls.append(rbm.log_likelihood(X))
        results[name] = np.array(lls)
    return X, results


@pytest.mark.parametrize("cls,kw", [(GaussianBernoulliRBM, {"learning_rate": 0.01}),
                                    (BernoulliRBM, {"learning_rate": 0.05}),
                                    (GaussianBernoulliRBM, {"learning_rate": 0.005,
                                                            "persistent": True,
                                                            "learn_sigma": True,
                                                            "sparsity_target": 0.1})])
def test_torch_and_numpy_agree_in_distribution(cls, kw):
    _, results = _log_likelihoods(cls, kw, {"numpy": {"backend": "numpy"},
                                            "torch": {"backend": "torch"}})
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


def _bf16(x):
    """``x`` (float32) rounded to the nearest bfloat16, ties to even, as float64: the
    rounding torch's bfloat16 conversion does."""
    u = np.ascontiguousarray(x, dtype=np.float32).view(np.uint32).astype(np.uint64)
    u = (u + 0x7FFF + ((u >> 16) & 1)) & 0xFFFF0000
    return u.astype(np.uint32).view(np.float32).astype(np.float64)


def test_bfloat16_products_are_the_exact_products_of_the_rounded_operands():
    """In bfloat16 precision a product is that of the operands rounded to bfloat16,
    itself rounded to bfloat16 (oracle: float64 products of the rounded operands); the
    bias and the momentum are added in float32. After a momentum step the products read
    the updated W (its bfloat16 copy is refreshed), through W and W.T alike."""
    rng = np.random.default_rng(5)
    be = get_backend("torch", np.float32, precision="bfloat16")
    W0 = rng.standard_normal((7, 9)).astype(np.float32)
    W = be.copy_weights(W0)
    be.track_weights(W)
    x, h = rng.standard_normal((5, 9)).astype(np.float32), rng.random((5, 7), np.float32)
    c, b = rng.standard_normal(7).astype(np.float32), rng.standard_normal(9).astype(np.float32)

    def close(got, product, added=0.0):
        """``got = product + added``, the product to its own bfloat16 rounding (2^-9
        relative) and float32's; ``added`` in float32."""
        np.testing.assert_allclose(be.to_numpy(got) - added, product, rtol=2**-8,
                                   atol=1e-6)

    close(be.affine(be.asarray(x), W.T, be.asarray(c), be.empty((5, 7))),
          _bf16(x) @ _bf16(W0).T, c)
    close(be.matmul(be.asarray(h), W, be.empty((5, 9))), _bf16(h) @ _bf16(W0))
    H, V = rng.random((6, 7), np.float32), rng.standard_normal((6, 9)).astype(np.float32)
    dW0 = rng.standard_normal((7, 9)).astype(np.float32)
    dW = be.copy_weights(dW0)
    be.momentum_step_(W, dW, be.asarray(H), be.asarray(V), 0.5, 0.7, 0.1)
    close(dW, 0.5 * (_bf16(H).T @ _bf16(V)), 0.7 * dW0 - 0.1 * W0)
    W1 = be.to_numpy(W).copy()
    np.testing.assert_array_equal(W1, W0 + be.to_numpy(dW))   # W += dW in float32
    close(be.affine(be.asarray(x), W.T, be.asarray(c), be.empty((5, 7))),
          _bf16(x) @ _bf16(W1).T, c)
    close(be.affine(be.asarray(h), W, be.asarray(b), be.empty((5, 9))),
          _bf16(h) @ _bf16(W1), b)
    # the float32 backend's products are not rounded so (the oracle tells them apart)
    be32 = get_backend("torch", np.float32)
    exact = be32.to_numpy(be32.matmul(be32.asarray(h), be32.asarray(W0), be32.empty((5, 9))))
    assert np.abs(exact - _bf16(h) @ _bf16(W0)).max() > 1e-4


@pytest.mark.parametrize("cls,kw", [(GaussianBernoulliRBM, {"learning_rate": 0.01}),
                                    (BernoulliRBM, {"learning_rate": 0.05})])
def test_bfloat16_training_agrees_in_distribution_with_float32(cls, kw):
    """bfloat16 products train models as good as float32 ones: across seeds the log
    likelihoods agree (as the two backends' do), and the fitted model is float32."""
    X, results = _log_likelihoods(cls, kw, {
        p: {"backend": "torch", "training_precision": p} for p in ("float32", "bfloat16")})
    untrained = cls(n_components=8, n_iter=0, random_state=0).fit(X).log_likelihood(X)
    spread = max(results["float32"].std(), results["bfloat16"].std(), 0.02)
    assert abs(results["float32"].mean() - results["bfloat16"].mean()) < 4 * spread, results
    if cls is GaussianBernoulliRBM:   # (the Bernoulli one starts at the marginals)
        assert results["bfloat16"].min() > untrained + 10 * spread, (results, untrained)


def test_bfloat16_precision_needs_the_torch_backend_and_reaches_every_dbn_layer():
    X = np.random.default_rng(2).standard_normal((300, 6)).astype(np.float32)
    with pytest.raises(ValueError, match="training_precision='bfloat16' needs backend='torch'"):
        GaussianBernoulliRBM(n_iter=1, training_precision="bfloat16").fit(X)
    with pytest.raises(ValueError, match="training_precision"):
        GaussianBernoulliRBM(n_iter=1, training_precision="float16").fit(X)
    dbn = DBN((4, 3), n_iter=2, backend="torch", training_precision="bfloat16",
              random_state=0).fit(X)
    assert [r.training_precision for r in dbn.layers_] == ["bfloat16", "bfloat16"]
    same = DBN((4, 3), n_iter=2, backend="torch", training_precision="bfloat16",
               random_state=0).fit(X)
    np.testing.assert_array_equal(dbn.transform(X), same.transform(X))


@pytest.mark.parametrize("caps,warns", [
    ({"architecture": "x86_64", "avx512_bf16": False, "amx_bf16": False}, True),
    ({"architecture": "x86_64", "avx512_bf16": True, "amx_bf16": False}, False),
    ({"architecture": "x86_64", "avx512_bf16": False, "amx_bf16": True}, False),
    ({"architecture": "aarch64"}, False),                 # not known: no warning
])
def test_bfloat16_on_a_cpu_without_its_instructions_warns(monkeypatch, caps, warns):
    """Emulated bfloat16 products ran 16x slower than float32 on an AVX2 CPU: asking for
    them there warns; with AVX512-BF16 or AMX-BF16, or where it cannot tell, it does not
    (float32 never does)."""
    import warnings

    from tinyplaces.rbm import _backend

    monkeypatch.setattr(torch.cpu, "get_capabilities", lambda: caps)
    monkeypatch.setitem(_backend._warned, "bfloat16", False)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        get_backend("torch", np.float32, precision="bfloat16")
        get_backend("torch", np.float32)
        get_backend("torch", np.float32, precision="bfloat16")   # once a process
    texts = [str(w.message) for w in seen]
    assert len(texts) == int(warns), texts
    if warns:
        assert "AVX512-BF16" in texts[0] and "'float32' is faster here" in texts[0]


def _bfloat16_fits():
    """Fits that train in bfloat16 through every path a user takes: an RBM, a DBN, a
    DBN in a Pipeline (through joblib's Memory) and a recognizer."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline

    from tinyplaces import PlaceRecognizer

    rng = np.random.default_rng(0)
    X = rng.standard_normal((60, 6)).astype(np.float32)
    y = np.repeat(["a", "b"], 30)
    bf16 = {"backend": "torch", "training_precision": "bfloat16", "n_iter": 1,
            "random_state": 0}
    yield lambda: GaussianBernoulliRBM(3, **bf16).fit(X)
    yield lambda: DBN(hidden_layer_sizes=(4, 3), **bf16).fit(X)
    yield lambda: make_pipeline(DBN(hidden_layer_sizes=(4, 3), **bf16),
                                LogisticRegression()).fit(X, y)
    tiny = rng.random((60, 768)).astype(np.float32)
    yield lambda: PlaceRecognizer(hidden_layer_sizes=(8, 4), n_iter=1, backend="torch",
                                  dbn_params={"training_precision": "bfloat16"},
                                  fine_tune=False, random_state=0).fit(tiny, y)


@pytest.mark.parametrize("k", range(4))
def test_the_bfloat16_warning_points_at_the_caller_once(monkeypatch, k):
    """The warning names the line that fit the model, not the backend's, and comes once
    (a recognizer's fit trains a dozen RBMs, each with its backend)."""
    import warnings

    from tinyplaces.rbm import _backend

    monkeypatch.setattr(torch.cpu, "get_capabilities",
                        lambda: {"architecture": "x86_64", "avx512_bf16": False})
    monkeypatch.setitem(_backend._warned, "bfloat16", False)
    fit = list(_bfloat16_fits())[k]
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        fit()
    ours = [w for w in seen if "bfloat16 instructions" in str(w.message)]
    assert len(ours) == 1 and ours[0].filename == __file__, [
        (w.filename, w.lineno) for w in ours]


@pytest.mark.parametrize("rows", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("order", ["C", "F"])
def test_affine_of_a_few_rows_is_the_product(rows, order):
    """Two or three rows go one matrix-vector product each: every row written, each
    the float64 product to float32 rounding, whatever the layouts of W and out."""
    rng = np.random.default_rng(rows)
    be = NumpyBackend(np.float32)
    W = rng.standard_normal((7, 300)).astype(np.float32)            # components_
    x = rng.standard_normal((rows, 300)).astype(np.float32)
    b = rng.standard_normal(7).astype(np.float32)
    for w in (W.T, np.ascontiguousarray(W.T)):                      # a view and a copy
        out = np.full((rows, 7), np.nan, np.float32, order=order)
        got = be.affine(x, w, b, out)
        assert got is out
        exact = x.astype(np.float64) @ w.astype(np.float64) + b
        scale = np.abs(x).astype(np.float64) @ np.abs(w).astype(np.float64) + np.abs(b)
        assert np.all(np.abs(got - exact) <= 1e-6 * scale), (rows, order)
