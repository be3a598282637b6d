"""scikit-learn's estimator contract (check_estimator) on PlaceRecognizer and HMMFilter.

Checks that cannot apply are listed as expected failures with their reason, and each
test asserts that those checks do fail, and for that reason: a listed check that starts
to pass, or fails for another reason, fails the test.
"""

import numpy as np
import pytest
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils.estimator_checks import check_estimator
from sklearn.utils.validation import validate_data

from tinyplaces import HMMFilter, PlaceRecognizer
from tinyplaces.exceptions import InputError

pytestmark = pytest.mark.filterwarnings("ignore::sklearn.exceptions.SkipTestWarning")


def _causes(exc):
    """``exc`` and the exceptions it was raised from or during."""
    while exc is not None:
        yield exc
        exc = exc.__cause__ or exc.__context__


def _check_expected_failures(results, expected, reason_text):
    """Every check of ``expected`` failed (xfail), each with an InputError whose message
    holds one of ``reason_text``; no other check failed (check_estimator raised then)."""
    failed = {r["check_name"]: r["exception"] for r in results if r["status"] == "xfail"}
    assert set(failed) == set(expected), set(expected) ^ set(failed)
    for name, exc in failed.items():
        assert any(isinstance(e, InputError) and any(t in str(e) for t in reason_text)
                   for e in _causes(exc)), (name, exc)


# PlaceRecognizer takes images: paths, frames, or tiny images (n, 768) / (n, 24, 32).
# scikit-learn's generic data have a few features, so every check that fits on them stops
# at the tiny-image step.
_NOT_TINY = ("scikit-learn's generic data have a few features; PlaceRecognizer takes "
             "images (paths, frames, or tiny images of 768 pixels)")
RECOGNIZER_EXPECTED = dict.fromkeys([
    "check_classifier_data_not_an_array", "check_classifiers_classes",
    "check_classifiers_regression_target", "check_classifiers_train",
    "check_decision_proba_consistency", "check_dict_unchanged",
    "check_dont_overwrite_parameters", "check_estimators_dtypes",
    "check_estimators_empty_data_messages", "check_estimators_fit_returns_self",
    "check_estimators_nan_inf", "check_estimators_overwrite_params",
    "check_estimators_pickle", "check_f_contiguous_array_estimator",
    "check_fit2d_1feature", "check_fit2d_predict1d", "check_fit_check_is_fitted",
    "check_fit_idempotent", "check_fit_score_takes_y",
    "check_methods_sample_order_invariance", "check_methods_subset_invariance",
    "check_n_features_in", "check_n_features_in_after_fitting",
    "check_non_transformer_estimators_n_iter", "check_pipeline_consistency",
    "check_positive_only_tag_during_fit", "check_readonly_memmap_input",
    "check_supervised_y_2d", "check_transformer_data_not_an_array",
    "check_transformer_general", "check_transformer_n_iter",
    "check_transformer_preserve_dtypes"], _NOT_TINY)
RECOGNIZER_EXPECTED["check_dtype_object"] = (
    "images are numeric: an object array is refused (and its generic shape would be too)")

SMALL = {"hidden_layer_sizes": (8, 4), "n_iter": 2, "random_state": 0}


def test_place_recognizer_check_estimator_on_its_own_input_rules():
    results = check_estimator(PlaceRecognizer(tiny_params={"n_jobs": 1}, **SMALL),
                              expected_failed_checks=RECOGNIZER_EXPECTED)
    _check_expected_failures(results, RECOGNIZER_EXPECTED,
                             ("TinyImages takes", "Tiny images and frames must be numeric"))


class _SquashToUnitInterval(TransformerMixin, BaseEstimator):
    """Stands in for TinyImages: any (n, d) real array, checked by scikit-learn's
    validate_data, to (n, d) float32 in (0, 1) by the logistic function."""

    def fit(self, X, y=None):
        validate_data(self, X, dtype=[np.float64, np.float32])
        return self

    def transform(self, X):
        X = validate_data(self, X, reset=False, dtype=[np.float64, np.float32])
        return (1 / (1 + np.exp(-X))).astype(np.float32)


