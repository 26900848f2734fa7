"""Receiver noise: the ``snr`` and ``physical`` models, their spectra and their generation.

**SNR definition** (mode ``snr``, the paper's "Gaussian noise for SNR = 10 dB"): per pose,

    SNR = P_s / P_n,   P_s = mean over the record of the noise-free, band-passed V_sum² (the AC
                             power of all LEDs together in the sum channel, pass band only) [V²]
                       P_n = variance of the noise added to V_sum, all of it in the pass band [V²]

V_lr and V_bt receive independent noise of the same power: exactly what four independent,
equal-power quadrant noises give, since the rows of the combination matrix are orthogonal with
equal norms. The noise is white over the pass band (flat one-sided PSD P_n / B, B the pass band
width [Hz]) and zero outside it.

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
temperature_k               T of the feedback resistor [K]
amp_current_noise_a_rthz    i_n [A/√Hz]
amp_voltage_noise_v_rthz    e_n [V/√Hz]
diode_capacitance_pf        C_d [pF]
ambient_w_m2                ambient irradiance on the aperture plane [W/m²]
==========================  ====================================================
"""
from __future__ import annotations

import numpy as np

from ..config import SignalSettings

__all__ = [
    "K_B",
    "Q_E",
    "bin_scale",
    "draw_spectrum",
    "quadrant_noise_psd",
    "rng_for",
    "snr_noise_psd",
]

Q_E = 1.602176634e-19   # elementary charge [C]
K_B = 1.380649e-23      # Boltzmann constant [J/K]

#: realizations per independent noise stream; fixed so that realization r of pose p always gets
#: the same noise whatever the batch size, the number of realizations or the thread count
BLOCK = 64


def snr_noise_psd(signal_power_v2: np.ndarray, snr_db: float, bandwidth_hz: float) -> np.ndarray:
    """Flat one-sided PSD [V²/Hz] that puts P_s / SNR of noise power into the pass band."""
    return np.asarray(signal_power_v2, float) / (10.0 ** (snr_db / 10.0) * bandwidth_hz)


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
