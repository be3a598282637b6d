"""The L-BFGS minimiser of the orientation network against exact minima and SciPy."""

import numpy as np
import pytest
from scipy.optimize import minimize, rosen, rosen_der

from tinyplaces.recognition._lbfgs import minimize_lbfgs


def quadratic(n=40, seed=0):
    rng = np.random.default_rng(seed)
    Q = rng.standard_normal((n, n))
    A = Q @ Q.T + n * np.eye(n) * 0.1                      # symmetric positive definite
    b = rng.standard_normal(n)
    return A, b, (lambda x: (0.5 * x @ A @ x - b @ x, A @ x - b))


def test_a_convex_quadratic_reaches_its_exact_minimum():
    A, b, fun = quadratic()
    exact = np.linalg.solve(A, b)
    x, f, n_iter = minimize_lbfgs(fun, np.zeros(len(b)), max_iter=500, gtol=1e-10, ftol=0)
    np.testing.assert_allclose(x, exact, atol=1e-7)
    assert f == pytest.approx(-0.5 * b @ exact, rel=1e-10)
    assert 0 < n_iter < 500
    # the relative decrease stop (SciPy's default) ends earlier, near the minimum
    x, f_stop, n_stop = minimize_lbfgs(fun, np.zeros(len(b)), max_iter=500, gtol=1e-10)
    assert n_stop < n_iter and f_stop == pytest.approx(f, rel=1e-8)


@pytest.mark.parametrize("n", [2, 10])
def test_rosenbrock_reaches_its_minimum_as_scipy_does(n):
    fun = lambda x: (rosen(x), rosen_der(x))  # noqa: E731
    x0 = np.full(n, -1.2)
    x, f, _ = minimize_lbfgs(fun, x0, max_iter=2000, gtol=1e-8, ftol=0)
    np.testing.assert_allclose(x, np.ones(n), atol=1e-5)
    ref = minimize(fun, x0, jac=True, method="L-BFGS-B",
                   options={"maxiter": 2000, "gtol": 1e-8, "ftol": 0})
    assert f <= ref.fun + 1e-10


def test_it_stops_at_max_iter_and_at_a_minimum():
    A, b, fun = quadratic(seed=1)
    calls = []

    def counted(x):
        calls.append(1)
        return fun(x)

    x, f, n_iter = minimize_lbfgs(counted, np.zeros(len(b)), max_iter=3)
    assert n_iter == 3 and f == pytest.approx(fun(x)[0])
    exact = np.linalg.solve(A, b)
    x, f, n_iter = minimize_lbfgs(fun, exact, max_iter=50, gtol=1e-6)
    assert n_iter == 0 and np.array_equal(x, exact)


def test_steps_into_non_finite_values_are_shortened():
    # 10 x - log x, +inf for x <= 0, its minimum at 0.1; from 0.5 the first unit step
    # lands at -0.5, beyond the barrier
    seen = []

    def fun(x):
        with np.errstate(divide="ignore", invalid="ignore"):
            v = np.where(x > 0, 10 * x - np.log(x), np.inf)
            seen.append(float(v.sum()))
            return seen[-1], 10 - 1 / x

    x, f, _ = minimize_lbfgs(fun, np.array([0.5]), max_iter=200, gtol=1e-9)
    assert not np.isfinite(seen[1])                     # the unit step was beyond it
    np.testing.assert_allclose(x, 0.1, atol=1e-6)
    assert f == pytest.approx(1 + np.log(10))
