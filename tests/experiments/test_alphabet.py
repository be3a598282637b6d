"""The locality measure of first-layer filters, against hand computation and enumeration."""

import numpy as np
import pytest

from tinyplaces.exceptions import InputError
from tinyplaces.experiments import (
    filter_spread,
    locality_summary,
    random_filter_spread,
    uniform_spread,
)


def _spread_by_enumeration(w):
    """The definition written out pixel by pixel, with no vector algebra."""
    h, wd = w.shape
    total = sum(w[y, x] ** 2 for y in range(h) for x in range(wd))
    cx = sum(w[y, x] ** 2 * x for y in range(h) for x in range(wd)) / total
    cy = sum(w[y, x] ** 2 * y for y in range(h) for x in range(wd)) / total
    return np.sqrt(sum(w[y, x] ** 2 * ((x - cx) ** 2 + (y - cy) ** 2)
                       for y in range(h) for x in range(wd)) / total)


def test_a_single_pixel_has_spread_zero_wherever_it_is():
    W = np.zeros((3, 24, 32))
    W[0, 0, 0], W[1, 12, 17], W[2, 23, 31] = 1.0, -5.0, 0.1
    np.testing.assert_allclose(filter_spread(W), 0.0, atol=1e-6)


def test_two_equal_pixels_have_half_their_distance():
    w = np.zeros((24, 32))
    w[3, 4], w[3 + 6, 4 + 8] = 2.0, -2.0            # 10 px apart (6-8-10 triangle)
    np.testing.assert_allclose(filter_spread(w), [5.0])


def test_a_uniform_filter_matches_enumeration_and_the_closed_form():
    w = np.ones((24, 32))
    expected = _spread_by_enumeration(w)
    np.testing.assert_allclose(filter_spread(w), [expected])
    np.testing.assert_allclose(uniform_spread(), expected)
    np.testing.assert_allclose(expected, np.sqrt((32 ** 2 - 1) / 12 + (24 ** 2 - 1) / 12))


def test_any_filter_matches_enumeration_in_both_layouts():
    rng = np.random.default_rng(3)
    W = rng.standard_normal((4, 24, 32)) * rng.random((4, 24, 32)) ** 4
    expected = [_spread_by_enumeration(w) for w in W]
    np.testing.assert_allclose(filter_spread(W), expected, rtol=1e-10)
    np.testing.assert_allclose(filter_spread(W.reshape(4, 768)), expected, rtol=1e-10)


def test_a_gaussian_blob_has_its_width_as_spread():
    # w = exp(-r^2 / (2 s^2)) has energy w^2 = exp(-r^2 / s^2): variance s^2 / 2 per axis,
    # so spread sqrt(2 * s^2 / 2) = s (the grid sum matches the integral for s >> 1 px)
    y, x = np.mgrid[:24, :32]
    s = 2.5
    w = np.exp(-((x - 15.3) ** 2 + (y - 11.7) ** 2) / (2 * s ** 2))
    np.testing.assert_allclose(filter_spread(w), [s], rtol=1e-3)


def test_spread_ignores_sign_and_scale():
    w = np.random.default_rng(0).standard_normal((24, 32))
    np.testing.assert_allclose(filter_spread(np.stack([w, -3 * w, 1e-6 * w])),
                               filter_spread(w)[0], rtol=1e-12)


def test_an_all_zero_filter_has_no_spread():
    assert np.isnan(filter_spread(np.zeros((24, 32))))[0]


def test_other_image_shapes():
    w = np.ones((5, 7))
    np.testing.assert_allclose(filter_spread(w[None], shape=(5, 7)),
                               [_spread_by_enumeration(w)])
    np.testing.assert_allclose(uniform_spread((5, 7)), _spread_by_enumeration(w))


@pytest.mark.parametrize("bad", [np.zeros((3, 700)), np.zeros((24, 31)),
                                 np.zeros((2, 3, 24, 32)), np.full((1, 768), np.nan)])
def test_bad_filters_are_named(bad):
    with pytest.raises(InputError, match="filters"):
        filter_spread(bad)


def test_random_reference_is_just_below_uniform_and_stable_across_seeds():
    ref = random_filter_spread()
    assert ref == random_filter_spread(random_state=0)      # fixed seed: repeatable
    other = random_filter_spread(random_state=7)
    assert abs(ref - other) < 0.01                          # 20,000 filters: a tight median
    # random energy is spread over every pixel, slightly unevenly: just below uniform
    assert 11.45 < ref < uniform_spread() == pytest.approx(11.5398, abs=1e-4)


def test_summary_of_random_filters_is_level_with_the_reference():
    W = np.random.default_rng(1).standard_normal((256, 768))
    s = locality_summary(W)
    assert s["n_filters"] == 256
    assert s["random_median_spread"] == random_filter_spread()
    assert 0.97 < s["ratio_to_random"] < 1.03
    assert s["quartiles"][0] <= s["median_spread"] <= s["quartiles"][1]
