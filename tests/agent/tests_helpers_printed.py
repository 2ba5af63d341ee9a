"""Rounding to printed significant digits (how the paper prints coefficients)."""

import math


def round_sig(values, digits):
    """Round each value to ``digits`` significant digits, as the paper prints them."""
    out = []
    for v in values:
        if v == 0:
            out.append(0.0)
            continue
        exponent = math.floor(math.log10(abs(v)))
        out.append(round(v, digits - 1 - exponent))
    return out
