"""The conservation invariant every engine's response passes before any (pose, LED) is called ``ok``.

:func:`~qadasim.engines.render` applies :func:`check_response` to what an engine hands back. Per
(pose, LED), in this order (the first check that fails names the status):

==================  ==========================================================================
status              the check that failed
==================  ==========================================================================
nonfinite_power     a quadrant's power is NaN or ±inf
negative_power      a quadrant's power is below zero by more than its own noise
                    (``NEGATIVE_SIGMAS`` × ``stderr_w``, plus 1e-9 of the larger of the LED's total and its
                    direct bound: rounding)
nonconservative     the total power on the receiver exceeds the bound :func:`power_bound`
ratio_out_of_range  a QADA ratio p_x or p_y (eqs. 1–2) lies outside [−1, 1] (beyond 1e-6)
==================  ==========================================================================

A (pose, LED) that passes keeps the status its engine gave it (a valid run is unchanged, bit for
bit); one that fails gets the status above instead, whatever it was, and the pipeline, studies
and text outputs then name it instead of ``ok``.

The bound (:func:`power_bound`)
-------------------------------
For LED ``k`` of optical power P emitting with a pattern whose peak intensity per watt is
i_max = max I / P [1/sr] (Lambertian of order m: (m + 1)/(2π); a table: max f / ∫ f dΩ), the
power the receiver may report is at most

    P_bound = P · [ min(1, i_max · A / d²) + ρ / (1 − ρ) ]

* **Direct light** (``min(1, i_max·A/d²)``). Every ray reaching the diode straight from the LED
  crosses the receiver's front face, a flat area A whose every point lies at least d from the
  LED. The solid angle it subtends is ∫ cos θ dA / r² ≤ A / d², and the LED puts at most
  I_max = P·i_max into each steradian, so the direct power is ≤ P·i_max·A/d²; it is also ≤ P
  (the LED emits no more). A is the larger of the aperture plate's square (``plate_side_mm``²;
  it contains the hole, the housing and the diode, so any Monte Carlo estimator sampling the
  hole or an entry square inside the plate stays under it sample by sample) and a hood's top
  opening (a reflective hood can send light into the hole that would miss it: all of it entered
  through the hood's top); a bare photodiode's A is its area. d is the LED's distance to the
  pose minus a radius R that encloses all of these faces (height of the plate plus its
  thickness, the offset, the plate's half-diagonal, the hood's height: generous); d ≤ 0 gives 1.
* **Reflected light** (``ρ/(1 − ρ)``). Follow the emitted power along straight segments between
  surfaces: after k reflections at surfaces whose reflectance (albedo) is at most ρ the power on
  all segments of order k together is ≤ P·ρᵏ. A straight segment crosses a flat face (the
  receiver's aperture, or its diode) at most once, so the light of order k on the receiver is
  ≤ P·ρᵏ, whether the engine treats the receiver as an absorber (the ray tracer) or as a
  transparent point of the room (the probes of the hybrid engine). Summed over k ≥ 1 that is
  P·ρ/(1 − ρ): the integrating-sphere limit with the whole room's light on the receiver
  (A/A_room = 1), an upper bound for any room shape and any distribution of the light. ρ is the
  largest reflectance in the scene: the box room's walls, ceiling, floor and furniture (``black``:
  0; ``roughplastic``: 1, since its specular coat adds to ρ), the hood's inner walls; a room
  given as Mitsuba XML (reflectances not read here) or a largest ρ of 1 gives no bound on the
  reflected light (∞: only the other checks apply). A room whose reflectance is 1 is refused at
  load (:class:`~qadasim.config.Material`).

The bound is loose by design (orders of magnitude above real channels: it must never flag correct
physics, including Monte Carlo noise), so it catches gross failures — a diverging series of
reflections, a broken normalization, a wrong unit — not small biases. Glass (a window) splits
power into reflected and transmitted parts that sum to it and adds no power; the diode absorbs
what it receives.
"""
from __future__ import annotations

import numpy as np

from ..channel import STATUS_CODE, ChannelResponse
from ..config import LambertianPattern, Scene, TablePattern
from ..config.scene import Photodiode

__all__ = ["check_response", "power_bound", "peak_intensity_per_watt", "largest_reflectance",
           "receiver_face", "CHECKS", "NEGATIVE_SIGMAS"]

MM = 1e-3
#: how many standard errors a quadrant's power may lie below zero (noise of a Monte Carlo or
#: replica estimate) before it counts as negative
NEGATIVE_SIGMAS = 5.0
#: relative slack of the comparisons (rounding)
_REL = 1e-9
#: how far beyond ±1 a ratio may lie (rounding of the tolerated negatives)
_RATIO_TOL = 1e-6
#: the checks, in the order they are applied, by the status they set
CHECKS = ("nonfinite_power", "negative_power", "nonconservative", "ratio_out_of_range")


def peak_intensity_per_watt(led) -> float:
    """i_max = max I / P [1/sr] of an LED's pattern (∞ for a table whose ∫ f dΩ is not positive)."""
    pat = led.pattern
    if isinstance(pat, LambertianPattern):
        return (pat.order + 1) / (2 * np.pi)
    if isinstance(pat, TablePattern):
        t = pat.table
        with np.errstate(divide="ignore", invalid="ignore"):
            v = float(np.max(t.f)) / float(t.omega) if t.omega > 0 else np.inf
        return v if np.isfinite(v) and v >= 0 else np.inf
    return np.inf


