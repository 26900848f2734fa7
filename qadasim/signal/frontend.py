"""Receiver front end: transimpedance amplifiers, V_sum/V_lr/V_bt combination, band-pass, ADC.

* TIA: v_j = R_f · i_j per quadrant j (R_f = ``gain_v_per_a`` [V/A]).
* Combination (signs of docs/conventions.md §2, Q1 (+x,+y), Q2 (−x,+y), Q3 (−x,−y), Q4 (+x,−y)):
  V_sum = v1+v2+v3+v4, V_lr = (v1+v4) − (v2+v3), V_bt = (v1+v2) − (v3+v4), so that
  V_lr/V_sum = p_x and V_bt/V_sum = p_y of :meth:`ChannelResponse.ratios`. A bare photodiode
  (one "quadrant") gives V_sum only.
* Band-pass: an ideal filter on the DFT bins of the acquisition record. The emission is periodic
  and the acquisition synchronous over whole periods, so the steady-state response of any linear
  time-invariant filter is exactly a per-bin gain; an ideal (0/1) gain is used. The same filter
  acts on all three channels, so it cannot bias V_lr/V_sum or V_bt/V_sum. DC is always stopped
  (ambient light and dark current are DC); the top edge stays strictly below f_s/2 (no Nyquist bin,
  whose phase is ambiguous).
* Difference stages: V_lr and V_bt reach the ADC amplified by ``difference_gain`` G_d relative to
  V_sum (so that the smaller difference signals use the converter too). qadasim keeps every record
  referred to the combination above (gain 1): the ratios and the noise are unchanged, and the ADC
  of channel c acts with step FS/2^bits/G_c and range ±FS/(2 G_c) (G = 1, G_d, G_d)
  (:func:`channel_steps`).
* ADC: uniform mid-tread quantizer, step FS/2^bits, bipolar input range [−FS/2, +FS/2);
  samples beyond it are clipped and the realization is flagged.

==================  ==========================================================
gain_v_per_a        R_f [V/A]
difference_gain     G_d of the V_lr, V_bt stages [-]
bandpass_low_hz     pass-band lower edge [Hz] (None: BPSK f_c − R_c, baseband 0)
bandpass_high_hz    pass-band upper edge [Hz] (None: BPSK f_c + R_c, baseband R_c)
adc.bits            resolution [bit]
adc.full_scale_v    input span FS [V]
==================  ==========================================================
"""
from __future__ import annotations

import math

import numpy as np

from ..config import SignalSettings

__all__ = [
    "CHANNELS",
    "adc_step_v",
    "channel_gains",
    "channel_steps",
    "combination_matrix",
    "passband",
    "passband_edges_hz",
    "quantize",
]

CHANNELS = ("sum", "lr", "bt")

_COMBINE_QADA = np.array([[1, 1, 1, 1],      # V_sum
                          [1, -1, -1, 1],    # V_lr = (v1 + v4) − (v2 + v3)
                          [1, 1, -1, -1]],   # V_bt = (v1 + v2) − (v3 + v4)
                         float)


def combination_matrix(n_quadrants: int) -> np.ndarray:
    """(C, Q) matrix taking quadrant voltages to (V_sum, V_lr, V_bt) (C = 3) or V_sum (Q = 1)."""
    if n_quadrants == 4:
        return _COMBINE_QADA
    if n_quadrants == 1:
        return np.ones((1, 1))
    raise ValueError(f"n_quadrants: the front end handles 4 (QADA) or 1 (photodiode), got {n_quadrants}")


def passband_edges_hz(s: SignalSettings) -> tuple[float, float]:
    """Requested pass band (lo, hi) [Hz] before snapping to DFT bins."""
    rc = s.chip_rate_hz
    if s.modulation == "bpsk":
        lo, hi = max(s.carrier_hz - rc, 0.0), s.carrier_hz + rc
    else:
        lo, hi = 0.0, rc
    if s.bandpass_low_hz is not None:
        lo = s.bandpass_low_hz
    if s.bandpass_high_hz is not None:
        hi = s.bandpass_high_hz
    return lo, hi


def passband(s: SignalSettings, n_samples: int) -> tuple[int, int]:
    """First and last rfft bin (inclusive) of the pass band for a record of ``n_samples``.

    Bin m is at m·f_s/n; DC (m = 0) and the Nyquist bin are never in the band."""
    df = s.sample_rate_hz / n_samples
    lo, hi = passband_edges_hz(s)
    m_lo = max(1, math.ceil(lo / df - 1e-9))
    m_hi = min(math.floor(hi / df + 1e-9), (n_samples - 1) // 2)
    if m_hi < m_lo:
        raise ValueError(f"bandpass: the pass band [{lo:g}, {hi:g}] Hz holds no frequency bin "
                         f"(bin spacing {df:g} Hz, Nyquist {s.sample_rate_hz / 2:g} Hz)")
    return m_lo, m_hi


def adc_step_v(s: SignalSettings) -> float:
    """ADC step FS / 2^bits [V]."""
    return s.adc.full_scale_v / 2.0 ** s.adc.bits


def channel_gains(s: SignalSettings, n_channels: int) -> np.ndarray:
    """(C,) gains of the channels before the ADC, relative to V_sum: (1, G_d, G_d) or (1,) [-]."""
    return np.array([1.0] + [s.difference_gain] * (n_channels - 1))


def channel_steps(s: SignalSettings, n_channels: int) -> np.ndarray:
    """(C,) ADC steps referred to the combination (gain 1): FS / 2^bits / G_c [V]."""
    return adc_step_v(s) / channel_gains(s, n_channels)


def quantize(v_lsb: np.ndarray, bits: int) -> np.ndarray:
    """Quantize in place records in LSB units (R, …); returns the clip flag per record (R,).

    Codes are rint(v) limited to [−2^(bits−1), 2^(bits−1) − 1]."""
    top = 2.0 ** (bits - 1)
    np.rint(v_lsb, out=v_lsb)
    flat = v_lsb.reshape(v_lsb.shape[0], -1)
    clipped = (flat.max(axis=1) > top - 1) | (flat.min(axis=1) < -top)
    np.clip(v_lsb, -top, top - 1, out=v_lsb)
    return clipped
