"""How localized the DBN's alphabet is: the spatial spread of first-layer filters.

The paper's Figure 2 shows first-layer features that are "localized edges and corners".
A filter ``w`` (one row of ``components_``, a 24x32 tiny image) is read as a
distribution of its energy over the pixels::

    p(x, y)  = w(x, y)^2 / sum w^2                        (sums to 1)
    (cx, cy) = sum p * (x, y)                             its centroid
    spread   = sqrt(sum p * ((x - cx)^2 + (y - cy)^2))    in pixels

A single pixel has spread 0; a filter spread evenly over the whole 32x24 image has
``sqrt((32^2 - 1) / 12 + (24^2 - 1) / 12) = 11.54`` px (the standard deviation of a
uniform grid); Gaussian random filters, the reference for "no structure", have a median
spread just below that (11.52 px), since their energy is spread over every pixel.
An alphabet of localized parts has a median spread well below the random reference.

The measure is invariant to the sign and scale of a filter and ignores its shape: a
localized blob and a localized edge of the same extent have the same spread.
"""

from functools import lru_cache

import numpy as np

from tinyplaces.exceptions import InputError

__all__ = ["TINY_SHAPE", "filter_spread", "locality_summary", "random_filter_spread",
           "uniform_spread"]

TINY_SHAPE = (24, 32)   # (height, width) of a tiny image

# Gaussian random filters drawn for the reference median: enough that the median moves
# by less than 0.01 px from one seed to another (measured: 0.002 px between seeds).
_N_RANDOM = 20000


def _as_filters(filters, shape):
    """``filters`` as (n, height, width) float64, checked."""
    W = np.asarray(filters, dtype=np.float64)
    h, w = shape
    if W.ndim == 2 and W.shape[1] == h * w:
        W = W.reshape(len(W), h, w)
    elif W.ndim == 2 and W.shape == (h, w):
        W = W[None]
    if W.ndim != 3 or W.shape[1:] != (h, w):
        raise InputError(f"filters must be of shape (n, {h * w}) or (n, {h}, {w}) for "
                         f"images of shape {shape}; got {np.asarray(filters).shape}.")
    if not np.isfinite(W).all():
        raise InputError("filters contain NaN or infinite values.")
    return W


def filter_spread(filters, shape=TINY_SHAPE):
    """Spatial spread of each filter's energy, in pixels.

    Parameters
    ----------
    filters : array-like of shape (n, height * width) or (n, height, width)
        One filter a row, row-major (e.g. a GaussianBernoulliRBM's ``components_``, or a
        single (height, width) filter).
    shape : tuple (height, width), default=(24, 32)

    Returns
    -------
    spread : ndarray of shape (n,)
        ``sqrt(sum p ((x - cx)^2 + (y - cy)^2))`` with ``p = w^2 / sum w^2``; NaN for an
        all-zero filter (it has no energy to locate).
    """
    W = _as_filters(filters, shape)
    h, w = shape
    energy = W ** 2                                       # (n, h, w)
    total = energy.sum(axis=(1, 2))                       # (n,)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = energy / total[:, None, None]
    py, px = p.sum(axis=2), p.sum(axis=1)                 # marginals (n, h), (n, w)
    y, x = np.arange(h, dtype=np.float64), np.arange(w, dtype=np.float64)
    cy, cx = py @ y, px @ x                               # centroids (n,)
    var = py @ y ** 2 - cy ** 2 + px @ x ** 2 - cx ** 2   # E[d^2] about the centroid
    return np.sqrt(np.clip(var, 0.0, None))


def uniform_spread(shape=TINY_SHAPE):
    """Spread of a filter uniform over the image: ``sqrt((w^2 - 1)/12 + (h^2 - 1)/12)``
    (11.54 px for 24x32), the largest a filter centred on the image can have short of
    putting its energy in the corners."""
    h, w = shape
    return float(np.sqrt((w ** 2 - 1) / 12 + (h ** 2 - 1) / 12))


def random_filter_spread(shape=TINY_SHAPE, n_filters=_N_RANDOM, random_state=0):
    """Median spread of Gaussian random filters (i.i.d. N(0, 1) pixels): the reference
    for filters without spatial structure (11.52 px for 24x32; computed once per
    argument set and cached).

    Parameters
    ----------
    shape : tuple (height, width), default=(24, 32)
    n_filters : int, default=20000
    random_state : int or None, default=0
        None draws fresh filters (and is not cached).

    Returns
    -------
    float
    """
    shape = (int(shape[0]), int(shape[1]))
    if random_state is None:
        return _random_median(shape, int(n_filters), None)
    return _cached_random_median(shape, int(n_filters), int(random_state))


def _random_median(shape, n_filters, random_state):
    rng = np.random.default_rng(random_state)
    return float(np.median(filter_spread(
        rng.standard_normal((n_filters, shape[0] * shape[1])), shape)))


_cached_random_median = lru_cache(maxsize=8)(_random_median)


def locality_summary(filters, shape=TINY_SHAPE):
    """The locality figures of a set of filters, JSON-able.

    Returns
    -------
    dict
        ``median_spread``, ``quartiles`` (25 %, 75 %), ``random_median_spread`` (Gaussian
        random filters of the same shape), ``ratio_to_random`` (median / random; the
        issue's target is <= 0.5), ``n_filters``.
    """
    s = filter_spread(filters, shape)
    s = s[np.isfinite(s)]
    ref = random_filter_spread(shape)
    med = float(np.median(s)) if len(s) else float("nan")
    q = np.percentile(s, [25, 75]).tolist() if len(s) else [float("nan")] * 2
    return {"median_spread": med, "quartiles": [float(v) for v in q],
            "random_median_spread": ref, "ratio_to_random": med / ref,
            "n_filters": int(len(s))}
