"""Acquired records → code phases, detection, amplitudes and ratios (any record: simulated as built,
or recorded).

``grid`` (qadasim's receiver so far, :mod:`~qadasim.signal.correlate`): the records are averaged
over their periods, band-limited to the receiver's mask (:func:`~qadasim.signal.electronics.band_mask`),
correlated with every reference, the peak lag taken at whole samples, the MAI-cancelled PSR
thresholded and the amplitudes read by the L×L decorrelator at those lags (or the paper-max rule).

``fractional``: starting from the grid's lags and detections, each detected LED's code phase τ_k
[samples] and (``track_clock``) clock offset ε_k are fitted with every amplitude by Gauss–Newton
least squares on the whole sum-channel record, in the frequency domain on the mask's bins, with
the model waveform w_k(n; τ, ε) = b_k((1 + ε)(n − τ)) through the receiver's nominal front end
(the same line model as :mod:`~qadasim.signal.synth`). The amplitudes of each channel are then the
linear least-squares fit of the same waveforms, at that channel's known sampling delay. For
synchronous codes on the sample grid this is the decorrelator; off the grid it is its exact
generalisation, and the L×L system becomes a least-squares fit of L waveforms.
"""
from __future__ import annotations

import numpy as np
import scipy.fft as sfft
from scipy.signal import czt

from ..config import SignalSettings
from .correlate import correlate_spectrum, correlation_table, decorrelate, peak_psr
from .electronics import band_mask, flat_field, quadrant_transfer

__all__ = ["receive", "GN_ITERATIONS"]

#: Gauss–Newton iterations of the fractional receiver (converged to ≪ 1e-6 samples in 4 here)
GN_ITERATIONS = 6


def _grid(s: SignalSettings, X: np.ndarray, wave_spec: np.ndarray, ref: np.ndarray, n_p: int) -> dict:
    """Whole-sample receiver on period-averaged spectra X (R, C, K) with references ``ref`` (L, K)."""
    L = wave_spec.shape[0]
    rho = correlation_table(wave_spec, ref, n_p)
    corr = correlate_spectrum(X, ref, n_p)                             # (R, C, L, N_p)
    c = corr[:, 0].copy()
    lag = np.argmax(c, axis=-1)
    kk = np.arange(L)
    read = lambda lg: np.take_along_axis(corr, lg[:, None, :, None], -1)[..., 0]     # (R, C, L)
    y = read(lag)
    rho_kk = rho[kk, kk, 0]
    if s.mai_cancellation:
        # the other LEDs' reconstructed part Σ_{j≠k} a_j ρ_kj(τ − τ_j) removed before the PSR
        a1 = decorrelate(y, lag, rho, np.ones_like(lag, bool))[:, 0]
        mai = np.zeros_like(c)
        for j in range(L):
            d = (np.arange(n_p)[None, :] - lag[:, j:j + 1]) % n_p                       # (R, N_p)
            g = np.moveaxis(rho[:, j][:, d], 0, 1)                                      # (R, L, N_p)
            mai += np.where(kk[None, :, None] == j, 0.0, a1[:, j, None, None] * g)
        lag2, _, psr = peak_psr(c - mai, s.samples_per_chip)
        lag = lag2
        y = read(lag)
    else:
        _, _, psr = peak_psr(c, s.samples_per_chip)
    detect = psr >= s.detection_psr
    if s.ratio_rule == "paper-max":
        mx = corr.max(axis=-1)
        a = mx / rho_kk
        a[:, 0] = y[:, 0] / rho_kk
        with np.errstate(divide="ignore", invalid="ignore"):
            ratios = mx[:, 1:] / mx[:, :1]
    else:
        a = decorrelate(y, lag, rho, detect) if s.mai_cancellation else y / rho_kk
        with np.errstate(divide="ignore", invalid="ignore"):
            ratios = a[:, 1:] / a[:, :1]
    return dict(lag=lag, psr=psr, detect=detect, a=a, ratios=ratios)


