"""Novelty statistics and the detector against their formulas, computed by hand."""

import json

import numpy as np
import pytest
from sklearn.base import clone

from tinyplaces import DBN
from tinyplaces.exceptions import InputError
from tinyplaces.recognition.novelty import (
    STATISTICS,
    CodeNeighbours,
    NoveltyDetector,
    OrientationMLP,
    _standardised,
    novelty_statistics,
)

NAMES = list(STATISTICS)


def whiten(T):
    """A stand-in for a fitted whitening: any linear map of the frames."""
    return (np.asarray(T, dtype=np.float32) - 0.4) * 3


@pytest.fixture(scope="module")
def dbn():
    X = np.random.default_rng(0).standard_normal((300, 768)).astype(np.float32)
    return DBN(hidden_layer_sizes=(16, 8), n_iter=2, random_state=0).fit(X), X


def test_statistics_of_one_frame_by_hand(dbn):
    model, X = dbn
    rng = np.random.default_rng(1)
    t = rng.random((24, 32)).astype(np.float32)
    S = novelty_statistics(t[None], whiten, model)[0]
    got = dict(zip(NAMES, S, strict=True))
    l1 = model.layers_[0]
    v = whiten(t.reshape(1, 768))
    assert got["free_energy"] == pytest.approx(l1.free_energy(v)[0], rel=1e-5)
    rotated = np.array([[t[23 - i, 31 - j] for j in range(32)] for i in range(24)])
    assert got["upside_down"] == pytest.approx(
        l1.free_energy(v)[0] - l1.free_energy(whiten(rotated.reshape(1, 768)))[0],
        rel=1e-4)
    # the caller's whitened frames give the same
    np.testing.assert_allclose(novelty_statistics(t[None], whiten, model, whitened=v)[0],
                               S, rtol=1e-6)
    assert got["mean"] == pytest.approx(t.mean())
    assert got["contrast"] == pytest.approx(np.log(t.std()))
    dx1 = np.mean([(t[i, j + 1] - t[i, j]) ** 2 for i in range(24) for j in range(31)])
    dx2 = np.mean([(t[i, j + 2] - t[i, j]) ** 2 for i in range(24) for j in range(30)])
    dy1 = np.mean([(t[i + 1, j] - t[i, j]) ** 2 for i in range(23) for j in range(32)])
    dy2 = np.mean([(t[i + 2, j] - t[i, j]) ** 2 for i in range(22) for j in range(32)])
    assert got["roughness_x"] == pytest.approx(np.log(dx1 / dx2), abs=1e-5)  # float32
    assert got["roughness_y"] == pytest.approx(np.log(dy1 / dy2), abs=1e-5)
    assert got["upright"] == pytest.approx((t[:12].mean() - t[12:].mean()) / t.std(), rel=1e-5)
    assert got["orientation"] == 0                      # no orientation weights given
    assert got["neighbour"] == 0                        # no bank of codes given
    w = rng.standard_normal(16)
    hidden = [1 / (1 + np.exp(-(l1.intercept_hidden_
                                + l1.components_ @ (u[0] / l1.sigma_)))) for u in
              (v, whiten(rotated.reshape(1, 768)))]
    o = novelty_statistics(t[None], whiten, model, orientation=w)[0]
    k = NAMES.index("orientation")
    assert o[k] == pytest.approx(float(w @ (hidden[0] - hidden[1])), rel=1e-4)
    np.testing.assert_array_equal(np.delete(o, k), np.delete(S, k))


