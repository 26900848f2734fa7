"""LED radiant intensity inside kernels: a fine table of :func:`qadasim.emission.intensity`.

The emission model stays in one place (``qadasim.emission``); kernels read it through a table
uniform in the emission angle φ ∈ [0, π] with linear interpolation. An azimuth-dependent pattern
(IES/LDT C-planes) enters the ray tracer as its azimuthal average, with a warning naming the LED;
the analytic engine uses the full table. With 8193 nodes the
interpolation error is below 1e-5 relative even for a 20° half-angle Lambertian (m ≈ 45).

==============  ==========================================================
leds            the scene's LEDs
n               nodes per LED [-]
returns         (L, n) intensities I(φ_k) [W/sr], φ_k = k π / (n − 1)
==============  ==========================================================
"""
from __future__ import annotations

import warnings

import numpy as np

from . import env  # noqa: F401, I001  (Dr.Jit's environment, before it is imported)
import drjit as dr
import mitsuba as mi

from ...emission import axisymmetric, intensity
from ...errors import QadasimWarning

__all__ = ["intensity_table", "lookup", "TABLE_NODES"]

TABLE_NODES = 8193


def intensity_table(leds, n: int = TABLE_NODES) -> np.ndarray:
    odd = [l.id for l in leds if not axisymmetric(l)]
    if odd:
        warnings.warn(f"LED(s) {', '.join(odd)}: the ray tracer uses the azimuthal average of the "
                      "azimuth-dependent pattern (the analytic engine uses every C-plane)", QadasimWarning,
                      stacklevel=2)
    phi = np.linspace(0.0, np.pi, n)
    return np.stack([intensity(led, np.cos(phi)) for led in leds])


def lookup(table, n: int, led, phi):
    """I [W/sr] of LED index ``led`` (UInt32) at angle ``phi`` [rad] (Float) from a flat table."""

    x = dr.clip(phi, 0.0, dr.pi) * ((n - 1) / dr.pi)
    k = mi.UInt32(dr.minimum(dr.floor(x), n - 2))
    w = x - mi.Float(k)
    base = led * n + k
    a = dr.gather(mi.Float, table, base)
    b = dr.gather(mi.Float, table, base + 1)
    return dr.fma(w, b - a, a)


def angle_between(a, b):
    """Angle between two (not necessarily unit) vectors [rad], accurate near 0 (atan2 form)."""

    return dr.atan2(dr.norm(dr.cross(a, b)), dr.dot(a, b))
