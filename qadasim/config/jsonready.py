"""JSON-ready values: nested containers, arrays and numpy scalars as plain Python, NaN and inf as
None (JSON has no NaN). Shared by every module that writes a JSON summary."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["finite", "jsonable"]


def finite(v) -> float | None:
    """``v`` as a float, None when it is not a finite number (JSON has no NaN)."""
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return None if not math.isfinite(v) else v


def jsonable(obj: Any) -> Any:
    """Nested dicts/lists/arrays/numpy scalars → JSON-ready values (NaN and inf → None)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return finite(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    return obj
