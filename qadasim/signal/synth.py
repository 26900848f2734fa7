"""Acquired records of the receiver as built: every LED on its own clock and start, every quadrant
through its own parts, interference lines, and each channel sampled at its own instant.

The emitted modulation of LED i is the band-limited periodic waveform whose samples are b_i[n]
(:mod:`~qadasim.signal.waveforms`; the same waveform the ideal chain uses), run on the LED's clock:
b_i((1 + ε_i)(t − τ_i)). Its line m, at f_m = m f_0 (1 + ε_i) (f_0 = f_s / N_p), reaches channel c as

    V_c(t) ∋ Re[ (2/N_p) B_im κ Σ_j H_cj g_c G_j(f_m) I_ij BP(f_m) e^{j2π f_m (t + δ_c − τ_i)} ]

with I_ij the LED's DC photocurrent in quadrant j, G_j the quadrant's transfer
(:func:`~qadasim.signal.electronics.quadrant_transfer`), H the combination, g_c the stage's gain
error, BP the analog band-pass (1 on the pass band's frequencies, else 0) and δ_c the channel's
sampling delay. A sinusoid through a linear filter stays a sinusoid, so this is the exact steady
state for any ε and τ, not an interpolation: it is evaluated at the sample instants by a chirp z
transform (an FFT when ε = 0). Interference lines (flicker harmonics, ballasts) are sinusoids of
the ambient photocurrent with a random phase per realization, through the same chain.

With every effect off this gives the ideal chain's noise-free records (tested to 1e-12). Burst
(one-shot) emission gates each LED's modulation to one record length from its start.
The quadrant rows (TIA outputs, before the band-pass) serve the saturation check.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft as sfft
from scipy.signal import czt

from ..config import SignalSettings
from .electronics import Unit, passes, quadrant_transfer, stage_gains

__all__ = ["Draws", "records"]


@dataclass(frozen=True)
class Draws:
    """One block of realizations' timing and interference: (R, L) start offsets τ [samples] and
    clock offsets ε [-], (R, T) phases of the interference lines [rad]."""

    tau: np.ndarray
    eps: np.ndarray
    phase: np.ndarray


def _currents(cur, cir, f):
    """(Q, L, K) the LEDs' photocurrent transfer at line frequencies f (L, K) [A]: the DC gain, or
    with ``cir`` = (cir_w (L, Q, T) [W], bin_s, R_λ (L,)) the impulse response's transfer function."""
    if cir is None:
        return cur.T[:, :, None]
    w, bin_s, r_l = cir
    tau = (np.arange(w.shape[-1]) + 0.5) * bin_s
    ph = np.exp(-2j * np.pi * tau[None, :, None] * f[:, None, :])               # (L, T, K)
    return r_l[:, None] * np.einsum("lqt,ltk->qlk", w, ph)


def _lines(s, unit, wave_spec, cur, H, f, bp, n_period, cir=None):
    """Line coefficients (L, Q + C, K) of the quadrant rows (no band-pass) and the channel rows at
    line frequencies f (L, K)."""
    G = quadrant_transfer(s, unit, f)                                   # (Q, L, K)
    q = (2.0 / n_period) * s.modulation_depth * wave_spec[None] * G * _currents(cur, cir, f)   # (Q, L, K) [V]
    g = stage_gains(s, unit, H.shape[0])
    ch = np.einsum("c,cj,jlk->clk", g, H, q) * bp[None]
    return np.concatenate([q, ch], 0).transpose(1, 0, 2)


