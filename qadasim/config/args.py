"""Checks of the Python API's plain arguments (counts, finite numbers, choices), one line naming
the argument: a wrong type raises :class:`~qadasim.errors.OptionsError` (a ``TypeError``), a value
out of range :class:`~qadasim.errors.InputError` (a ``ValueError``). ``realizations=2.5`` must not
run 2, ``True`` is not a count, and ``algorithm=None`` must not fail deep inside a solver."""
from __future__ import annotations

import math
import numbers
from typing import Any, Iterable

import numpy as np

from ..errors import InputError, OptionsError

__all__ = ["count", "finite", "choice", "ids", "points"]


def count(name: str, v: Any, lo: int = 0, hi: int | None = None) -> int:
    """``v`` as an int in [lo, hi]; bools, floats (even 2.0) and strings are refused."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral):
        raise OptionsError(f"{name}: must be an integer, got {v!r}")
    v = int(v)
    if v < lo or (hi is not None and v > hi):
        rng = f"≥ {lo}" if hi is None else f"in {lo} … {hi:,}"
        raise InputError(f"{name}: must be {rng}, got {v}")
    return v


def finite(name: str, v: Any, optional: bool = False) -> float | None:
    """``v`` as a finite float (None allowed when ``optional``)."""
    if v is None and optional:
        return None
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
        raise OptionsError(f"{name}: must be a number, got {v!r}")
    if not math.isfinite(float(v)):
        raise InputError(f"{name}: must be a finite number, got {v!r}")
    return float(v)


def choice(name: str, v: Any, choices: Iterable[str], optional: bool = False) -> str | None:
    """``v`` as one of ``choices`` (None allowed when ``optional``)."""
    choices = tuple(choices)
    if v is None and optional:
        return None
    if not isinstance(v, str):
        raise OptionsError(f"{name}: must be one of {', '.join(choices)}, got {v!r}")
    if v not in choices:
        raise InputError(f"{name}: unknown {v!r}; choose one of {', '.join(choices)}")
    return v




def ids(name: str, v: Any, n: int) -> np.ndarray:
    """``v`` as ``n`` non-negative integer ids, an (n,) int64 array: 0.5 must not become id 0."""
    a = np.asarray(v)
    if a.dtype == bool or not np.issubdtype(a.dtype, np.integer):
        raise OptionsError(f"{name}: must be integers (one id per pose), got {a.dtype.name} values")
    if a.shape != (n,):
        raise InputError(f"{name}: need {n} ids (one per pose), got shape {a.shape}")
    if (a < 0).any():
        raise InputError(f"{name}: ids must be ≥ 0, got {int(a.min())}")
    return a.astype(np.int64)


def points(name: str, v: Any, shape: tuple[int, ...] | None, what: str, finite: bool = True) -> np.ndarray:
    """``v`` as a float array that broadcasts to ``shape`` (None: any shape), finite unless told
    otherwise (``what`` says the axes in the message, e.g. ``"(P, R, L, 3)"``)."""
    try:
        a = np.asarray(v, float)
    except (TypeError, ValueError):
        raise OptionsError(f"{name}: must be numbers of shape {what}, got {type(v).__name__}") from None
    if shape is not None:
        try:
            a = np.broadcast_to(a, shape)
        except ValueError:
            raise InputError(f"{name}: shape {a.shape} does not fit {what} = {shape}") from None
    if finite and not np.isfinite(a).all():
        raise InputError(f"{name}: must be finite numbers")
    return a
