"""The front end as built (``signal.hardware``): one receiver's drawn tolerances, the analog
transfer functions, the DC operating point and the receiver's pass band.

* **Unit.** A receiver is one draw from its parts' tolerances: quadrant gains R_f (1 + δ_j), TIA
  poles f_p (1 + π_j), difference-stage gains G_d (1 + γ_c) and TIA output offsets, each uniform
  in its ± bound, from the stream SeedSequence([unit, 0x5eed]) (``tolerances.unit`` picks the
  receiver of the lot). The same receiver serves every pose and realization.
* **Quadrant transfer** (photocurrent → TIA output), G_j(f) = R_f (1 + δ_j) / (1 + j f/f_p,j),
  times the DC restoration's high-pass j(f/f_h) / (1 + j f/f_h) when ``coupling = "ac"``.
* **Operating point.** DC-coupled, quadrant j's TIA output sits at R_f (1 + δ_j) Ī_j + offset_j
  (Ī_j: LEDs' mean light, ambient, dark current); with DC restoration at 0. A TIA or combining
  stage whose output leaves ± ``rail_v`` anywhere in the record is *saturated*: a saturated
  amplifier no longer passes the code, so every LED of that record is lost (status
  ``saturated``). The combining stages follow the filtering stage, which blocks DC: they see the
  AC swing only.
* **Pass band** (analog, ahead of the ADC, so that what it rejects never reaches the converter).
  With ``receiver.reject = "auto"`` and declared interference, the lower edge rises to 1.5× the
  highest declared flicker harmonic below the carrier, and each declared line is notched (±3 bins
  of one period); :func:`band_cost` states the code energy this removes. The receiver's matched
  filters use the same band.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import SignalSettings

__all__ = ["Unit", "draw_unit", "quadrant_transfer", "stage_gains", "band_mask", "band_cost", "tia_dc_v",
           "NOTCH_BINS", "REJECT_EDGE", "passes", "separable_fractions", "flat_field"]

#: half-width of a notch around a declared interference line [bins of one period]
NOTCH_BINS = 3
#: the lower edge rises to this multiple of the highest declared flicker harmonic below the carrier
REJECT_EDGE = 1.5


@dataclass(frozen=True)
class Unit:
    """One receiver's drawn part values (relative deviations, and offsets [V])."""

    gain: np.ndarray        # (Q,) δ_j
    pole: np.ndarray        # (Q,) π_j
    difference: np.ndarray  # (2,) γ_lr, γ_bt
    offset_v: np.ndarray    # (Q,) TIA output offsets [V]


def draw_unit(s: SignalSettings, n_quadrants: int) -> Unit:
    """The receiver ``tolerances.unit`` of the lot (module docstring)."""
    hw = s.hardware
    t = hw.tolerances
    rng = np.random.default_rng(np.random.SeedSequence([t.unit, 0x5EED]))
    u = rng.uniform(-1.0, 1.0, (4, max(n_quadrants, 2)))          # one draw per part, fixed order
    Q = n_quadrants
    return Unit(gain=t.quadrant_gain * u[0, :Q], pole=t.tia_pole * u[1, :Q], difference=t.difference_gain * u[2, :2],
                offset_v=hw.front_end.offset_v * u[3, :Q])


def quadrant_transfer(s: SignalSettings, unit: Unit | None, f_hz: np.ndarray) -> np.ndarray:
    """(Q, …) G_j(f) [V/A] of each quadrant at frequencies ``f_hz`` (…); ``unit`` None: nominal parts."""
    fe = s.hardware.front_end
    f = np.asarray(f_hz, float)
    Q = 4 if unit is None else len(unit.gain)
    dg = np.zeros(Q) if unit is None else unit.gain
    dp = np.zeros(Q) if unit is None else unit.pole
    shape = (Q,) + (1,) * f.ndim
    g = (s.gain_v_per_a * (1.0 + dg)).reshape(shape) * np.ones_like(f)
    g = g.astype(complex)
    if fe.tia_pole_hz is not None:
        g = g / (1.0 + 1j * f[None] / (fe.tia_pole_hz * (1.0 + dp)).reshape(shape))
    if fe.coupling == "ac":
        x = 1j * f / fe.highpass_hz
        g = g * (x / (1.0 + x))[None]
    return g


def stage_gains(s: SignalSettings, unit: Unit | None, n_channels: int) -> np.ndarray:
    """(C,) gains of the combining stages relative to V_sum as built, referred to the nominal G_d
    (what the record is kept in): 1, 1 + γ_lr, 1 + γ_bt."""
    if n_channels == 1:
        return np.ones(1)
    d = np.zeros(2) if unit is None else unit.difference
    return np.r_[1.0, 1.0 + d]