def test_neighbour_statistic_is_the_distance_to_the_nearest_code_by_brute_force(dbn):
    model, X = dbn
    rng = np.random.default_rng(2)
    train = rng.random((400, 768)).astype(np.float32)
    codes = model.transform(whiten(train)).astype(np.float64)  # top layer, (400, 8)
    bank = CodeNeighbours(max_frames=100).fit(codes)
    kept = np.linspace(0, 399, 100).round().astype(int)       # evenly spaced, in order
    std = codes.std(axis=0)
    scale = np.maximum(std, 1e-3 * std.max())

    def unit(c):
        z = (c - codes.mean(axis=0)) / scale
        return z / np.linalg.norm(z)

    frames = np.concatenate([train[kept[:3]], rng.random((5, 768)).astype(np.float32)])
    S = novelty_statistics(frames, whiten, model, neighbours=bank)
    got = S[:, NAMES.index("neighbour")]
    # the codes of all frames in one product, as the statistic computes them (one row
    # at a time rounds differently, and these codes spread by only ~5e-4)
    for c, d in zip(model.transform(whiten(frames)).astype(np.float64), got, strict=True):
        u = unit(c)
        want = min(np.linalg.norm(u - unit(c)) for c in codes[kept])
        # squared: near 0 the root turns float32 rounding of u . b (1e-7) into 3e-4
        assert d ** 2 == pytest.approx(want ** 2, abs=2e-6)
    np.testing.assert_allclose(got[:3], 0, atol=1e-3)       # codes of the bank itself
    assert np.all(got[3:] > 1e-3)
    # the other statistics do not depend on the bank
    k = NAMES.index("neighbour")
    np.testing.assert_array_equal(np.delete(S, k, axis=1), np.delete(
        novelty_statistics(frames, whiten, model), k, axis=1))
    with pytest.raises(InputError, match="at least one frame"):
        CodeNeighbours().fit(np.zeros((0, 8)))


def test_roughness_of_an_edge_a_ramp_and_noise():
    edge = np.zeros((24, 32), np.float32)
    edge[:, 16:] = 1
    ramp = np.tile(np.clip((np.arange(32) - 12) / 8, 0, 1), (24, 1)).astype(np.float32)
    noise = np.random.default_rng(0).random((24, 32)).astype(np.float32)
    S = novelty_statistics(np.stack([edge, ramp, noise]), whiten,
                           DBN((4,), n_iter=1, random_state=0).fit(np.eye(768)))
    rough = S[:, NAMES.index("roughness_x")]
    assert rough[0] == pytest.approx(np.log(31 ** -1 / (2 * 30 ** -1)), rel=1e-4)  # ~1/2
    assert rough[1] < np.log(0.3) and rough[2] > np.log(0.9)


def test_uniform_frame_is_finite_and_very_low_contrast(dbn):
    model, X = dbn
    S = novelty_statistics(np.full((1, 768), 0.5), whiten, model)
    assert np.isfinite(S).all() and S[0, NAMES.index("contrast")] < -6


def test_detector_standardises_each_side_by_its_quantiles():
    rng = np.random.default_rng(0)
    S = rng.standard_normal((2001, len(NAMES)))
    det = NoveltyDetector(reference_quantile=0.9, below_cut="max").fit(S)
    k_high, k_both, k_low = (NAMES.index(n) for n in ("free_energy", "mean", "upright"))
    med = np.median(S, axis=0)
    hi = np.quantile(S, 0.9, axis=0) - med
    lo = med - np.quantile(S, 0.1, axis=0)
    lo_both = med - np.quantile(S, 0.05, axis=0)     # two-sided: half the tail a side
    x = med.copy()
    x[k_both] = med[k_both] - 3 * lo_both[k_both]  # 3 scales below on a two-sided one
    assert det.score_samples(x[None])[0] == pytest.approx(3)
    x = med.copy()
    x[k_high] = med[k_high] + 4 * hi[k_high]       # high free energy: 4 scales
    assert det.score_samples(x[None])[0] == pytest.approx(4)
    x = med.copy()
    x[k_high] = med[k_high] - 5 * lo[k_high]       # low free energy: not novel at all
    x[k_low] = med[k_low] - 2 * lo[k_low]          # low 'upright': novel, 2 scales
    assert det.score_samples(x[None])[0] == pytest.approx(2)
    assert det.explain(x[None])[0] == "upright"


def test_every_statistic_flags_as_many_training_frames_at_one():
    S = np.random.default_rng(5).standard_normal((20000, len(NAMES)))
    det = NoveltyDetector(reference_quantile=0.99).fit(S)
    np.testing.assert_allclose((det._z(S) > 1).mean(axis=0), 0.01, atol=0.0015)


