"""Parameter checks shared by every estimator.

Hyper-parameters are declared once per class in ``_parameter_constraints`` and checked by
scikit-learn's validator, which produces one message form, e.g. "The 'learning_rate'
parameter of GaussianBernoulliRBM must be a float in the range (0.0, inf). Got -1 instead."
Everything from scikit-learn's private validation module is imported here only, so a
change on their side is mended in one place.
"""

import unicodedata
from numbers import Integral, Real

from sklearn.utils._param_validation import (  # noqa: F401  (re-exported)
    Interval,
    InvalidParameterError,
    Options,
    StrOptions,
)
from sklearn.utils._param_validation import (
    validate_parameter_constraints as _sklearn_validate,
)

from tinyplaces.exceptions import InputError

__all__ = ["Integral", "Interval", "InvalidParameterError", "Options", "ParameterError",
           "Real", "StrOptions", "check_fitted", "validate_parameter_constraints"]


class ParameterError(InputError, InvalidParameterError):
    """A hyper-parameter outside its declared range: a user mistake (an
    :class:`~tinyplaces.exceptions.InputError`) that scikit-learn's contract checks also
    recognise as their ``InvalidParameterError``."""


def validate_parameter_constraints(constraints, params, caller_name):
    """scikit-learn's check of ``params`` against ``constraints``, raising
    :class:`ParameterError` in scikit-learn's one message form."""
    try:
        _sklearn_validate(constraints, params, caller_name=caller_name)
    except InvalidParameterError as exc:
        raise ParameterError(str(exc)) from None


def check_fitted(estimator, attribute):
    """scikit-learn's ``check_is_fitted(estimator, attribute)`` (its ``NotFittedError``
    and message when ``attribute`` is missing), without its lookups of the estimator's
    tags when it is there: a robot's one-frame call makes seven such checks, which cost
    more than the frame's whole classifier."""
    if not hasattr(estimator, attribute):
        from sklearn.utils.validation import check_is_fitted

        check_is_fitted(estimator, attribute)


def control_characters(text):
    """Whether ``text`` holds a control character or a line/paragraph separator (what
    an unclosed quote or a pasted tab leaves in a label); unlike ``str.isprintable`` it
    accepts no-break spaces and the joiners of Persian, Indic scripts and emoji."""
    return any(unicodedata.category(c) in ("Cc", "Zl", "Zp") for c in text)
