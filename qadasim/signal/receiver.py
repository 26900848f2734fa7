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

from ..config import SignalSettings
from .correlate import correlate_spectrum, correlation_table, decorrelate, peak_psr
from .electronics import band_mask, flat_field, passes, quadrant_transfer

__all__ = ["receive", "receiver_model", "GN_ITERATIONS"]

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
    """Model waveforms of the LEDs on the N-sample record's masked bins (module docstring).

    A clock offset ε turns line m's phase 2π m (1 + ε)(n − τ)/N_p into the grid's phase, a constant
    2π m ε (n_c − τ)/N_p (n_c the record's middle) and e^{jθ}, θ = 2π ε m (n − n_c)/N_p; the power
    series of e^{jθ} separates m from n: w(n) = Σ_k (2π ε (n − n_c)/N_p)^k / k! · Re[j^k Σ_m c'_m m^k
    e^{j2π m (n − τ)/N_p}], each bracket one inverse FFT. The series stops where its next term is
    below 1e-13 of the first (|θ| ≤ 0.16 rad at 100 ppm, one period: 8 terms); it meets the chirp z
    transform of :mod:`.synth` to 1e-11 (tested)."""

    def __init__(self, s: SignalSettings, wave_spec: np.ndarray, n_p: int, n: int, mask: np.ndarray, band):
        K = wave_spec.shape[1]
        top = K - 1 if n_p % 2 else K - 2
        m = np.arange(1, top + 1)
        f = m * s.sample_rate_hz / n_p
        m = m[passes(s, band, n_p, f)]               # the receiver knows its pass band: no other line arrives
        self.m = m
        self.s, self.n_p, self.n, self.mask = s, n_p, n, mask
        G = quadrant_transfer(s, None, m * s.sample_rate_hz / n_p)[0] / s.gain_v_per_a   # nominal, unit gain
        self.lines = (2.0 / n_p) * wave_spec[:, m] * G[None]                              # (L, K')
        self.nn = np.arange(n)
        self.M = n // n_p

    def waves(self, ks: np.ndarray, tau: np.ndarray, eps: np.ndarray, need_d: bool):
        """Masked rfft bins (B, U) of w_k(n; τ_k, ε_k) for LEDs ``ks`` (U,) at τ (U,), ε (U,), and (need_d)
        of ∂w/∂τ and ∂w/∂ε (same shape), every LED in one batch of inverse FFTs."""
        ks, tau, eps = np.asarray(ks), np.asarray(tau, float), np.asarray(eps, float)
        # phase 2π m (1 + ε)(n − τ)/N_p = 2π m (n − τ)/N_p + 2π m ε (n_c − τ)/N_p + 2π m ε (n − n_c)/N_p: the
        # middle term is a constant per line, so the series runs over n − n_c only (|n − n_c| ≤ N/2)
        n_c = 0.5 * (self.n - 1)
        c = self.lines[ks] * np.exp(-2j * np.pi * self.m[None] * (tau[:, None] - eps[:, None] * (n_c - tau[:, None]))
                                    / self.n_p)                                                          # (U, K')
        rows = np.stack([c, -2j * np.pi * self.m[None] * ((1.0 + eps) / self.n_p)[:, None] * c], 1) if need_d \
            else c[:, None]                                                                              # (U, D, K')
        s_n = self.nn[None] - tau[:, None]                                                               # (U, N)
        d_n = (self.nn - n_c)[None]                                                                      # (1, N)
        x = 2 * np.pi * np.abs(eps).max() * self.m[-1] * np.abs(d_n).max() / self.n_p
        K, term = 1, 1.0
        while term > 1e-13 and K < 200:
            term *= x / K
            K += 1
        u = self.m / self.m[-1]                          # m scaled by its largest: no overflow in m^k
        full = np.zeros((K,) + rows.shape[:2] + (self.n // 2 + 1,), complex)
        pw = np.ones_like(u)
        for k in range(K):
            full[k][..., self.m * self.M] = (1j ** k) * rows * pw * (self.n / 2.0)
            pw = pw * u
        series = sfft.irfft(full, n=self.n, axis=-1)     # (K, U, D, N)
        a = (2 * np.pi * eps[:, None] * self.m[-1] * d_n / self.n_p)[:, None]                           # (U, 1, N)
        v = np.zeros(series.shape[1:])
        fac = np.ones_like(a)
        for k in range(K):
            v += fac * series[k]
            fac = fac * a / (k + 1)
        spec = sfft.rfft(v, axis=-1)[..., self.mask]                                                     # (U, D, B)
        if not need_d:
            return spec[:, 0].T, None, None
        de = sfft.rfft(-(s_n / (1.0 + eps)[:, None]) * v[:, 1], axis=-1)[..., self.mask]
        return spec[:, 0].T, spec[:, 1].T, de.T


def receiver_model(s: SignalSettings, wave_spec: np.ndarray, n_period: int, n: int, band: tuple[int, int]) -> _Model:
    """The fractional receiver's model of the LEDs' waveforms on an n-sample record (``waves(ks, τ, ε,
    need_d)`` → masked rfft bins)."""
    return _Model(s, wave_spec, n_period, n, band_mask(s, band, n_period, n), band)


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
        u = use.size
        for _ in range(GN_ITERATIONS):
            W, dt, de = model.waves(use, tau[r, use], eps[r, use], True)
            amp = _ls(W, v)
            J = [W, dt * amp[None]] + ([de * amp[None]] if track else [])
            step = _ls(np.concatenate(J, 1), v - W @ amp)
            dtau = np.clip(step[u:2 * u], -0.5, 0.5)
            tau[r, use] += dtau
            if track:
                eps[r, use] += np.clip(step[2 * u:3 * u], -1e-3, 1e-3)
            if np.abs(dtau).max() < 1e-9:
                break
        last = None
        for ch in range(C):       # channels sampled together share the waveforms
            if last is None or delays[ch] != delays[ch - 1]:
                last = model.waves(use, tau[r, use] - delays[ch], eps[r, use], False)[0]
            a[r, ch, use] = _ls(last, Xf[r, ch])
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
        model = _Model(s, wave_spec, n_period, N, mask, band)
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