def test_cut_is_the_quantile_of_the_training_frames_most_unusual_statistic():
    S = np.random.default_rng(2).standard_normal((5000, len(NAMES)))
    det = NoveltyDetector(quantile=0.95).fit(S)
    assert det.predict(S).mean() == pytest.approx(0.05, abs=1e-3)
    assert det.novelty_threshold_ == pytest.approx(np.quantile(det._z(S).max(axis=1), 0.95))


def test_frames_under_the_cut_are_ranked_by_a_sum_and_decided_by_the_max():
    """below_cut="models" / "all": the decisions are the max rule's on every frame; novel
    frames score their largest z, the others tau t / (t + t_50), t the sum of the z of
    the learned models' statistics / of all, t_50 its median over the training frames
    (those above 0)."""
    from tinyplaces.recognition.novelty import MODEL_STATISTICS

    rng = np.random.default_rng(4)
    S = rng.standard_normal((3000, len(NAMES)))
    test = rng.standard_normal((2000, len(NAMES))) * rng.choice([1, 2, 4], (2000, 1))
    by_max = NoveltyDetector(below_cut="max").fit(S)
    models = [NAMES.index(n) for n in MODEL_STATISTICS]
    assert sorted(NAMES[k] for k in models) == sorted(
        ["free_energy", "upside_down", "orientation", "neighbour"])
    for rule, columns in (("models", models), ("all", list(range(len(NAMES))))):
        det = NoveltyDetector(below_cut=rule).fit(S)
        assert det.novelty_threshold_ == by_max.novelty_threshold_
        np.testing.assert_array_equal(det.predict(test), by_max.predict(test))
        tau, Z = det.novelty_threshold_, det._z(test)
        score, novel = det.score_samples(test), det.predict(test)
        assert 0.2 < novel.mean() < 0.9                      # both kinds are tested
        np.testing.assert_array_equal(score[novel], Z[novel].max(axis=1))
        assert (Z >= 0).all()
        t = Z[~novel][:, columns].sum(axis=1)
        t_all = det._z(S)[:, columns].sum(axis=1)
        t_50 = np.median(t_all[t_all > 0])
        assert det.sum_median_ == pytest.approx(t_50)
        np.testing.assert_allclose(score[~novel], tau * t / (t + t_50))
        assert score[~novel].max() < tau < score[novel].min()
    # a frame a little off on every model statistic outranks one off on a single model
    # statistic by more than any of the first frame's (the max ranks them the other way),
    # both under the cut; an image statistic alone does not move the ranking
    det = NoveltyDetector().fit(S)
    med = np.median(S, axis=0)
    hi = np.quantile(S, 0.99, axis=0) - med
    many, one, image = med.copy(), med.copy(), med.copy()
    many[models] += 0.5 * hi[models]
    k = NAMES.index("free_energy")
    one[k] += 0.9 * hi[k]
    k = NAMES.index("contrast")
    image[k] += 0.8 * (np.quantile(S[:, k], 0.995) - med[k])
    s_many, s_one, s_image = det.score_samples(np.stack([many, one, image]))
    m_many, m_one, m_image = by_max.score_samples(np.stack([many, one, image]))
    assert s_image < s_one < s_many < det.novelty_threshold_
    assert m_many < m_one and m_many < m_image
    # a cut set to -inf (everything novel) or +inf (nothing): the max, no warning; a
    # finite cut near the largest float still decides nothing novel (no overflow)
    for cut, novel in ((-np.inf, True), (np.inf, False)):
        det.novelty_threshold_ = cut
        np.testing.assert_array_equal(det.score_samples(test), det._z(test).max(axis=1))
        assert (det.predict(test) == novel).all()
    det.novelty_threshold_ = np.finfo(float).max
    assert not det.predict(test).any() and np.isfinite(det.score_samples(test)).all()


