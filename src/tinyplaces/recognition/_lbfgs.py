"""A plain L-BFGS minimiser (no bounds) in NumPy, for the orientation network's fit.

SciPy's L-BFGS-B solves a bound-constrained problem at every step (the Cauchy point and
the subspace minimisation over its compact matrices) even without bounds; for the
orientation network's 49,280 weights that step cost 1.5 ms a call, 29 % of a small
recognizer's whole fit (300 frames: 1.52 of 5.26 s, SciPy 1.17, DEVELOPERS.md). Here a
step is the two-loop recursion over the last ``m`` pairs (Nocedal and Wright, Numerical
Optimization, 2nd ed., algorithm 7.4) with the initial Hessian ``s.y / y.y``, and a
backtracking line search from the unit step under the Armijo condition; a pair whose
curvature ``s.y`` is not positive is not kept. It stops after ``max_iter`` iterations,
when the largest gradient component is below ``gtol``, or when an iteration lowers the
function by less than ``ftol`` relative to it (SciPy's defaults for L-BFGS-B).
"""

import numpy as np

__all__ = ["minimize_lbfgs"]


def minimize_lbfgs(fun, x0, *, max_iter=100, m=10, gtol=1e-5, ftol=2.220446049250313e-09,
                   max_backtracks=30):
    """Minimise ``fun(x) -> (f, gradient)`` from ``x0`` (float64 vectors).

    Returns
    -------
    x : ndarray
        The last iterate.
    f : float
        ``fun(x)``'s value there.
    n_iter : int
        Iterations run.
    """
    x = np.array(x0, dtype=np.float64)
    f, g = fun(x)
    g = np.asarray(g, dtype=np.float64)
    S, Y, rho = [], [], []
    n_iter = 0
    for n_iter in range(1, max_iter + 1):
        if np.abs(g).max() <= gtol:
            n_iter -= 1
            break
        # the two-loop recursion: d = -H g
        q = g.copy()
        alphas = []
        for s, y, r in zip(reversed(S), reversed(Y), reversed(rho), strict=True):
            a = r * (s @ q)
            q -= a * y
            alphas.append(a)
        gamma = (S[-1] @ Y[-1]) / (Y[-1] @ Y[-1]) if S else 1.0 / max(
            np.sqrt(g @ g), 1e-12)     # no pair yet: a step of length 1 along -g
        q *= gamma
        for (s, y, r), a in zip(zip(S, Y, rho, strict=True), reversed(alphas),
                                strict=True):
            q += (a - r * (y @ q)) * s
        d = -q
        slope = g @ d
        if slope >= 0:                 # not a descent direction: restart from -g
            S, Y, rho = [], [], []
            d = -g / max(np.sqrt(g @ g), 1e-12)
            slope = g @ d
        step = 1.0
        for _ in range(max_backtracks):
            x_new = x + step * d
            f_new, g_new = fun(x_new)
            if np.isfinite(f_new) and f_new <= f + 1e-4 * step * slope:
                break
            step *= 0.5
        else:
            n_iter -= 1                # no decrease found along d: no step taken
            break
        g_new = np.asarray(g_new, dtype=np.float64)
        s, y = x_new - x, g_new - g
        sy = s @ y
        if sy > 1e-10 * np.sqrt((s @ s) * (y @ y)):
            S.append(s)
            Y.append(y)
            rho.append(1.0 / sy)
            if len(S) > m:
                del S[0], Y[0], rho[0]
        decrease = f - f_new
        x, f, g = x_new, float(f_new), g_new
        if decrease <= ftol * max(abs(f), abs(f + decrease), 1.0):
            break
    return x, float(f), n_iter