class _Model:
    """Model waveforms of the LEDs on the N-sample record's masked bins (module docstring)."""

    def __init__(self, s: SignalSettings, wave_spec: np.ndarray, n_p: int, n: int, mask: np.ndarray):
        K = wave_spec.shape[1]
        top = K - 1 if n_p % 2 else K - 2
        self.m = np.arange(1, top + 1)
        self.s, self.n_p, self.n, self.mask = s, n_p, n, mask
        G = quadrant_transfer(s, None, self.m * s.sample_rate_hz / n_p)[0] / s.gain_v_per_a   # nominal, unit gain
        self.lines = (2.0 / n_p) * wave_spec[:, self.m] * G[None]                            # (L, K')
        self.nn = np.arange(n)

    def wave(self, k: int, tau: float, eps: float, need_d: bool):
        """Masked rfft bins of w_k(n; τ, ε) and (need_d) of ∂w/∂τ, ∂w/∂ε."""
        f = self.m * (1.0 + eps) / self.n_p                                  # [cycles/sample]
        c = self.lines[k] * np.exp(-2j * np.pi * f * tau)
        if eps == 0.0:
            M = self.n // self.n_p
            full = np.zeros((2 if need_d else 1, self.n // 2 + 1), complex)
            full[0, self.m * M] = c * self.n / 2.0
            if need_d:
                full[1, self.m * M] = -2j * np.pi * f * c * self.n / 2.0
            if not need_d:
                return full[0][self.mask], None, None
            t = sfft.irfft(full[1], n=self.n)
            de = sfft.rfft(-(self.nn - tau) / (1.0 + eps) * t)[self.mask]
            return full[0][self.mask], full[1][self.mask], de
        z = np.exp(2j * np.pi * f[0] / self.m[0])
        sh = z ** (self.m[0] * self.nn)
        rows = np.stack([c, -2j * np.pi * f * c]) if need_d else c[None]
        v = (czt(rows, m=self.n, w=z, a=1.0, axis=-1) * sh).real
        spec = sfft.rfft(v, axis=-1)
        if not need_d:
            return spec[0][self.mask], None, None
        de = sfft.rfft(-(self.nn - tau) / (1.0 + eps) * v[1])
        return spec[0][self.mask], spec[1][self.mask], de[self.mask]


def _ls(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Real least squares of complex A (B, U) x ≈ b (B, …)."""
    Ar = np.concatenate([A.real, A.imag], 0)
    br = np.concatenate([b.real, b.imag], 0)
    return np.linalg.lstsq(Ar, br, rcond=None)[0]


def _fractional(s: SignalSettings, Xf: np.ndarray, model: _Model, lag: np.ndarray, detect: np.ndarray,
                delays: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per realization: fitted τ (R, L) [samples], ε (R, L) and amplitudes a (R, C, L) (0 where undetected)."""
    R, C, _ = Xf.shape
    L = lag.shape[1]
    track = s.hardware.receiver.track_clock
    tau = lag.astype(float)
    eps = np.zeros((R, L))
    a = np.zeros((R, C, L))
    for r in range(R):
        use = np.flatnonzero(detect[r])
        if use.size == 0:
            continue
        v = Xf[r, 0]
        for _ in range(GN_ITERATIONS):
            cols, dts, des = [], [], []
            for k in use:
                w, dt, de = model.wave(k, tau[r, k], eps[r, k], True)
                cols.append(w), dts.append(dt), des.append(de)
            W = np.stack(cols, 1)
            amp = _ls(W, v)
            J = [W, np.stack(dts, 1) * amp[None]]
            if track:
                J.append(np.stack(des, 1) * amp[None])
            step = _ls(np.concatenate(J, 1), v - W @ amp)
            u = use.size
            dtau = np.clip(step[u:2 * u], -0.5, 0.5)
            tau[r, use] += dtau
            if track:
                eps[r, use] += np.clip(step[2 * u:3 * u], -1e-3, 1e-3)
            if np.abs(dtau).max() < 1e-9:
                break
        for ch in range(C):
            W = np.stack([model.wave(k, tau[r, k] - delays[ch], eps[r, k], False)[0] for k in use], 1)
            a[r, ch, use] = _ls(W, Xf[r, ch])
    return tau, eps, a


def receive(s: SignalSettings, records: np.ndarray, wave_spec: np.ndarray, band: tuple[int, int],
            n_period: int) -> dict[str, np.ndarray]:
    """Receiver on records (R, C, N) [V, referred to the nominal stage gains]: ``lag`` (R, L) whole
    samples, ``psr``, ``detect``, ``amplitude`` (sum channel), ``px``, ``py`` (NaN without the
    difference channels) and, fractional, ``tau`` [samples] and ``eps``."""
    R, C, N = records.shape
    M = N // n_period
    X = sfft.rfft(records, axis=-1)
    mask_p = band_mask(s, band, n_period, n_period)
    ref = np.where(mask_p[None], wave_spec, 0.0)
    Xp = np.where(mask_p, X[..., ::M][..., :wave_spec.shape[1]] / M, 0.0)       # the period average's bins
    g = _grid(s, Xp, wave_spec, ref, n_period)
    out = dict(lag=g["lag"], psr=g["psr"], detect=g["detect"], amplitude=g["a"][:, 0])
    ratios = g["ratios"]
    if s.hardware.receiver.acquisition == "fractional":
        mask = band_mask(s, band, n_period, N)
        model = _Model(s, wave_spec, n_period, N, mask)
        delays = np.asarray(s.hardware.converter.channel_delay_s[:C]) * s.sample_rate_hz
        tau, eps, a = _fractional(s, X[..., mask], model, g["lag"], g["detect"], delays)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratios = a[:, 1:] / a[:, :1]
        out.update(tau=tau, eps=eps, amplitude=a[:, 0])
    if C == 3:
        out["px"], out["py"] = ratios[:, 0], ratios[:, 1]
        g = s.hardware.receiver.quadrant_gains
        if g is not None:
            out["px"], out["py"] = flat_field(out["px"], out["py"], g)
    else:
        out["px"] = out["py"] = np.full(g["lag"].shape, np.nan)
    return out