def test_ranking_keeps_nan_and_falls_back_without_model_statistics():
    rng = np.random.default_rng(7)
    S = rng.standard_normal((2000, len(NAMES)))
    det = NoveltyDetector().fit(S)
    x = np.median(S, axis=0)[None].repeat(2, axis=0)
    x[0, NAMES.index("mean")] = np.nan                 # an image statistic: not summed
    assert np.isnan(det.score_samples(x)[0]) and np.isfinite(det.score_samples(x)[1])
    # a subset without any of the models' statistics ranks by the sum of those it uses
    image = ["mean", "contrast", "clipped"]
    sub = NoveltyDetector(statistics=image).fit(S)
    cols = [NAMES.index(n) for n in image]
    Z = sub._z(S)
    under = ~sub.predict(S)
    t = Z[under][:, cols].sum(axis=1)
    t_all = Z[:, cols].sum(axis=1)
    assert sub.sum_median_ == pytest.approx(np.median(t_all[t_all > 0]))
    np.testing.assert_allclose(sub.score_samples(S)[under],
                               sub.novelty_threshold_ * t / (t + sub.sum_median_))
    assert len(np.unique(sub.score_samples(S)[under])) > 0.9 * under.sum()
    # one one-sided model statistic: half the frames sum to 0; t_50 is the others' median
    one = NoveltyDetector(statistics=["free_energy"]).fit(S)
    t = one._z(S)[:, NAMES.index("free_energy")]
    assert (t == 0).mean() == pytest.approx(0.5, abs=0.01)
    assert one.sum_median_ == pytest.approx(np.median(t[t > 0])) and one.sum_median_ > 0.1
    with pytest.raises(InputError, match="below_cut"):
        NoveltyDetector(below_cut="sum").fit(S)

def test_statistics_subset_ignores_the_others():
    S = np.random.default_rng(3).standard_normal((500, len(NAMES)))
    det = NoveltyDetector(statistics=["mean"]).fit(S)
    x = np.median(S, axis=0)
    x[NAMES.index("free_energy")] += 100
    assert not det.predict(x[None])[0]
    with pytest.raises(InputError, match="subset"):
        NoveltyDetector(statistics=["colour"]).fit(S)
    with pytest.raises(InputError, match="shape"):
        det.score_samples(S[:, :3])


def test_clipped_is_the_share_of_full_white_pixels_and_needs_five_percent():
    t = np.full((3, 768), 0.5, np.float32)
    t[1, :40] = 1.0                                     # 40 pixels at full white
    t[2, :40] = 254 / 255                               # one level below: not clipped
    S = novelty_statistics(t, whiten, DBN((4,), n_iter=1, random_state=0).fit(np.eye(768)))
    np.testing.assert_allclose(S[:, NAMES.index("clipped")], [0, 40 / 768, 0])
    # training frames that never clip: a few clipped pixels are not novel, a region is
    rng = np.random.default_rng(6)
    train = rng.standard_normal((1000, len(NAMES)))
    train[:, NAMES.index("clipped")] = 0
    det = NoveltyDetector().fit(train)
    x = np.tile(np.median(train, axis=0), (2, 1))
    x[:, NAMES.index("clipped")] = [20 / 768, 0.2]      # a lamp; an over-exposed wall
    assert det._z(x)[:, NAMES.index("clipped")] == pytest.approx([20 / 768 / 0.05, 4])
    assert det.predict(x).tolist() == [False, True]


def test_darkest_is_the_darkest_pixel_and_needs_five_gray_levels():
    t = np.full((3, 768), 0.5, np.float32)
    t[1, 17] = 0.02                                     # one deep shadow
    t[2, :] = np.linspace(0.3, 0.9, 768)
    S = novelty_statistics(t, whiten, DBN((4,), n_iter=1, random_state=0).fit(np.eye(768)))
    np.testing.assert_allclose(S[:, NAMES.index("darkest")], [0.5, 0.02, 0.3], rtol=1e-6)
    # training frames whose black level never moves: a level or two darker is the
    # camera's noise, not novel; ten levels darker is another camera's black
    rng = np.random.default_rng(7)
    train = rng.standard_normal((1000, len(NAMES)))
    train[:, NAMES.index("darkest")] = 0.2
    det = NoveltyDetector().fit(train)
    x = np.tile(np.median(train, axis=0), (2, 1))
    x[:, NAMES.index("darkest")] = [0.2 - 2 / 255, 0.2 - 10 / 255]
    assert det._z(x)[:, NAMES.index("darkest")] == pytest.approx([0.4, 2.0])
    assert det.predict(x).tolist() == [False, True]
    # brighter than every training frame's darkest pixel is not novel by it
    x[:, NAMES.index("darkest")] = 0.6
    assert np.all(det._z(x)[:, NAMES.index("darkest")] <= 0)


