"""How the reports and the command line write numbers: one place for the percentages."""

import math

__all__ = ["pct"]


def pct(v, digits=1, *, unit="", missing="–"):
    """A fraction as a percentage: ``pct(0.1234) == "12.3"``, ``pct(0.5, unit=" %")``
    ``== "50.0 %"``; ``missing`` for None, NaN and infinity (a rate that could not be
    measured)."""
    if v is None or not math.isfinite(float(v)):
        return missing
    return f"{100 * float(v):.{digits}f}{unit}"
