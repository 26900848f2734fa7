"""Field types shared by the configuration models: finite numbers and strict counts and flags.

A NaN or an infinity is never a valid setting: :data:`Finite` rejects them with the key named by
pydantic's location. The types are strict, so a TOML ``side_mm = true`` is an error instead of
1 mm, ``code = 1.5`` is not truncated, and ``enabled = 1`` is not read as true; an integer is
accepted where a float is expected (``side_mm = 3``).
"""
from __future__ import annotations

from typing import Annotated

from pydantic import AllowInfNan, Field, Strict

__all__ = ["Finite", "Count", "Flag", "Vec2", "Vec3", "SNR_DB_RANGE", "SnrDb"]

#: a finite float (int accepted; bool, str, NaN and ±inf rejected)
Finite = Annotated[float, Strict(), AllowInfNan(False)]
#: an integer (bool, float and str rejected)
Count = Annotated[int, Strict()]
#: a boolean (0/1 and "true" rejected)
Flag = Annotated[bool, Strict()]
#: the SNRs a model takes [dB]: 10^(SNR/10) stays a normal float64 far inside (±1e±10 beyond
#: any receiver), and outside it overflows (an OverflowError) or divides by zero
SNR_DB_RANGE = (-100.0, 400.0)
#: an SNR [dB] in :data:`SNR_DB_RANGE`
SnrDb = Annotated[float, Strict(), AllowInfNan(False), Field(ge=SNR_DB_RANGE[0], le=SNR_DB_RANGE[1])]
Vec3 = tuple[Finite, Finite, Finite]
Vec2 = tuple[Finite, Finite]
