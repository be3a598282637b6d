"""Exact-formula tests of the decision and the Table 1 measures."""

import numpy as np
import pytest

from tinyplaces.recognition import accuracy, accuracy_coverage_curve, decide, threshold_scores

CLASSES = np.array(["CR", "KT", "PA"])
PROBA = np.array([
    [0.70, 0.20, 0.10],  # CR, conf .70
    [0.30, 0.50, 0.20],  # KT, conf .50
    [0.10, 0.10, 0.80],  # PA, conf .80
    [0.55, 0.40, 0.05],  # CR, conf .55 (exactly the threshold: accepted)
    [0.34, 0.33, 0.33],  # CR, conf .34
])
TRUTH = np.array(["CR", "CR", "PA", "KT", "CR"])


def test_decide_threshold_and_unknown_label():
    assert decide(PROBA, CLASSES).tolist() == ["CR", "unknown", "PA", "CR", "unknown"]
    assert decide(PROBA, CLASSES, threshold=None).tolist() == ["CR", "KT", "PA", "CR", "CR"]
    assert decide(PROBA, CLASSES, threshold=0.75, unknown_label="?").tolist() == [
        "?", "?", "PA", "?", "?"]


@pytest.mark.parametrize("threshold", [0.55, 0.625, 0.75])
def test_a_probability_exactly_at_the_threshold_is_accepted(threshold):
    """Accepted means max(proba) >= threshold: equality accepts, one ulp below rejects."""
    below = np.nextafter(threshold, 0)
    proba = np.array([[threshold, 1 - threshold], [below, 1 - below]])
    # the first column is the top probability of both rows
    assert decide(proba, ["CR", "KT"], threshold=threshold).tolist() == ["CR", "unknown"]
    acc, accept = threshold_scores(["CR", "CR"], proba, ["CR", "KT"], threshold=threshold)
    assert (acc, accept) == (1.0, 0.5)


def test_decide_with_integer_classes_keeps_labels():
    out = decide(PROBA, [1, 2, 3], threshold=0.6)
    assert out.tolist() == [1, "unknown", 3, "unknown", "unknown"]


def test_threshold_scores_need_one_label_per_row():
    with pytest.raises(ValueError, match="one label per row"):   # it broadcast before
        threshold_scores(TRUTH[:1], PROBA, CLASSES)


def test_threshold_scores_exact():
    acc, accept = threshold_scores(TRUTH, PROBA, CLASSES, threshold=0.55)
    # accepted: rows 0, 2, 3 -> correct 0, 2 -> 2/3
    assert accept == pytest.approx(3 / 5)
    assert acc == pytest.approx(2 / 3)
    acc, accept = threshold_scores(TRUTH, PROBA, CLASSES, threshold=0.99)
    assert np.isnan(acc) and accept == 0.0
    assert accuracy(TRUTH, decide(PROBA, CLASSES, None)) == pytest.approx(3 / 5)


def test_coverage_curve_matches_brute_force():
    rng = np.random.default_rng(0)
    P = rng.dirichlet(np.ones(3), size=200).round(2)  # rounding makes ties
    y = rng.choice(CLASSES, size=200)
    curve = accuracy_coverage_curve(y, P, CLASSES)
    assert np.all(np.diff(curve["thresholds"]) < 0)
    for t, cov, acc in zip(curve["thresholds"], curve["coverage"], curve["accuracy"],
                           strict=True):
        bacc, bcov = threshold_scores(y, P, CLASSES, threshold=t)
        assert cov == pytest.approx(bcov) and acc == pytest.approx(bacc)
    assert curve["coverage"][-1] == 1.0


def test_bad_input_errors():
    with pytest.raises(ValueError, match="3 classes"):
        decide(np.ones((2, 2)) / 2, CLASSES)
    with pytest.raises(ValueError, match="threshold"):
        decide(PROBA, CLASSES, threshold=1.5)
    with pytest.raises(ValueError, match="2-D"):
        decide([0.5, 0.5], ["a", "b"])
