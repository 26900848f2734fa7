"""LED radiant-intensity patterns.

``intensity(led, cos_phi)`` returns I(φ) [W/sr] for emission angle φ from the LED's pointing
axis, normalised so that ∫ I dΩ over the sphere equals the optical power P_t.

* Generalized Lambertian: I(φ) = P_t (m+1)/(2π) cos^m φ for φ < 90°, 0 beyond.
* Tabulated: a relative pattern f(C, φ) from a CSV, IES LM-63 or EULUMDAT file
  (:mod:`qadasim.config.photometry`: linear interpolation in φ, periodic-linear in the azimuth C,
  0 beyond the table), scaled by P_t / ∫ f dΩ. Azimuth-dependent tables need the emission
  direction, not only its angle: :func:`led_intensities` passes the azimuth; :func:`intensity`
  without one gives the azimuthal average (what the ray tracer uses).

The azimuth C of a direction is measured in the LED's frame (:func:`led_frame`): C = 0 along the
world x axis projected normal to the LED's axis (world y when the axis is along x), turned by the
pattern's ``rotation_deg``; C = 90° is counter-clockwise from it seen from behind the LED.
"""
from __future__ import annotations

import numpy as np

from .config import LED, LambertianPattern, TablePattern
from .config.photometry import read_pattern

__all__ = ["intensity", "load_table", "led_intensities", "led_frame", "emission_angles", "axisymmetric"]


def load_table(file: str) -> tuple[np.ndarray, np.ndarray, float]:
    """A pattern file's azimuthal-average profile: (angles [rad], relative f [-], ∫ f dΩ [sr])."""
    t = read_pattern(file)
    return t.gamma, t.average(), t.omega


def axisymmetric(led: LED) -> bool:
    """True when the LED's intensity depends on the emission angle only."""
    return not isinstance(led.pattern, TablePattern) or led.pattern.table.axisymmetric


def led_frame(led: LED) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(axis, e0, e90): the LED's axis and the directions of its C = 0° and C = 90° planes [-]."""
    a = np.asarray(led.pointing, float)
    ref = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e0 = ref - (ref @ a) * a
    e0 /= np.linalg.norm(e0)
    e90 = np.cross(e0, a)
    rot = led.pattern.rotation if isinstance(led.pattern, TablePattern) else 0.0
    if rot:
        e0, e90 = np.cos(rot) * e0 + np.sin(rot) * e90, -np.sin(rot) * e0 + np.cos(rot) * e90
    return a, e0, e90


def emission_angles(led: LED, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cos φ, C [rad]) of unit directions ``u`` (..., 3) leaving ``led``."""
    a, e0, e90 = led_frame(led)
    u = np.asarray(u, float)
    return u @ a, np.arctan2(u @ e90, u @ e0)


def intensity(led: LED, cos_phi: np.ndarray, azimuth: np.ndarray | None = None) -> np.ndarray:
    """Radiant intensity I [W/sr] of ``led`` at emission angles with cosine ``cos_phi`` [-] and
    azimuths ``azimuth`` [rad] (None: the azimuthal average of an azimuth-dependent table)."""
    c = np.clip(np.asarray(cos_phi, float), -1.0, 1.0)
    pat = led.pattern
    if isinstance(pat, LambertianPattern):
        m = pat.order
        return np.where(c > 0, led.power_w * (m + 1) / (2 * np.pi) * np.power(np.maximum(c, 0), m), 0.0)
    if isinstance(pat, TablePattern):
        t = pat.table
        return led.power_w / t.omega * t.relative(np.arccos(c), azimuth)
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
    d = np.asarray(points, float)[:, None, :] - pos[None]
    dist = np.linalg.norm(d, axis=-1)
    u = d / dist[..., None]
    cols = []
    for k, l in enumerate(leds):
        cos_phi, c = emission_angles(l, u[:, k])
        cols.append(intensity(l, cos_phi, None if axisymmetric(l) else c))
    return np.stack(cols, axis=1), dist, u
