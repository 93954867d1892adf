"""Checks of values parsed from a file rlnav reads (JSON, YAML): numbers as JSON has them,
where a ``true`` is not the number 1."""

from __future__ import annotations

import math
from typing import Any


def is_whole(value: Any, low: int, high: int) -> bool:
    """Whether ``value`` is an int (not a bool) in [low, high]."""
    return isinstance(value, int) and not isinstance(value, bool) and low <= value <= high


def is_finite(value: Any) -> bool:
    """Whether ``value`` is an int or float (not a bool) and finite."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
