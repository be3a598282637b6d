"""Oracle tests of HMMFilter: hand counts, brute-force path enumeration, online == offline."""

import itertools

import numpy as np
import pytest
from sklearn.exceptions import NotFittedError

from tinyplaces.recognition import HMMFilter


def brute_force_filter(start, A, E):
    """P(s_t | o_1..t) by summing start(s_1) e_1(s_1) prod A(s_{u-1}, s_u) e_u(s_u)
    over every state path s_1..s_t (k**t paths)."""
    k = len(start)
    out = []
    for t in range(1, len(E) + 1):
        marg = np.zeros(k)
        for path in itertools.product(range(k), repeat=t):
            w = start[path[0]] * E[0, path[0]]
            for u in range(1, t):
                w *= A[path[u - 1], path[u]] * E[u, path[u]]
            marg[path[-1]] += w
        out.append(marg / marg.sum())
    return np.array(out)


def test_counts_match_hand_computation():
    y = ["a", "a", "b", "b", "b", "a", "c", "c"]
    hmm = HMMFilter(smoothing=0.5).fit(y, lengths=[5, 3])
    # transitions inside sequences: seq1 a->a, a->b, b->b, b->b ; seq2 a->c, c->c
    counts = np.array([[1, 1, 1], [0, 2, 0], [0, 0, 1]], float) + 0.5
    np.testing.assert_allclose(hmm.transmat_, counts / counts.sum(1, keepdims=True))
    start = np.array([2, 0, 0]) + 0.5
    np.testing.assert_allclose(hmm.startprob_, start / start.sum())
    prior = np.array([3, 3, 2]) + 0.5
    np.testing.assert_allclose(hmm.class_prior_, prior / prior.sum())
    assert hmm.classes_.tolist() == ["a", "b", "c"]


@pytest.mark.parametrize("emission", ["scaled", "posterior"])
def test_filter_equals_brute_force_enumeration(emission):
    rng = np.random.default_rng(0)
    y = rng.choice(["x", "y", "z"], size=40)
    hmm = HMMFilter(smoothing=1.0, emission=emission).fit(y)
    P = rng.dirichlet(np.ones(3), size=5)
    E = P / hmm.class_prior_ if emission == "scaled" else P
    expected = brute_force_filter(hmm.startprob_, hmm.transmat_, E)
    np.testing.assert_allclose(hmm.predict_proba(P), expected, rtol=1e-10)


def test_forward_recursion_by_hand_with_an_asymmetric_transition_matrix():
    """transmat_[i, j] = P(j | i) with P(1 | 0) = 0.2 but P(0 | 1) = 0.4: the prediction
    is alpha @ transmat_, not alpha @ transmat_.T. By hand, start (0.5, 0.5):
    alpha_1 = (0.6, 0.4); prediction (0.6 .8 + 0.4 .4, 0.6 .2 + 0.4 .6) = (0.64, 0.36),
    times the flat e_2 = (0.64, 0.36); prediction (0.656, 0.344) times e_3 = (0.2, 0.8)
    is (0.1312, 0.2752) = (41, 86) / 127."""
    hmm = HMMFilter().fit(["a", "b"])
    hmm.startprob_ = np.array([0.5, 0.5])
    hmm.transmat_ = np.array([[0.8, 0.2], [0.4, 0.6]])
    P = np.array([[0.6, 0.4], [0.5, 0.5], [0.2, 0.8]])
    expected = np.array([[0.6, 0.4], [0.64, 0.36], [41 / 127, 86 / 127]])
    np.testing.assert_allclose(hmm.predict_proba(P), expected, rtol=1e-12)
    hmm.reset()
    np.testing.assert_allclose([hmm.update(p) for p in P], expected, rtol=1e-12)


def test_sequences_restart_at_lengths():
    rng = np.random.default_rng(1)
    hmm = HMMFilter().fit(rng.choice([0, 1], size=30))
    P = rng.dirichlet(np.ones(2), size=7)
    both = hmm.predict_proba(P, lengths=[3, 4])
    np.testing.assert_allclose(both[:3], hmm.predict_proba(P[:3]))
    np.testing.assert_allclose(both[3:], hmm.predict_proba(P[3:]))


