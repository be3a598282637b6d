"""The one way reports and the command line write percentages."""

import numpy as np

from tinyplaces._format import pct


def test_pct_writes_fractions_as_percentages_and_marks_what_was_not_measured():
    assert pct(0.1234) == "12.3" and pct(0.1234, 2) == "12.34" and pct(1) == "100.0"
    assert pct(0.5, unit=" %") == "50.0 %" and pct(np.float32(0.25), unit="%") == "25.0%"
    for missing in (None, float("nan"), np.float32("nan"), np.inf):
        assert pct(missing) == "–" and pct(missing, missing="n/a") == "n/a"
