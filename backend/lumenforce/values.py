"""Plain values for JSON, CSV rows and the database: the one place NaN and infinities become
"no value" (None) and numpy scalars become Python's."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def plain(value: Any) -> Any:
    """value with numpy scalars unwrapped and non-finite floats (NaN, +-inf) as None; every
    other value as it is."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def finite_or_none(x: float | None) -> float | None:
    """A finite number as a float, else None."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None