def test_online_equals_offline():
    rng = np.random.default_rng(2)
    hmm = HMMFilter().fit(rng.choice(list("abcd"), size=50), lengths=[20, 30])
    P = rng.dirichlet(np.ones(4), size=12)
    offline = hmm.predict_proba(P, lengths=[5, 7])
    online = []
    for i, p in enumerate(P):
        if i in (0, 5):
            hmm.reset()
        online.append(hmm.update(p))
    np.testing.assert_allclose(np.array(online), offline, rtol=1e-12)


def test_filter_raises_accuracy_on_sticky_sequence():
    rng = np.random.default_rng(3)
    truth = np.repeat([0, 1, 2, 1, 0], 60)  # long stays in each room, as a robot does
    hmm = HMMFilter().fit(truth)
    # a noisy classifier: right 60% of the time, confident either way
    pred = np.where(rng.random(truth.size) < 0.6, truth, rng.integers(0, 3, truth.size))
    P = np.full((truth.size, 3), 0.1)
    P[np.arange(truth.size), pred] = 0.8
    single = np.mean(P.argmax(1) == truth)
    filtered = np.mean(hmm.predict(P) == truth)
    assert filtered > single + 0.1


def test_predict_threshold_gives_unknown():
    hmm = HMMFilter().fit(["a", "b"] * 5)
    out = hmm.predict([[0.5, 0.5]], threshold=0.9, unknown_label="?")
    assert out.tolist() == ["?"]


def test_errors_name_the_problem():
    with pytest.raises(NotFittedError):
        HMMFilter().predict_proba([[0.5, 0.5]])
    hmm = HMMFilter().fit(["a", "b", "a"])
    with pytest.raises(ValueError, match=r"shape \(n_frames, 2\)"):
        hmm.predict_proba(np.ones((3, 3)) / 3)
    with pytest.raises(ValueError, match="sum to 5"):
        hmm.predict_proba(np.ones((3, 2)) / 2, lengths=[2, 3])
    with pytest.raises(ValueError, match="not in classes"):
        HMMFilter(classes=["a", "b"]).fit(["a", "c"])
    with pytest.raises(ValueError, match="smoothing"):
        HMMFilter(smoothing=0).fit(["a", "b"])


def test_classes_order_is_respected():
    hmm = HMMFilter(classes=["b", "a"]).fit(["a", "a", "b"])
    assert hmm.classes_.tolist() == ["b", "a"]
    # a->a once, a->b once, b: no outgoing; smoothing 1
    np.testing.assert_allclose(hmm.transmat_, [[0.5, 0.5], [2 / 4, 2 / 4]])
    assert hmm.predict([[0.9, 0.1]]).tolist() == ["b"]


def test_novel_frames_only_predict_brute_force_and_online():
    rng = np.random.default_rng(5)
    y = rng.choice(["a", "b", "c"], 60)
    hmm = HMMFilter().fit(y)
    P = rng.dirichlet(np.ones(3), size=6)
    novel = np.array([False, True, False, True, True, False])
    # oracle: a novel frame's emission is 1 for every state (no evidence)
    E = np.where(novel[:, None], 1.0, P)
    want = brute_force_filter(hmm.startprob_, hmm.transmat_, E)
    np.testing.assert_allclose(hmm.predict_proba(P, novel=novel), want, rtol=1e-10)
    # the posterior after a novel frame is the prediction from the one before
    got = hmm.predict_proba(P, novel=novel)
    np.testing.assert_allclose(got[1], got[0] @ hmm.transmat_, rtol=1e-12)
    hmm.reset()
    online = [hmm.update(p, novel=bool(n)) for p, n in zip(P, novel, strict=True)]
    np.testing.assert_allclose(online, got, rtol=1e-12)
    hmm.reset()
    online = [hmm.update(p, novel=n) for p, n in zip(P, novel, strict=True)]   # np.bool_
    np.testing.assert_allclose(online, got, rtol=1e-12)
    hmm.reset()    # is_novel of one frame, (1,), and a 0-d flag are flags too
    online = [hmm.update(p, novel=np.array([n]) if k % 2 else np.array(n))
              for k, (p, n) in enumerate(zip(P, novel, strict=True))]
    np.testing.assert_allclose(online, got, rtol=1e-12)
    for flag in ("False", 1, None, np.array([True, False])):   # "False" was a novel frame
        with pytest.raises(ValueError, match="novel must be True or False"):
            hmm.update(P[0], novel=flag)
    with pytest.raises(ValueError, match="one entry per frame"):
        hmm.predict_proba(P, novel=novel[:3])
