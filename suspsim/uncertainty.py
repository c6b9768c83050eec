"""A value with its standard error, as text: the error to two significant digits and the
value rounded to the same decimal (so that no digit is printed that the error makes
meaningless). One helper for the command line, the report and the campaign summary; and
the one rule by which runs of several seeds make one value with its error (seed_mean).

Kept by hand rather than through the `uncertainties` package: that is a dependency for one
format call, and its PDG rule keeps one or two digits depending on the error's leading
digits, where a table reads better with a fixed two.
"""

from __future__ import annotations

import math

import numpy as np

ERROR_DIGITS = 2  # significant digits of the error
PLAIN_DIGITS = 4  # significant digits of a value without an error


def decimals(err: float, digits: int = ERROR_DIGITS) -> int:
    """Decimal places at which `err` (> 0, finite) has `digits` significant digits
    (negative: tens, hundreds, ...)."""
    return digits - 1 - math.floor(math.log10(abs(err)))


def pm(value: float, err: float | None = None, digits: int = ERROR_DIGITS) -> str:
    """'value ± err' rounded to the error's decimal: pm(1.16524, 0.0161) = '1.165 ± 0.016',
    pm(748.83, 3.71) = '748.8 ± 3.7', pm(12345.6, 234.5) = '12350 ± 230'. Without a usable
    error (None, NaN, inf, 0): the value to PLAIN_DIGITS significant digits. A value that
    is not finite: 'n/a'. Very large or small magnitudes share one power of ten:
    '(5.01 ± 0.23)e-07'."""
    if value is None or not math.isfinite(value):
        return "n/a"
    if err is None or not math.isfinite(err) or err == 0:
        return f"{value:.{PLAIN_DIGITS}g}"
    err = abs(err)
    places = decimals(err, digits)
    top = max(abs(value), err)
    if top >= 1e6 or (places > 6 and top < 1e-3):
        exp = math.floor(math.log10(top))
        scale = 10.0**exp
        inner = pm(value / scale, err / scale, digits)
        return f"({inner})e{exp:+03d}"
    # round the error first: 0.0996 at two digits is 0.10, one place fewer
    rounded = round(err, places)
    if rounded > 0 and decimals(rounded, digits) < places:
        places = decimals(rounded, digits)
    if places <= 0:
        step = 10.0 ** (-places)
        return f"{round(value / step) * step:.0f} ± {round(err / step) * step:.0f}"
    return f"{value:.{places}f} ± {err:.{places}f}"


def seed_mean(values, errors) -> tuple[float, float]:
    """The mean of the runs of several seeds at one point (values [k], their own standard
    errors [k]) and its error: the larger of the runs' largest standard error and half the
    spread of the seeds (for two seeds the standard error of their mean). Conservative on
    purpose: with few seeds neither estimate alone is reliable, the runs' own errors miss
    the seed-to-seed differences of the packings, and the spread of two or three values is
    itself uncertain by a factor ~2. NaN errors are ignored; none finite: the spread."""
    values = np.asarray(values, dtype=float)
    errors = np.asarray(errors, dtype=float)
    spread = 0.5 * float(values.max() - values.min())
    own = float(np.nanmax(errors)) if np.isfinite(errors).any() else np.nan
    return float(values.mean()), float(np.nanmax([own, spread]))
