"""LED radiant-intensity patterns.

``intensity(led, cos_phi)`` returns I(φ) [W/sr] for emission angle φ from the LED's pointing
axis, normalised so that ∫ I dΩ over the sphere equals the optical power P_t.

* Generalized Lambertian: I(φ) = P_t (m+1)/(2π) cos^m φ for φ < 90°, 0 beyond.
* Tabulated: a relative pattern f(φ) = I(φ)/I(0) from a CSV with columns ``angle_deg,relative``
  (0–180°, linear interpolation, 0 beyond the table), scaled by P_t / (2π ∫ f(φ) sin φ dφ).
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from .config import LED, LambertianPattern, TablePattern

__all__ = ["intensity", "load_table", "led_intensities"]


@lru_cache(maxsize=32)
def load_table(file: str) -> tuple[np.ndarray, np.ndarray, float]:
    """Read a tabulated pattern (an absolute path, as the scene stores it): (angles [rad],
    relative f [-], ∫ f dΩ [sr])."""
    path = Path(file)
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as e:
        raise ValueError(f"pattern file {file}: cannot parse (expected 'angle_deg,relative' rows): {e}") from None
    ang = np.deg2rad(data[:, 0])
    f = data[:, 1]
    if data.shape[1] != 2 or np.any(np.diff(ang) <= 0) or ang[0] != 0 or np.any(f < 0):
        raise ValueError(f"pattern file {file}: angles must start at 0 and increase, values must be ≥ 0")
    # exact integral of the piecewise-linear f against sin φ (no quadrature error)
    a0, a1, f0, f1 = ang[:-1], ang[1:], f[:-1], f[1:]
    h = a1 - a0
    s = (f1 - f0) / h
    # ∫ (f0 + s (φ − a0)) sin φ dφ
    prim = lambda phi, fa, sl, a: -(fa + sl * (phi - a)) * np.cos(phi) + sl * np.sin(phi)
    omega = 2 * np.pi * np.sum(prim(a1, f0, s, a0) - prim(a0, f0, s, a0))
    return ang, f, float(omega)


def intensity(led: LED, cos_phi: np.ndarray) -> np.ndarray:
    """Radiant intensity I(φ) [W/sr] of ``led`` at emission angles with cosine ``cos_phi`` [-]."""
    c = np.clip(np.asarray(cos_phi, float), -1.0, 1.0)
    pat = led.pattern
    if isinstance(pat, LambertianPattern):
        m = pat.order
        return np.where(c > 0, led.power_w * (m + 1) / (2 * np.pi) * np.power(np.maximum(c, 0), m), 0.0)
    if isinstance(pat, TablePattern):
        ang, f, omega = load_table(pat.file)
        return led.power_w / omega * np.interp(np.arccos(c), ang, f, right=0.0)
    raise TypeError(f"unknown pattern {pat!r}")


def led_intensities(leds: list[LED], points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intensity from every LED towards world points.

    ============  =========================================
    leds          L LEDs
    points        (P, 3) receiver points [m]
    returns       I (P, L) [W/sr], distance d (P, L) [m], unit direction LED→point (P, L, 3)
    ============  =========================================
    """
    pos = np.array([l.position_m for l in leds], float)
    axis = np.array([l.pointing for l in leds], float)
    d = np.asarray(points, float)[:, None, :] - pos[None]
    dist = np.linalg.norm(d, axis=-1)
    u = d / dist[..., None]
    cos_phi = np.einsum("plk,lk->pl", u, axis)
    I = np.stack([intensity(l, cos_phi[:, k]) for k, l in enumerate(leds)], axis=1)
    return I, dist, u