def tia_dc_v(s: SignalSettings, unit: Unit | None, dc_current_a: np.ndarray) -> np.ndarray:
    """(…, Q) DC level of each TIA output [V] for mean quadrant photocurrents (…, Q) [A]."""
    if s.hardware.front_end.coupling == "ac":
        return np.zeros_like(np.asarray(dc_current_a, float))
    Q = np.shape(dc_current_a)[-1]
    dg = np.zeros(Q) if unit is None else unit.gain
    off = np.zeros(Q) if unit is None else unit.offset_v
    return s.gain_v_per_a * (1.0 + dg) * np.asarray(dc_current_a, float) + off


def passes(s: SignalSettings, band: tuple[int, int], n_period: int, f_hz: np.ndarray) -> np.ndarray:
    """Whether the front end's pass band lets frequencies ``f_hz`` through (bool, same shape): the
    band's bins of an N_p-sample period (half a bin beyond its ends, so that a line nudged by a
    clock offset keeps its side), less what ``receiver.reject`` removes (module docstring)."""
    f = np.asarray(f_hz, float)
    df = s.sample_rate_hz / n_period
    lo, hi = ((band[0] - 0.5) * df, (band[1] + 0.5) * df) if s.bandpass else (0.5 * df, s.sample_rate_hz / 2)
    ok = (f >= lo) & (f <= hi)
    hw = s.hardware
    if hw.receiver.reject != "auto":
        return ok
    it = hw.interference
    if it.flicker_depth > 0 and s.bandpass_low_hz is None:
        below = [fh for fh, _ in it.tones[:1 + len(it.flicker_harmonics)] if fh < max(s.carrier_hz, s.chip_rate_hz)]
        if below:
            ok &= f > REJECT_EDGE * max(below)
    for l in it.lines:            # ± (NOTCH_BINS + ½) bins: no bin sits on the edge of a line on a bin
        if l.depth > 0:
            ok &= np.abs(f - l.hz) > (NOTCH_BINS + 0.5) * df
    return ok


def band_mask(s: SignalSettings, band: tuple[int, int], n_period: int, n: int) -> np.ndarray:
    """(n//2 + 1,) bool: the bins of an n-sample record (n a multiple of N_p) that :func:`passes`."""
    return passes(s, band, n_period, np.arange(n // 2 + 1) * s.sample_rate_hz / n)


def band_cost(wave_spec: np.ndarray, band: tuple[int, int], mask: np.ndarray) -> float:
    """Fraction of the codes' in-band energy outside the receiver's mask (what rejection costs) [-]."""
    e = np.abs(wave_spec) ** 2
    full = e[:, band[0]:band[1] + 1].sum()
    kept = e[:, mask[:e.shape[1]]].sum()
    return float(1.0 - kept / full) if full > 0 else 0.0


def separable_fractions(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(…, 4) quadrant fractions of a spot whose light splits separably in x and y with ratios
    (u, v): Q1 (1+u)(1+v)/4, Q2 (1−u)(1+v)/4, Q3 (1−u)(1−v)/4, Q4 (1+u)(1−v)/4 (docs/conventions.md §2).
    Exact for a rectangular spot inside the diode, away from its edge and gap."""
    u, v = np.asarray(u, float), np.asarray(v, float)
    return np.stack([(1 + u) * (1 + v), (1 - u) * (1 + v), (1 - u) * (1 - v), (1 + u) * (1 - v)], -1) / 4


#: Newton iterations of :func:`flat_field` (quadratic convergence: 1e-15 in 5 at 5 % mismatch)
_FF_ITER = 8


def flat_field(px: np.ndarray, py: np.ndarray, gains) -> tuple[np.ndarray, np.ndarray]:
    """Ratios with the quadrant gains ``gains`` (4,) removed: the (u, v) whose separable fractions,
    weighted by the gains, give the measured (p_x, p_y) (Newton from the measured values; NaN stays
    NaN). The correction's own error is second order: mismatch × the spot's departure from
    separability."""
    g = np.asarray(gains, float)
    hx, hy = np.array([1.0, -1, -1, 1]), np.array([1.0, 1, -1, -1])
    px, py = np.asarray(px, float), np.asarray(py, float)
    u, v = px.copy(), py.copy()
    for _ in range(_FF_ITER):
        f = separable_fractions(u, v) * g
        du = np.stack([(1 + v), -(1 + v), -(1 - v), (1 - v)], -1) / 4 * g
        dv = np.stack([(1 + u), (1 - u), -(1 - u), -(1 + u)], -1) / 4 * g
        # residuals F = Σ (h − p) g f for x and y, linear in f
        rx, ry = ((hx - px[..., None]) * f).sum(-1), ((hy - py[..., None]) * f).sum(-1)
        a, b = ((hx - px[..., None]) * du).sum(-1), ((hx - px[..., None]) * dv).sum(-1)
        c, d = ((hy - py[..., None]) * du).sum(-1), ((hy - py[..., None]) * dv).sum(-1)
        det = a * d - b * c
        with np.errstate(divide="ignore", invalid="ignore"):
            u = u - (d * rx - b * ry) / det
            v = v - (-c * rx + a * ry) / det
    return u, v
