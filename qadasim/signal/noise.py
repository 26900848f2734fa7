"""Receiver noise: the ``snr`` and ``physical`` models, their spectra and their generation.

**SNR definitions** (mode ``snr``; ``signal.noise.snr_reference`` says what the SNR is measured on).
The seed paper adds "a Gaussian noise … in order to have a SNR of 10 dB" without saying on what, so
qadasim offers the readings below. Each is one sentence here and one branch of :func:`snr_psd`; the
noise is Gaussian and white over its band, and drawn independently per realization.

``sum`` (qadasim's definition, the default)
    SNR = P_s / P_n with P_s the in-band AC power of the noise-free V_sum of all LEDs together and
    P_n the power of the noise added to V_sum, white over the pass band; V_lr and V_bt receive
    independent noise of the same power (what four independent, equal quadrant noises give).
``measured`` (MATLAB ``awgn(x, snr, 'measured')`` on each acquired signal)
    V_sum, V_lr and V_bt each receive independent noise, white over the whole sampled band
    (0, f_s/2), whose power is that signal's own mean square over its noise-free acquired record
    divided by the SNR.
``quadrant`` (noise before the sums)
    Each quadrant's TIA output v_j receives independent noise, white over the pass band, of power
    (in-band AC power of the noise-free v_j) / SNR, and V_sum, V_lr, V_bt carry these noises
    combined like the signals (correlated when the quadrants differ).
``led`` (the SNR of one LED, not of the summed signal)
    As ``sum``, with P_s the mean over the LEDs of the in-band AC power of each LED's own part of
    the noise-free V_sum.
``matched`` (the SNR after the matched filter)
    As ``sum`` in shape (white over the pass band, equal and independent in the three channels),
    with the level set so that the mean over the LEDs of the squared noise-free matched-filter peak
    of each LED alone in V_sum, over the variance of the matched-filter output noise, is the SNR.

Whatever the reference, :attr:`~qadasim.signal.Measurement.snr_db_measured` reports the realized
SNR in qadasim's own (``sum``) definition, so the readings can be compared on one scale.

**Physical model** (mode ``physical``): independent per quadrant j, one-sided PSD at the TIA
output [V²/Hz]

    S_j(f) = R_f² (2 q I_j + 4 k T / R_f + i_n²) + e_n² (1 + (2π f R_f C_d)²)

with I_j the quadrant's mean photocurrent (all LEDs' mean power, ambient light, dark current),
R_f the feedback resistor, i_n and e_n the op-amp's current and voltage noise densities and C_d
the quadrant capacitance (the e_n noise gain of a TIA is |1 + jωR_f C_d|; the feedback capacitor
and the op-amp's own roll-off are neglected, the band-pass bounds the band). The channel noises
are then combined like the signals, so V_sum, V_lr, V_bt noise is correlated when the quadrant
currents differ.

**Generation.** Noise is drawn directly as DFT coefficients of the record on the pass-band bins
only (outside them the band-pass would remove it anyway): for a one-sided PSD S [V²/Hz] and a
record of N samples at bin spacing Δf, Re and Im of bin m are independent N(0, N² S(f_m) Δf / 4),
which gives the time-domain variance Σ_m S(f_m) Δf. This draws half as many Gaussians as white
time-domain noise at the default sampling and needs no filtering step.

==========================  ====================================================
snr_db                      target SNR [dB]
snr_reference               what the SNR is measured on (above)
temperature_k               T of the feedback resistor [K]
amp_current_noise_a_rthz    i_n [A/√Hz]
amp_voltage_noise_v_rthz    e_n [V/√Hz]
diode_capacitance_pf        C_d [pF]
ambient_w_m2                ambient irradiance on the aperture plane [W/m²]
==========================  ====================================================
"""
from __future__ import annotations

import numpy as np

from dataclasses import dataclass

from ..config import SignalSettings
from ..config.signal import SNR_REFERENCES

__all__ = [
    "K_B",
    "Q_E",
    "SNR_REFERENCES",
    "SNRInputs",
    "bin_scale",
    "draw_spectrum",
    "quadrant_noise_psd",
    "rng_for",
    "snr_noise_psd",
    "snr_psd",
]

Q_E = 1.602176634e-19   # elementary charge [C]
K_B = 1.380649e-23      # Boltzmann constant [J/K]

#: realizations per independent noise stream; fixed so that realization r of pose p always gets
#: the same noise whatever the batch size, the number of realizations or the thread count
BLOCK = 64


def snr_noise_psd(signal_power_v2: np.ndarray, snr_db: float, bandwidth_hz: float) -> np.ndarray:
    """Flat one-sided PSD [V²/Hz] that puts P_s / SNR of noise power into the pass band."""
    return np.asarray(signal_power_v2, float) / (10.0 ** (snr_db / 10.0) * bandwidth_hz)