def largest_reflectance(scene: Scene) -> float:
    """ρ: the largest reflectance of a surface in the scene (module docstring; 1: unknown)."""
    rho = [0.0]
    rcv = scene.receiver
    if not isinstance(rcv, Photodiode) and rcv.hood.enabled:
        rho.append(float(rcv.hood.reflectance))
    room = scene.room
    if room is not None:
        if room.kind != "box":
            return 1.0
        m = room.materials
        for mat in [m.walls, m.ceiling, m.floor] + [x.material for x in (*room.furniture, *room.surfaces)]:
            if mat.bsdf == "black":
                continue
            rho.append(1.0 if mat.bsdf == "roughplastic" else float(mat.reflectance))
    return float(min(max(rho), 1.0))


def receiver_face(scene: Scene) -> tuple[float, float]:
    """(A [m²], R [m]): the receiver's front face through which all its light passes and the
    radius about the pose enclosing it (module docstring)."""
    rcv = scene.receiver
    if isinstance(rcv, Photodiode):
        a = rcv.area_mm2 * MM * MM
        return a, float(np.sqrt(a)) + MM
    ap = rcv.aperture
    side = max(float(ap.plate_side_mm) * MM, float(np.sqrt(ap.open_area)))
    hd = rcv.hood
    hood_side = hd.inner_side_of(ap) + 2 * hd.wall_mm * MM if hd.enabled else 0.0
    side = max(side, hood_side)
    off = float(np.hypot(*np.asarray(ap.offset, float)))
    r = (ap.height + ap.thickness + (hd.height if hd.enabled else 0.0) + off
         + side / np.sqrt(2) + MM)
    return side * side, float(r)


def power_bound(scene: Scene, poses: np.ndarray) -> np.ndarray:
    """(P, L) the most power [W] the receiver may report for each pose and LED (module docstring)."""
    direct, refl = _bounds(scene, poses)
    return direct + refl


def _bounds(scene: Scene, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P, L) the direct and the reflected parts of :func:`power_bound` [W]."""
    poses = np.asarray(poses, float).reshape(-1, 6)
    area, reach = receiver_face(scene)
    rho = largest_reflectance(scene)
    refl = rho / (1.0 - rho) if rho < 1.0 else np.inf
    direct = np.empty((len(poses), len(scene.leds)))
    for k, led in enumerate(scene.leds):
        d = np.linalg.norm(poses[:, :3] - np.asarray(led.position_m, float), axis=1) - reach
        imax = peak_intensity_per_watt(led)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            frac = np.where(d > 0, np.minimum(1.0, imax * area / np.where(d > 0, d, 1.0) ** 2), 1.0)
        frac = np.where(np.isnan(frac), 1.0, frac)
        direct[:, k] = led.power_w * frac
    return direct, np.broadcast_to(refl * np.array([led.power_w for led in scene.leds]), direct.shape)


def check_response(scene: Scene, resp: ChannelResponse) -> ChannelResponse:
    """Apply the invariant (module docstring) to ``resp``; returns it, with the status of every
    (pose, LED) that fails a check set to that check's name (the status array is copied only
    then). The powers themselves are left as the engine gave them."""
    pw = np.asarray(resp.power_w, float)
    if pw.size == 0:
        return resp
    P, L, Q = pw.shape
    codes = np.zeros((P, L), np.int16)          # 0: passes
    finite = np.all(np.isfinite(pw), axis=-1)
    se = resp.stderr_w if resp.stderr_w is not None else np.zeros_like(pw)
    se = np.where(np.isfinite(se), np.abs(se), 0.0)
    direct, refl = _bounds(scene, resp.poses)
    with np.errstate(invalid="ignore", over="ignore"):
        scale = np.maximum(np.sum(np.abs(pw), axis=-1), direct)[..., None]   # rounding: of the largest power
        negative = np.any(pw < -(NEGATIVE_SIGMAS * se + _REL * scale), axis=-1)
        total = pw.sum(-1)
        bound = direct + refl
        over = total > bound * (1 + _REL)
        bad_ratio = np.zeros((P, L), bool)
        if Q == 4:
            s = total
            px = (pw[..., 0] + pw[..., 3] - pw[..., 1] - pw[..., 2]) / np.where(s > 0, s, 1.0)
            py = (pw[..., 0] + pw[..., 1] - pw[..., 2] - pw[..., 3]) / np.where(s > 0, s, 1.0)
            bad_ratio = (s > 0) & ((np.abs(px) > 1 + _RATIO_TOL) | (np.abs(py) > 1 + _RATIO_TOL))
    for name, bad in reversed(list(zip(CHECKS, (~finite, negative & finite, over & finite, bad_ratio & finite)))):
        codes[bad] = STATUS_CODE[name]
    if codes.any():
        status = np.array(resp.status, copy=True)
        status[codes != 0] = codes[codes != 0]
        resp.status = status
    return resp