def test_constant_statistic_flags_any_change():
    S = np.random.default_rng(4).standard_normal((500, len(NAMES)))
    S[:, NAMES.index("mean")] = 0.4
    det = NoveltyDetector().fit(S)
    x = np.median(S, axis=0)
    assert not det.predict(x[None])[0]
    x[NAMES.index("mean")] = 0.41
    assert det.predict(x[None])[0]


def upright_frames(n, seed=0):
    """Frames lit from above: bright top rows fading to a dark floor, with noise."""
    rng = np.random.default_rng(seed)
    ramp = np.linspace(0.9, 0.1, 24)[:, None] * np.ones((1, 32))
    shift = rng.uniform(-0.1, 0.1, (n, 1, 1))
    return np.clip(ramp + shift + 0.1 * rng.standard_normal((n, 24, 32)), 0,
                   1).astype(np.float32)


def _by_hand(net, T):
    """s(t) = sum_j a . tanh(W x_j + b) - sum_j a . tanh(W x_j' + b), x the standardised
    frame, x_j its j-th strip of ``strip_width`` columns (every ``strip_stride``), x'
    the frame rotated: every strip cut out and each unit summed one by one."""
    T = np.asarray(T, dtype=np.float64).reshape(len(T), 24, 32)
    x = (T - T.mean(axis=(1, 2), keepdims=True)) / T.std(axis=(1, 2), keepdims=True)
    x_rot = x[:, ::-1, ::-1]
    W, b, a = net.coef_hidden_, net.intercept_hidden_, net.coef_output_
    w = W.shape[1] // 24
    starts = range(0, 32 - w + 1, net.strip_stride if w < 32 else 1)

    def f(u):
        return sum(a[i] * np.tanh(W[i] @ u[:, c:c + w].ravel() + b[i])
                   for c in starts for i in range(len(a)))
    return np.array([f(u) - f(r) for u, r in zip(x, x_rot, strict=True)])


@pytest.mark.parametrize("strips", [{}, {"strip_width": 32}, {"strip_width": 4,
                                                              "strip_stride": 2}])
def test_orientation_network_scores_by_its_formula_and_is_antisymmetric(strips):
    from sklearn.metrics import roc_auc_score

    X = upright_frames(300, seed=1)
    net = OrientationMLP(hidden=8, random_state=0, **strips).fit(X[:200])
    assert net.coef_hidden_.shape == (8, 24 * strips.get("strip_width", 8))
    new, turned = X[200:], X[200:, ::-1, ::-1]
    np.testing.assert_allclose(net.decision_function(new), _by_hand(net, new), rtol=1e-9,
                               atol=1e-9)
    s_new = novelty_statistics(new, whiten, DBN(hidden_layer_sizes=(4,), n_iter=1,
                                                random_state=0).fit(whiten(X[:50].reshape(
                                                    50, -1))), orientation=net)[
        :, NAMES.index("orientation")]
    np.testing.assert_allclose(s_new, net.decision_function(new))
    np.testing.assert_allclose(net.decision_function(turned), -s_new, atol=1e-9)
    assert roc_auc_score(np.r_[np.zeros(100), np.ones(100)],
                         np.r_[s_new, net.decision_function(turned)]) > 0.99
    # brightness and contrast tell nothing about up and down
    np.testing.assert_allclose(net.decision_function(0.2 + 0.5 * new), s_new, atol=1e-6)