@dataclass
class SNRInputs:
    """Noise-free powers of a chunk of P poses that the SNR definitions refer to.

    ===============  ==================================================================
    sum_power        (P,) in-band AC power of V_sum (all LEDs) [V²]
    channel_ms       (P, C) mean square of each acquired channel record (V_sum, V_lr, V_bt) [V²]
    quadrant_power   (P, Q) in-band AC power of each quadrant's TIA output [V²]
    led_power        (P, L) in-band AC power of each LED's own part of V_sum [V²]
    led_peak         (P, L) noise-free matched-filter peak of each LED alone in V_sum [V]
    ref_energy       (L,) Σ_m |REF_k[m]|² over the pass band of one period's DFT [-]
    bandwidth_hz     width of the pass band (of the bins that receive noise) [Hz]
    full_band_hz     width of the whole sampled band, bins 1 … N/2 − 1 [Hz]
    period_df_hz     bin spacing of one code period's DFT, f_s / N_p [Hz]
    periods          code periods averaged coherently [-]
    ===============  ==================================================================
    """

    sum_power: np.ndarray
    channel_ms: np.ndarray
    quadrant_power: np.ndarray
    led_power: np.ndarray
    led_peak: np.ndarray
    ref_energy: np.ndarray
    bandwidth_hz: float
    full_band_hz: float
    period_df_hz: float
    periods: int


def snr_psd(reference: str, snr_db: float, x: SNRInputs) -> tuple[np.ndarray, bool]:
    """Flat one-sided noise PSD [V²/Hz] of each channel (P, C) or quadrant (P, Q) for a target SNR.

    Returns the PSD and whether it applies to the quadrants (``quadrant``: combine it like the
    signals) or to the channels. The band is the pass band, except for ``measured`` (the whole
    sampled band). Definitions in the module docstring."""
    snr = 10.0 ** (snr_db / 10.0)
    C = x.channel_ms.shape[1]
    if reference == "sum":
        return np.repeat(snr_noise_psd(x.sum_power, snr_db, x.bandwidth_hz)[:, None], C, axis=1), False
    if reference == "measured":
        return x.channel_ms / (snr * x.full_band_hz), False
    if reference == "quadrant":
        return x.quadrant_power / (snr * x.bandwidth_hz), True
    if reference == "led":
        return np.repeat(x.led_power.mean(1)[:, None] / (snr * x.bandwidth_hz), C, axis=1), False
    if reference == "matched":
        # σ²_k = (S / M) Δf_p Σ_m |REF_k|² is the output noise of LED k's filter (predict.py)
        peak2 = (x.led_peak ** 2).mean(1)
        psd = peak2 * x.periods / (snr * x.period_df_hz * float(np.mean(x.ref_energy)))
        return np.repeat(psd[:, None], C, axis=1), False
    raise ValueError(f"snr_reference: unknown {reference!r}; choose one of {SNR_REFERENCES}")


def quadrant_noise_psd(s: SignalSettings, dc_current_a: np.ndarray, freqs_hz: np.ndarray) -> np.ndarray:
    """Physical output-voltage PSD per quadrant (..., Q, K) [V²/Hz] (module docstring).

    ``dc_current_a`` (..., Q) mean photocurrent per quadrant [A]; ``freqs_hz`` (K,) [Hz]."""
    n = s.noise
    rf = s.gain_v_per_a
    i_white = 2 * Q_E * np.asarray(dc_current_a, float) + 4 * K_B * n.temperature_k / rf \
        + n.amp_current_noise_a_rthz ** 2                                  # [A²/Hz]
    wrc = 2 * np.pi * np.asarray(freqs_hz, float) * rf * n.diode_capacitance_pf * 1e-12
    e_part = n.amp_voltage_noise_v_rthz ** 2 * (1.0 + wrc ** 2)             # [V²/Hz]
    return rf ** 2 * i_white[..., None] + e_part


def bin_scale(psd_v2_hz: np.ndarray, n_samples: int, df_hz: float) -> np.ndarray:
    """Std of Re and of Im of a DFT bin for one-sided PSD S: N·sqrt(S Δf)/2 [V]."""
    return 0.5 * n_samples * np.sqrt(np.asarray(psd_v2_hz, float) * df_hz)


def draw_spectrum(rng: np.random.Generator, shape: tuple[int, ...], scale: np.ndarray) -> np.ndarray:
    """Complex64 DFT coefficients (shape) with independent N(0, scale²) real and imaginary parts.

    ``scale`` broadcasts against ``shape`` (e.g. (C, K) for shape (R, C, K))."""
    g = rng.standard_normal(shape + (2,), dtype=np.float32).view(np.complex64)[..., 0]
    g *= np.asarray(scale, np.float32)
    return g


def rng_for(seed: int, pose_id: int, block: int) -> np.random.Generator:
    """The noise stream of realizations [block·BLOCK, (block+1)·BLOCK) of one pose."""
    return np.random.Generator(np.random.SFC64(np.random.SeedSequence([int(seed), int(pose_id), int(block)])))