class _GenericInputRecognizer(PlaceRecognizer):
    """PlaceRecognizer whose tiny-image step takes scikit-learn's generic data, so that
    every contract check runs the real whitening, DBN, scaler, head and temporal filter
    (ZCA whitening and the DBN take any number of features)."""

    def _make_feature_steps(self):
        steps = super()._make_feature_steps()
        steps[0] = ("tiny", _SquashToUnitInterval())
        return steps


_NO_N_FEATURES = ("PlaceRecognizer takes images of any size (paths, frames, tiny images "
                  "flat or shaped), so it has no fixed number of input features and no "
                  "n_features_in_")
GENERIC_EXPECTED = {"check_n_features_in": _NO_N_FEATURES,
                    "check_n_features_in_after_fitting": _NO_N_FEATURES}


def test_place_recognizer_passes_check_estimator_on_generic_features():
    """threshold=None: with a threshold, predict answers unknown_label below it, which
    no generic check expects (a classifier's answers are its classes_)."""
    # 16 hidden units: with 8 the DBN's features miss the training accuracy of 0.83 that
    # check_classifiers_train asks for. One layer: a second one, trained for two epochs on
    # 30 rows, hardly moves from its start, so that its units vary by 1e-5 over the rows
    # (0.5 +- 100 float32 ulps), and the scaler divides the features' float32 rounding by
    # that: the subset-invariance checks then pass or fail (differences of 4e-3) by how
    # the machine's BLAS kernels round products of 10 and 30 rows (seen: AVX2 kernels
    # fail, AVX-512 ones passed). Two layers are checked in test_recognizer.py.
    est = _GenericInputRecognizer(threshold=None, hidden_layer_sizes=(16,), n_iter=2,
                                  random_state=0)
    results = check_estimator(est, expected_failed_checks=GENERIC_EXPECTED)
    failed = {r["check_name"] for r in results if r["status"] == "xfail"}
    assert failed == set(GENERIC_EXPECTED)
    passed = {r["check_name"] for r in results if r["status"] == "passed"}
    assert {"check_classifiers_train", "check_dict_unchanged", "check_fit_idempotent",
            "check_supervised_y_2d", "check_requires_y_none",
            "check_non_transformer_estimators_n_iter"} <= passed


# HMMFilter.fit takes the training label sequences, fit(y, lengths), as hmmlearn's
# fit(X, lengths) takes observations: there is no feature matrix X. Every check that
# calls fit(X, y) hands it a 2-D array where the labels go.
_LABELS_NOT_X = ("HMMFilter.fit(y, lengths) takes label sequences, not a feature matrix: "
                 "the generic checks pass a 2-D X as y")
HMM_EXPECTED = dict.fromkeys([
    "check_complex_data", "check_dict_unchanged", "check_dont_overwrite_parameters",
    "check_dtype_object", "check_estimator_sparse_array", "check_estimator_sparse_matrix",
    "check_estimator_sparse_tag", "check_estimators_dtypes",
    "check_estimators_empty_data_messages", "check_estimators_fit_returns_self",
    "check_estimators_nan_inf", "check_estimators_overwrite_params",
    "check_estimators_pickle", "check_f_contiguous_array_estimator",
    "check_fit2d_1feature", "check_fit2d_1sample", "check_fit2d_predict1d",
    "check_fit_check_is_fitted", "check_fit_idempotent", "check_fit_score_takes_y",
    "check_methods_sample_order_invariance", "check_methods_subset_invariance",
    "check_n_features_in", "check_n_features_in_after_fitting",
    "check_pipeline_consistency", "check_positive_only_tag_during_fit",
    "check_readonly_memmap_input"], _LABELS_NOT_X)


def test_hmm_filter_check_estimator():
    results = check_estimator(HMMFilter(), expected_failed_checks=HMM_EXPECTED)
    _check_expected_failures(results, HMM_EXPECTED,
                             ("y for HMMFilter.fit must be a non-empty 1-D array",))
    passed = {r["check_name"] for r in results if r["status"] == "passed"}
    assert {"check_no_attributes_set_in_init", "check_estimators_unfitted",
            "check_get_params_invariance", "check_set_params"} <= passed
