"""The one check of a plain numeric keyword: its type and range, with an error that names the keyword."""

from __future__ import annotations

import math
import numbers
from typing import Any


def real_number(name: str, value: Any, *, unit: str = "", positive: bool = False) -> float:
    """``value`` as a float if it is a finite real number (``positive``: and > 0); else ``ValueError``.

    Strings, booleans, sequences and complex numbers are refused, whatever they could be converted to, so
    ``control_hz="100"`` fails as ``substeps=4.0`` does.
    """
    unit_text = f" ({unit})" if unit else ""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        kind = "a positive number" if positive else "a finite number"
        raise ValueError(f"{name} must be {kind}{unit_text}, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{name} must be a positive number{unit_text}, got {value!r}")
    return float(value)


def positive_integer(name: str, value: Any) -> int:
    """``value`` as an int if it is an integer >= 1 (not a bool, not a float such as 4.0); else ``ValueError``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)