def records(s: SignalSettings, unit: Unit, wave_spec: np.ndarray, cur: np.ndarray, amb_a: float,
            tones: list[tuple[float, float]], draws: Draws, H: np.ndarray, band: tuple[int, int],
            n_period: int, n_record: int, cir: tuple | None = None) -> np.ndarray:
    """(R, Q + C, N) noise-free records [V]: rows 0 … Q−1 the TIA outputs' AC (full band), then the
    channels V_sum, V_lr, V_bt (band-passed, referred to the nominal stage gains).

    ``wave_spec`` (L, K) the rfft of one period of b; ``cur`` (L, Q) the LEDs' DC photocurrents [A];
    ``amb_a`` the ambient photocurrent per quadrant [A]; ``tones`` (frequency, depth) of the lines;
    ``cir`` = (cir_w (L, Q, T) [W], bin width [s], R_λ [A/W]): the channel's delay profile instead of
    its DC gain (every path delayed, as the ideal chain's ``cir`` mode)."""
    fs = s.sample_rate_hz
    L, K = wave_spec.shape
    Q, C = cur.shape[1], H.shape[0]
    R = draws.tau.shape[0]
    f0 = fs / n_period
    bp_of = lambda f: passes(s, band, n_period, f).astype(float)
    delay = np.r_[np.zeros(Q), np.asarray(s.hardware.converter.channel_delay_s[:C])] * fs   # [samples]
    m = np.arange(K)
    top = K - 1 if n_period % 2 else K - 2                  # no Nyquist line (its phase is ambiguous)
    m = m[1:top + 1]
    spec = wave_spec[:, m]
    out = np.zeros((R, Q + C, n_record))
    n = np.arange(n_record)
    # burst (one-shot) emission: LED i modulates only from its start τ_i for the record's length (its
    # own clock), and sits at its mean power before and after; the gate is applied to the band-limited
    # waveform (the analog filters' transient at the gate's edges is left out)
    burst = None
    if s.hardware.timing.emission == "burst":
        t_led = (n[None, None, :] - draws.tau[:, :, None]) * (1.0 + draws.eps[:, :, None])    # LED time [samples]
        burst = ((t_led >= 0) & (t_led < n_record)).astype(float)                              # (R, L, N)
    sync = not draws.eps.any()
    if sync:
        f = np.broadcast_to(m * f0, (L, m.size))
        bp = bp_of(f)
        coef = _lines(s, unit, spec, cur, H, f, bp, n_period, cir)     # (L, Q+C, K')
        M = n_record // n_period
        ph = np.exp(-2j * np.pi * m[None, None, None, :] * (draws.tau[:, :, None, None] - delay[None, None, :, None])
                    / n_period)                                        # (R, L, Q+C, K')
        if burst is None:
            full = np.zeros((R, Q + C, n_record // 2 + 1), complex)
            full[..., m * M] = (coef[None] * ph).sum(1) * (n_record / 2.0)
            out += sfft.irfft(full, n=n_record, axis=-1)
        else:                      # each LED's part gated by its own burst
            for i in range(L):
                full = np.zeros((R, Q + C, n_record // 2 + 1), complex)
                full[..., m * M] = coef[None, i] * ph[:, i] * (n_record / 2.0)
                out += sfft.irfft(full, n=n_record, axis=-1) * burst[:, i, None, :]
    else:
        for r in range(R):
            for i in range(L):
                e = draws.eps[r, i]
                f = m * f0 * (1.0 + e)
                bp = bp_of(f)[None]
                ci = None if cir is None else (cir[0][i:i + 1], *cir[1:])
                c1 = _lines(s, unit, spec[i:i + 1], cur[i:i + 1], H, f[None], bp, n_period, ci)[0]
                c1 = c1 * np.exp(2j * np.pi * f[None] / fs * (delay[:, None] - draws.tau[r, i]))
                z = np.exp(2j * np.pi * f0 * (1.0 + e) / fs)
                # Σ_m c_m z^{m n} for n = 0 … N−1, m = m_0 … : a chirp z transform, shifted by z^{m_0 n}
                v = czt(c1, m=n_record, w=z, a=1.0, axis=-1) * z ** (m[0] * n)
                out[r] += v.real if burst is None else v.real * burst[r, i]
    if tones and amb_a > 0:
        ft = np.array([t[0] for t in tones])
        dep = np.array([t[1] for t in tones])
        G = quadrant_transfer(s, unit, ft)                             # (Q, T)
        bp = bp_of(ft)
        g = stage_gains(s, unit, C)
        qa = amb_a * dep[None] * G                                     # (Q, T) [V]
        rows = np.concatenate([qa, np.einsum("c,cj,jt->ct", g, H, qa) * bp[None]], 0)   # (Q+C, T)
        t = (n[None, None, :] + delay[:, None, None]) / fs             # (Q+C, 1, N)
        e = np.exp(2j * np.pi * ft[None, :, None] * t)                 # (Q+C, T, N)
        ph = np.exp(1j * draws.phase)                                  # (R, T)
        out += np.einsum("qt,rt,qtn->rqn", rows, ph, e).real
    return out
