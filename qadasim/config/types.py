"""Field types shared by the configuration models: finite numbers and strict counts and flags.

A NaN or an infinity is never a valid setting: :data:`Finite` rejects them with the key named by
pydantic's location. The types are strict, so a TOML ``side_mm = true`` is an error instead of
1 mm, ``code = 1.5`` is not truncated, and ``enabled = 1`` is not read as true; an integer is
accepted where a float is expected (``side_mm = 3``).
"""
from __future__ import annotations

from typing import Annotated

from pydantic import AllowInfNan, Strict

__all__ = ["Finite", "Count", "Flag", "Vec2", "Vec3"]

#: a finite float (int accepted; bool, str, NaN and ±inf rejected)
Finite = Annotated[float, Strict(), AllowInfNan(False)]
#: an integer (bool, float and str rejected)
Count = Annotated[int, Strict()]
#: a boolean (0/1 and "true" rejected)
Flag = Annotated[bool, Strict()]
Vec3 = tuple[Finite, Finite, Finite]
Vec2 = tuple[Finite, Finite]