def _loss_by_hand(theta, A, k, w, stride, alpha):
    """The penalised logistic loss of the strips network, each strip cut out by hand."""
    d = 24 * w
    W, b, a = theta[:k * d].reshape(k, d), theta[k * d:k * (d + 1)], theta[-k:]
    x = A.astype(np.float64).reshape(len(A), 24, 32)
    s = 0
    for c in range(0, 32 - w + 1, stride):
        up = x[:, :, c:c + w].reshape(len(x), -1)
        turned = x[:, ::-1, ::-1][:, :, c:c + w].reshape(len(x), -1)
        s = s + (np.tanh(up @ W.T + b) - np.tanh(turned @ W.T + b)) @ a
    return np.mean(np.log1p(np.exp(s))) + alpha * (np.sum(W ** 2) + np.sum(a ** 2))


@pytest.mark.parametrize("w, stride", [(32, 1), (8, 4), (6, 2)])
def test_orientation_gradient_is_the_derivative_of_its_loss(w, stride):
    from tinyplaces.recognition.novelty import _n_strips, _strips

    X = upright_frames(40, seed=2)
    net = OrientationMLP(hidden=3, alpha=0.01, strip_width=w, strip_stride=stride)
    A = _standardised(X.reshape(40, -1)).astype(np.float32)
    S, J = _strips(A, w, stride), _n_strips(w, stride)
    d = 24 * w
    theta = np.random.default_rng(0).standard_normal(3 * d + 6) * 0.05
    L, g = net._loss(theta, S, J)
    assert L == pytest.approx(_loss_by_hand(theta, A, 3, w, stride, 0.01),
                              rel=1e-6)                   # float32 products
    for i in (0, d + 7, 3 * d + 1, 3 * d + 4):            # weights, a bias, an output
        e = np.zeros_like(theta)
        e[i] = 1e-3
        fd = (net._loss(theta + e, S, J)[0] - net._loss(theta - e, S, J)[0]) / 2e-3
        assert g[i] == pytest.approx(fd, rel=1e-3, abs=1e-6)


def test_orientation_fit_is_a_minimum_of_its_loss():
    from tinyplaces.recognition.novelty import _n_strips, _strips

    X = upright_frames(60, seed=3)
    net = OrientationMLP(hidden=4, alpha=0.01, max_iter=2000, max_shift=0,
                         random_state=0).fit(X)
    theta = np.concatenate([net.coef_hidden_.ravel(), net.intercept_hidden_,
                            net.coef_output_])
    A = _standardised(X.reshape(60, -1)).astype(np.float32)
    L, g = net._loss(theta, _strips(A, net.strip_width, net.strip_stride),
                     _n_strips(net.strip_width, net.strip_stride))
    assert net.loss_ == pytest.approx(L)
    assert np.abs(g).max() < 1e-3
    assert L < np.log(2)                       # better than telling nothing (s = 0)


def test_orientation_fit_with_shifts_is_the_fit_on_the_frames_and_shifted_copies():
    """``max_shift`` s: the network is the one fitted without shifts, from the same
    start, on the frames followed by a copy of each shifted by its own offset (drawn
    after the start by a generator seeded from the same random state), the border
    repeated (``shifted_frames``, itself checked pixel by pixel)."""
    from tinyplaces.recognition.finetune import shifted_frames

    X = upright_frames(50, seed=6).reshape(50, -1)
    net = OrientationMLP(hidden=3, max_iter=50, random_state=0).fit(X)
    assert net.max_shift == 2
    rs = np.random.RandomState(0)
    rs.standard_normal(3 * 24 * net.strip_width + 3)       # the start: W, then a
    copies = shifted_frames(X, np.random.default_rng(rs.randint(np.iinfo(np.int32).max)), 2)
    assert not np.array_equal(copies, X)
    ref = OrientationMLP(hidden=3, max_iter=50, max_shift=0, random_state=0).fit(
        np.concatenate([X, copies]))
    np.testing.assert_array_equal(net.coef_hidden_, ref.coef_hidden_)
    np.testing.assert_array_equal(net.coef_output_, ref.coef_output_)
    assert net.loss_ == ref.loss_
    with pytest.raises(ValueError, match="max_shift"):
        OrientationMLP(max_shift=-1).fit(X)


