"""Channel application: rendered gains → quadrant photocurrents → channel modulation amplitudes.

Quadrant j's photocurrent is i_j(t) = Σ_i R_i (h_ij ⊛ P_i)(t) + I_amb,j + I_dark with the LED
intensity P_i(t) = P̄_i (1 + κ b_i(t)) (:mod:`qadasim.signal.waveforms`). The rendered response
already holds R_i P̄_i h_ij as ``current_a`` (R_i: LED i's responsivity, one number or its spectrum
through the diode's curve, :mod:`qadasim.config.spectrum`) (DC gain) and, optionally, the power per delay bin
``cir_w``. After the TIA and the combination (:mod:`qadasim.signal.frontend`), channel c carries

    V_c(f) = Σ_i A_ci(f) · B_i(f)   (+ DC),   A_ci(f) = R_f κ Σ_j H_cj R_i H_ij(f)

where B_i is the DFT of b_i and H_ij(f) the channel's transfer function:

* ``dc``:  H_ij(f) = P̄_i h_ij (frequency-flat); A_ci is a real number [V].
* ``cir``: H_ij(f) = Σ_t cir_ij[t] e^{−j2π f τ_t}, τ_t = (t + ½)·cir_bin_s, the full impulse
  response (direct and reflected paths, Σ_t cir = power). On the DFT bins of a periodic record
  this is band-limited (sub-sample) delay, exact for the band-passed signal.

**Automatic choice.** A delay τ in a path carrying a fraction a of a quadrant's power changes that
quadrant's correlation peak by about a·τ/T_c (the slope of the chip correlation triangle), and the
ratios by the same order. ``auto`` therefore uses the CIR when the largest power-weighted RMS
delay spread of any quadrant's CIR exceeds ``cir_spread_chips`` chips (default 10⁻³: the DC
model's ratio error stays ≲ 10⁻³), and the DC gain otherwise or when no CIR was rendered.

Ambient light: ``ambient_w_m2`` is the irradiance on the aperture plane; the power E·A through
the hole's open area A (:attr:`qadasim.config.Aperture.open_area`: l² for a square, πd²/4 for a
round hole; E·area for a bare photodiode) is split evenly over the quadrants (diffuse light
spreads over the diode), at the responsivity of ``noise.ambient_spectrum``
(:meth:`~qadasim.config.Scene.responsivity_of`: the diode's single number without a curve). It is DC: it matters through shot noise and, without band-pass, the ADC
range.

=====================  =========================================================
current_a              (P, L, Q) rendered DC photocurrents [A]
cir_w                  (P, L, Q, T) power per delay bin [W]
cir_bin_s              delay-bin width [s]
responsivity_a_per_w   R_λ (L,) of each LED's light [A/W]
returns                amplitudes (P, C, L) [V] (dc) or (P, C, L, K) complex [V] (cir)
=====================  =========================================================
"""
from __future__ import annotations

import numpy as np

from ..channel import ChannelResponse
from ..config import QADA, Scene, SignalSettings

__all__ = [
    "ambient_current_a",
    "choose_mode",
    "cir_amplitudes",
    "dc_amplitudes",
    "delay_spread_s",
    "quadrant_dc_current_a",
    "responsivity",
]


def responsivity(scene: Scene) -> np.ndarray:
    """(L,) R_λ of each LED's light [A/W] (:attr:`~qadasim.config.Scene.led_responsivity`)."""
    return scene.led_responsivity


def ambient_current_a(scene: Scene, s: SignalSettings, n_quadrants: int) -> float:
    """Ambient photocurrent per quadrant [A] (module docstring)."""
    rcv = scene.receiver
    area = rcv.aperture.open_area if isinstance(rcv, QADA) else rcv.area_mm2 * 1e-6
    if s.noise.ambient_w_m2 == 0:         # no ambient: its spectrum need not lie inside the diode's curve
        return 0.0
    return scene.responsivity_of(s.noise.ambient_spectrum) * s.noise.ambient_w_m2 * area / n_quadrants


def delay_spread_s(cir_w: np.ndarray, bin_s: float) -> float:
    """Largest power-weighted RMS delay spread over (pose, LED, quadrant) [s]."""
    tau = (np.arange(cir_w.shape[-1]) + 0.5) * bin_s
    w = np.clip(cir_w, 0.0, None)
    tot = w.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (w * tau).sum(-1) / tot
        var = (w * tau ** 2).sum(-1) / tot - mean ** 2
    var = np.where(tot > 0, np.clip(var, 0.0, None), 0.0)
    return float(np.sqrt(var.max())) if var.size else 0.0


def choose_mode(response: ChannelResponse, s: SignalSettings) -> tuple[str, float | None]:
    """("dc" | "cir", largest RMS delay spread [s] or None without a CIR) per the settings."""
    has_cir = response.cir_w is not None and response.cir_bin_s
    if s.channel == "cir" and not has_cir:
        raise ValueError("signal.channel: 'cir' needs a response rendered with a delay profile (cir_w)")
    if not has_cir:
        return "dc", None
    spread = delay_spread_s(response.cir_w, response.cir_bin_s)
    if s.channel != "auto":
        return s.channel, spread
    return ("cir" if spread > s.cir_spread_chips / s.chip_rate_hz else "dc"), spread


def dc_amplitudes(current_a: np.ndarray, combine: np.ndarray, s: SignalSettings) -> np.ndarray:
    """A_ci = R_f κ Σ_j H_cj I_ij, (P, C, L) [V]."""
    return s.gain_v_per_a * s.modulation_depth * np.einsum("cj,plj->pcl", combine, current_a)


def cir_amplitudes(cir_w: np.ndarray, bin_s: float, resp_a_per_w: np.ndarray, combine: np.ndarray,
                   s: SignalSettings, freqs_hz: np.ndarray) -> np.ndarray:
    """A_ci(f) (P, C, L, K) complex [V] from the delay profile, at ``freqs_hz`` (K,); ``resp_a_per_w`` (L,)."""
    tau = (np.arange(cir_w.shape[-1]) + 0.5) * bin_s
    phase = np.exp(-2j * np.pi * np.outer(tau, freqs_hz))                  # (T, K)
    h = np.einsum("pljt,tk->pljk", cir_w, phase)                          # (P, L, Q, K) [W]
    return s.gain_v_per_a * s.modulation_depth * resp_a_per_w[:, None] * np.einsum("cj,pljk->pclk", combine, h)


def quadrant_dc_current_a(current_a: np.ndarray, mean_b: np.ndarray, s: SignalSettings,
                          ambient_a: float) -> np.ndarray:
    """Mean photocurrent per quadrant (P, Q) [A]: Σ_i I_ij (1 + κ mean b_i) + ambient + dark."""
    led = np.einsum("plj,l->pj", current_a, 1.0 + s.modulation_depth * np.asarray(mean_b, float))
    return led + ambient_a + s.dark_current_a