def test_orientation_fits_on_at_most_max_frames_evenly_spaced():
    X = upright_frames(90, seed=4)
    few = OrientationMLP(hidden=3, max_frames=30, random_state=0).fit(X)
    ref = OrientationMLP(hidden=3, random_state=0).fit(X[np.linspace(0, 89, 30).round()
                                                          .astype(int)])
    np.testing.assert_array_equal(few.coef_hidden_, ref.coef_hidden_)


def test_orientation_weights_of_an_older_model_score_the_linear_read_out():
    """A model saved with the linear read-out holds its weights w: w . (h(v) - h(v'))."""
    X = upright_frames(30, seed=4)
    model = DBN(hidden_layer_sizes=(12, 6), n_iter=3, random_state=0).fit(
        whiten(X.reshape(30, -1)))
    w = np.random.default_rng(5).standard_normal(12)
    l1 = model.layers_[0]

    def hidden(T):
        v = whiten(T.reshape(len(T), -1)) / l1.sigma_
        return 1 / (1 + np.exp(-(v @ l1.components_.T + l1.intercept_hidden_)))

    want = (hidden(X) - hidden(X[:, ::-1, ::-1].copy())) @ w
    got = novelty_statistics(X, whiten, model, orientation=w)[:, NAMES.index("orientation")]
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5)


def test_orientation_network_refuses_bad_settings():
    with pytest.raises(ValueError, match="hidden"):
        OrientationMLP(hidden=0).fit(upright_frames(5))
    with pytest.raises(ValueError, match="strip_width"):
        OrientationMLP(strip_width=33).fit(upright_frames(5))
    # strips that do not end at the right edge: a rotated frame's would be others
    with pytest.raises(InputError, match="strip_stride=5 must divide 32 - strip_width = 24"):
        OrientationMLP(strip_width=8, strip_stride=5).fit(upright_frames(5))


@pytest.mark.parametrize("fitted, dropped", [
    ({"strip_width": 32}, ("strip_width", "strip_stride")),   # before the strips
    ({"strip_width": 8, "strip_stride": 2}, ())])             # the first strips version
def test_a_network_saved_by_an_earlier_version_loads_and_scores_as_it_was(tmp_path, fitted,
                                                                         dropped):
    """A network saved before the strips (weights 768 wide, no ``strip_width`` /
    ``strip_stride`` params and no ``strip_stride_``), or by the first version with
    strips (its params saved, no ``strip_stride_``), rewritten here as those versions
    wrote them, loads and scores as it was fitted: the width is read from its weights,
    the stride from its saved params where there is no ``strip_stride_``."""
    from safetensors import safe_open
    from safetensors.numpy import save as st_save

    from tinyplaces import load, save
    from tinyplaces.persistence import _digest

    X = upright_frames(80, seed=7)
    net = OrientationMLP(hidden=5, random_state=0, **fitted).fit(X[:60])
    want = net.decision_function(X[60:])
    with safe_open(str(save(net, tmp_path / "new.safetensors")), framework="np") as f:
        meta, arrays = f.metadata(), {k: f.get_tensor(k) for k in f.keys()}
    tree = json.loads(meta["tree"])
    for name in dropped:
        del tree["params"]["__dict__"][name]
    del tree["fitted"]["__dict__"]["strip_stride_"]
    meta["tree"] = json.dumps(tree, separators=(",", ":"))
    meta["sha256"] = _digest(meta["tree"], arrays)
    (tmp_path / "old.safetensors").write_bytes(st_save(arrays, metadata=meta))
    old = load(tmp_path / "old.safetensors")
    assert not hasattr(old, "strip_stride_")
    if dropped:
        assert (old.strip_width, old.strip_stride) == (8, 4)      # today's defaults
    np.testing.assert_array_equal(old.decision_function(X[60:]), want)


def test_the_strips_score_as_fitted_whatever_is_set_after():
    """Parameters set after the fit change nothing until the next fit (the stride is the
    fitted ``strip_stride_``, the cache follows the weights), saved or not."""
    X = upright_frames(80, seed=8)
    net = OrientationMLP(hidden=4, strip_width=8, strip_stride=4, random_state=0).fit(X[:60])
    want = net.decision_function(X[60:])
    assert net.strip_stride_ == 4
    for stride in (2, 5):
        net.set_params(strip_stride=stride)
        np.testing.assert_array_equal(net.decision_function(X[60:]), want)
        fresh = clone(net)                     # its parameters say another stride
        fresh.__dict__.update({k: v for k, v in net.__dict__.items() if k.endswith("_")})
        np.testing.assert_array_equal(fresh.decision_function(X[60:]), want)
    # new weights, new scores (the cache does not keep the old ones)
    net.coef_output_ = 2 * net.coef_output_
    np.testing.assert_allclose(net.decision_function(X[60:]), 2 * want)
    assert net.decision_function(np.zeros((0, 768))).shape == (0,)
    # fitted state that no strips of a 24 x 32 frame can have is refused
    net.strip_stride_ = 5
    net.coef_output_ = net.coef_output_.copy()
    with pytest.raises(InputError, match="no strips"):
        net.decision_function(X[60:])


def test_detector_of_fewer_statistics_scores_the_first_ones():
    """A detector saved before the orientation statistic existed reads its 7 columns."""
    S = np.random.default_rng(3).standard_normal((500, len(NAMES)))
    full = NoveltyDetector().fit(S)
    old = NoveltyDetector().fit(S)
    for name in ("center_", "scale_high_", "scale_low_"):
        setattr(old, name, getattr(old, name)[:-1])
    old.statistic_names_ = NAMES[:-1]
    del old.below_cut_                              # and before below_cut: the max rule
    S[:, -1] = 1e6                                  # the missing statistic: ignored
    got = old.score_samples(S)
    # and the matrices of its day, without the column, are scored the same
    np.testing.assert_array_equal(old.score_samples(S[:, :-1]), got)
    with pytest.raises(InputError, match="shape"):
        old.score_samples(S[:, :-2])
    np.testing.assert_allclose(got, full._z(S)[:, :-1].max(axis=1))
    assert old.explain(S[:3]).tolist() == [NAMES[k] for k in full._z(S[:3])[:, :-1].argmax(1)]


def test_energy_score_is_the_negative_logsumexp():
    z = np.random.default_rng(4).standard_normal((6, 3)) * 3
    want = [-np.log(sum(np.exp(v) for v in row)) for row in z]
    from tinyplaces.recognition.novelty import energy_score

    np.testing.assert_allclose(energy_score(z), want)
    np.testing.assert_allclose(energy_score(z, temperature=2.0),
                               [-2 * np.log(sum(np.exp(v / 2) for v in row)) for row in z])


def test_class_mahalanobis_against_the_brute_force_formula():
    from tinyplaces.recognition.novelty import ClassMahalanobis

    rng = np.random.default_rng(5)
    y = np.repeat(["a", "b", "c"], 40)
    F = rng.standard_normal((120, 4)) @ rng.standard_normal((4, 4)) + \
        np.repeat(rng.standard_normal((3, 4)) * 3, 40, axis=0)
    model = ClassMahalanobis(ridge=0.0).fit(F, y)
    mus = {c: F[y == c].mean(axis=0) for c in "abc"}
    S = sum(np.outer(f - mus[c], f - mus[c]) for f, c in zip(F, y, strict=True)) / 120
    Sinv = np.linalg.inv(S)
    X = rng.standard_normal((7, 4)) * 2
    want = [min((x - mus[c]) @ Sinv @ (x - mus[c]) for c in "abc") for x in X]
    np.testing.assert_allclose(model.score_samples(X), want, rtol=1e-8)
    with pytest.raises(InputError, match="one label a frame"):
        ClassMahalanobis().fit(F, y[:-1])
