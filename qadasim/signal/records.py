"""Everything a signal-chain run fixes before drawing noise: settings, the plan and the
noise-free records of a chunk of poses.

:func:`resolve_settings` applies a call's overrides; :func:`make_plan` builds the :class:`Plan`
(codes, waveforms, references, pass band, correlation tables; cached); :func:`front_end` the
noise-free records.
:func:`clean_records` computes, in float64, the noise-free record of each pose, its correlations
with every reference, the noise-free peak lags and amplitudes, the MAI tables and the noise scale
per DFT bin (:class:`Clean`). Both :func:`~qadasim.signal.chain.measure` and
:func:`~qadasim.signal.predict.predict_ratio_std` start from them.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import scipy.fft as sfft
from pydantic import ValidationError

from ..channel import ChannelResponse
from ..config import Scene, SignalSettings
from ..config.args import finite
from ..config.signal import PAPER_SNR_REFERENCE
from ..errors import OptionsError
from . import channel as chan
from .codes import bipolar, code_set
from .correlate import band_limited, correlate_spectrum, correlation_table, decorrelate, lag_windows
from .frontend import channel_steps, combination_matrix, passband
from .noise import SNRInputs, bin_scale, quadrant_noise_psd, snr_psd
from .waveforms import modulation_waveforms

__all__ = ["Plan", "Clean", "Front", "make_plan", "resolve_settings", "clean_records", "front_end",
           "snr_inputs", "noise_psd", "channel_noise_var", "adc_dtype", "noise_record"]


# ============================================================================ settings
def resolve_settings(scene: Scene, snr_db: float | None = None, noise: str | None = None,
                     ratio_rule: str | None = None, snr_reference: str | None = None) -> SignalSettings:
    """The scene's signal settings with the call's overrides applied (validated); the gain is left
    as the scene sets it (:func:`qadasim.signal.gain.prepare` resolves ``"auto"``)."""
    s = scene.signal
    upd_noise: dict[str, Any] = {}
    if snr_db is not None:
        upd_noise.update(snr_db=finite("snr_db", snr_db), mode="snr")
    if noise is not None:
        upd_noise["mode"] = noise
    if snr_reference is not None:
        upd_noise["snr_reference"] = snr_reference
    d = s.model_dump()
    d["noise"].update(upd_noise)
    if d["noise"]["snr_reference"] == "paper":
        d["noise"]["snr_reference"] = PAPER_SNR_REFERENCE
    if ratio_rule is not None:
        d["ratio_rule"] = ratio_rule
    try:
        return SignalSettings.model_validate(d)
    except ValidationError as e:    # the scene was valid: the call's override is wrong, named as its argument
        err = e.errors()[0]
        arg = {"mode": "noise"}.get(str(err["loc"][-1]), str(err["loc"][-1]))
        raise OptionsError(f"{arg}: {err['msg']} (got {err.get('input')!r})") from None


# ============================================================================ plan
@dataclass(frozen=True, eq=False)
class Plan:
    """Everything fixed by the settings and the LEDs' codes (cached across calls).

    =============  =====================================================
    n_period       N_p samples per code period [samples]
    n_record       N = periods · N_p samples acquired [samples]
    b              (L, N_p) modulation waveforms [-]
    wave_spec      (L, K) rfft of b [-]
    ref_spec       (L, K) rfft of the band-limited references [-]; ref_conj32 its conjugate
    windows        (L, N_p+1, N_p) view of the references at every lag (float32)
    band           (lo, hi) pass-band bins of the N_p DFT
    band_record    (lo, hi) pass-band bins of the N DFT
    signal_band*   bins of the ``sum`` SNR's signal and noise powers (pass band, or all but DC
                   without band-pass)
    noise_band*    bins that receive noise: ``signal_band``, or ``full_band`` (all but DC and
                   Nyquist) for the ``measured`` SNR
    rho            (L, L, N_p) code cross-correlation table (rho_windows: at every lag)
    =============  =====================================================
    """

    s: SignalSettings
    codes: tuple[int, ...]
    n_period: int
    n_record: int
    b: np.ndarray
    wave_spec: np.ndarray
    ref_spec: np.ndarray
    windows: np.ndarray
    band: tuple[int, int]
    band_record: tuple[int, int]
    noise_band: tuple[int, int]
    noise_band_record: tuple[int, int]
    signal_band: tuple[int, int]
    signal_band_record: tuple[int, int]
    full_band: tuple[int, int]
    rho: np.ndarray
    rho_windows: np.ndarray
    ref_conj32: np.ndarray

    @property
    def fs(self) -> float:
        return self.s.sample_rate_hz

    @property
    def n_leds(self) -> int:
        return len(self.codes)

    def freqs(self, n: int, lo: int, hi: int) -> np.ndarray:
        """Frequencies of rfft bins lo … hi of an n-sample record [Hz]."""
        return np.arange(lo, hi + 1) * self.fs / n


@lru_cache(maxsize=16)
def make_plan(s: SignalSettings, codes: tuple[int, ...]) -> Plan:
    """Build (or fetch) the :class:`Plan` for settings ``s`` and LED code indices ``codes``."""
    cs = code_set(s.code.family, s.code.length)
    if max(codes) >= len(cs):
        raise ValueError(f"leds[].code: index {max(codes)} but the {s.code.family} set of length "
                         f"{s.code.length} has {len(cs)} codes (0 … {len(cs) - 1})")
    chips = bipolar(cs[list(codes)])
    b = modulation_waveforms(chips, s.samples_per_chip, s.modulation, s.cycles_per_chip)
    n_p = b.shape[1]
    n = n_p * s.periods
    band, band_rec = passband(s, n_p), passband(s, n)
    full, full_rec = (1, (n_p - 1) // 2), (1, (n - 1) // 2)
    sig, sig_rec = (band, band_rec) if s.bandpass else (full, full_rec)
    wide = s.noise.mode == "snr" and s.noise.snr_reference == "measured"     # awgn: the whole sampled band
    wave_spec = sfft.rfft(b, axis=-1)
    ref_spec = band_limited(wave_spec, *band)
    ref_t = sfft.irfft(ref_spec, n=n_p, axis=-1)
    ref32 = ref_t.astype(np.float32)
    rho = correlation_table(wave_spec, ref_spec, n_p)
    plan = Plan(s=s, codes=tuple(codes), n_period=n_p, n_record=n, b=b, wave_spec=wave_spec,
                ref_spec=ref_spec,
                windows=lag_windows(ref32), band=band, band_record=band_rec,
                noise_band=full if wide else sig, noise_band_record=full_rec if wide else sig_rec,
                signal_band=sig, signal_band_record=sig_rec, full_band=full,
                rho=rho, rho_windows=lag_windows(rho.astype(np.float32)),
                ref_conj32=np.conj(ref_spec).astype(np.complex64))
    for a in (plan.b, plan.wave_spec, plan.ref_spec, plan.ref_conj32, plan.rho):
        a.setflags(write=False)
    return plan


# ============================================================================ noise-free records
@dataclass
class Front:
    """Noise-free front-end records of a chunk of poses (one code period), before the matched filters.

    =========  ===============================================================
    X          (P, C, K) rfft of V_sum, V_lr, V_bt (band-passed if enabled) [V]
    time       (P, C, N_p) the same records in time [V]
    A          channel amplitudes: (P, C, L) [V] (dc) or (P, C, L, K_b) over the bins ``a_bins`` (cir)
    a_bins     (lo, hi) bins of ``A``'s last axis (cir), else None
    Xq         (P, Q, K) the quadrants' TIA outputs, when asked for [V]
    cur        (P, L, Q) DC photocurrents of the LEDs [A]
    dc         (P, Q) mean quadrant photocurrents (LEDs, ambient, dark) [A]
    =========  ===============================================================
    """

    X: np.ndarray
    time: np.ndarray
    A: np.ndarray
    a_bins: tuple[int, int] | None
    Xq: np.ndarray | None
    cur: np.ndarray
    dc: np.ndarray


def _spectra(plan: Plan, response: ChannelResponse, scene: Scene, idx: np.ndarray, mode: str, combine: np.ndarray,
             amb: float):
    """Spectra (P, C', K) of the records combined by ``combine`` (C', Q), their amplitudes and DC currents."""
    s = plan.s
    n_p, k_len = plan.n_period, plan.wave_spec.shape[-1]
    cur = response.current_a[idx]
    P = len(idx)
    a_bins = None
    if mode == "cir":
        r_l = chan.responsivity(scene)
        # the transfer function is only needed where the signal survives the band-pass
        lo, hi = plan.band if s.bandpass else (0, k_len - 1)
        a_bins = (lo, hi)
        A = chan.cir_amplitudes(response.cir_w[idx], response.cir_bin_s, r_l, combine, s,
                                np.arange(lo, hi + 1) * plan.fs / n_p)
        X = np.zeros((P, combine.shape[0], k_len), complex)
        X[..., lo:hi + 1] = np.einsum("pclk,lk->pck", A, plan.wave_spec[:, lo:hi + 1])
        cur = r_l[:, None] * response.cir_w[idx].sum(-1)          # DC currents of the delay profile
    else:
        A = chan.dc_amplitudes(cur, combine, s)
        X = np.einsum("pcl,lk->pck", A, plan.wave_spec)
    # DC of the record: mean LED currents, ambient, dark (the κ·mean(b) part is already in X[..., 0])
    X[..., 0] += n_p * s.gain_v_per_a * np.einsum("cj,pj->pc", combine, cur.sum(1) + amb + s.dark_current_a)
    if s.bandpass:
        X = band_limited(X, *plan.band)
    return X, A, a_bins, cur


def front_end(plan: Plan, response: ChannelResponse, scene: Scene, idx: np.ndarray, mode: str,
              quadrants: bool = False) -> Front:
    """The noise-free records of poses ``idx`` at the gain of ``plan.s`` (:class:`Front`)."""
    s = plan.s
    Q = response.n_quadrants
    H = combination_matrix(Q)
    amb = chan.ambient_current_a(scene, s, Q)
    X, A, a_bins, cur = _spectra(plan, response, scene, idx, mode, H, amb)
    Xq = _spectra(plan, response, scene, idx, mode, np.eye(Q), amb)[0] if quadrants else None
    time = sfft.irfft(X, n=plan.n_period, axis=-1)
    dc = chan.quadrant_dc_current_a(cur, plan.b.mean(-1), s, amb)
    return Front(X, time, A, a_bins, Xq, cur, dc)


def _band_power(X: np.ndarray, lo: int, hi: int, n: int) -> np.ndarray:
    """AC power of records from their rfft (…, K) on bins lo … hi (1 ≤ lo, hi < n/2) [V²]."""
    return 2.0 / n ** 2 * (np.abs(X[..., lo:hi + 1]) ** 2).sum(-1)


def _mean_square(X: np.ndarray, n: int) -> np.ndarray:
    """Mean square over the record of real records from their rfft (…, n//2 + 1) [V²]."""
    w = np.full(X.shape[-1], 2.0)
    w[0] = 1.0
    if n % 2 == 0:
        w[-1] = 1.0
    return (w * np.abs(X) ** 2).sum(-1) / n ** 2


def snr_inputs(plan: Plan, f: Front, led_peak: np.ndarray) -> SNRInputs:
    """The noise-free powers the SNR definitions refer to (:class:`~qadasim.signal.noise.SNRInputs`)."""
    n_p = plan.n_period
    lo, hi = plan.signal_band
    df = plan.fs / n_p
    wave = plan.wave_spec[:, lo:hi + 1]
    if f.a_bins is None:                                             # dc: A (P, C, L)
        led_power = 2.0 / n_p ** 2 * f.A[:, 0] ** 2 * (np.abs(wave) ** 2).sum(-1)[None]
    else:                                                            # cir: A (P, C, L, K_b)
        a = f.A[:, 0, :, lo - f.a_bins[0]:hi - f.a_bins[0] + 1]
        led_power = 2.0 / n_p ** 2 * (np.abs(a * wave[None]) ** 2).sum(-1)
    fl, fh = plan.full_band
    qp = _band_power(f.Xq, lo, hi, n_p) if f.Xq is not None else np.zeros(f.cur.shape[::2])
    return SNRInputs(sum_power=_band_power(f.X[:, 0], lo, hi, n_p), channel_ms=_mean_square(f.X, n_p),
                     quadrant_power=qp, led_power=led_power, led_peak=led_peak,
                     ref_energy=(np.abs(plan.ref_spec[:, plan.band[0]:plan.band[1] + 1]) ** 2).sum(-1),
                     bandwidth_hz=(hi - lo + 1) * df, full_band_hz=(fh - fl + 1) * df, period_df_hz=df,
                     periods=plan.s.periods)


def noise_psd(plan: Plan, f: Front, led_peak: np.ndarray) -> tuple[np.ndarray | None, bool]:
    """One-sided noise PSD [V²/Hz] on the bins of :func:`noise_record`: (P, C) flat per channel or
    (P, Q) per quadrant (``snr``), (P, Q, K) per quadrant (``physical``), None (``none``); and
    whether it applies to the quadrants (then combined like the signals)."""
    s = plan.s
    if s.noise.mode == "none":
        return None, False
    if s.noise.mode == "snr":
        return snr_psd(s.noise.snr_reference, s.noise.snr_db, snr_inputs(plan, f, led_peak))
    n, (lo, hi), _ = noise_record(plan)
    return quadrant_noise_psd(s, f.dc, plan.freqs(n, lo, hi)), True


def channel_noise_var(plan: Plan, psd: np.ndarray | None, on_quadrants: bool, H: np.ndarray) -> np.ndarray | None:
    """(P, C) noise variance per sample of each acquired channel record [V²] (None without noise)."""
    if psd is None:
        return None
    n, (lo, hi), _ = noise_record(plan)
    df = plan.fs / n
    tot = psd * ((hi - lo + 1) * df) if psd.ndim == 2 else psd.sum(-1) * df     # (P, C or Q)
    return np.einsum("cj,pj->pc", H ** 2, tot) if on_quadrants else tot


@dataclass
class Clean:
    """Noise-free quantities of a chunk of poses (all per one code period)."""

    spec: np.ndarray          # (P, C, K) complex128, band-passed if enabled
    time: np.ndarray          # (P, C, N_p) float64 [V]
    time_lsb: np.ndarray | None  # (P, C, N_p) float32 in each channel's ADC steps (ADC enabled)
    corr: np.ndarray          # (P, C, L, N_p) float64 correlations
    corr_sum32: np.ndarray    # (P, L, N_p) float32
    lag0: np.ndarray          # (P, L) noise-free peak lags [samples]
    amp0: np.ndarray          # (P, L) noise-free decorrelated sum-channel amplitudes [V]
    ref_at_lag0: np.ndarray   # (P, L, N_p) float32: ref_k[(n − τ0_k) mod N_p]
    mai_table: np.ndarray     # (P, L_j, L_k·N_p) float32: ρ_kj(τ − τ0_j), zero for j = k
    signal_power: np.ndarray  # (P,) in-band AC power of V_sum [V²] (the ``sum`` SNR's P_s)
    noise_scale: np.ndarray | None  # (P, C or Q, K_in) std of Re/Im per noise bin [V]
    noise_power: np.ndarray   # (P,) expected noise power of V_sum in the pass band [V²]
    dc_current: np.ndarray    # (P, Q) mean quadrant photocurrent [A]
    noise_psd: np.ndarray | None  # (P, C or Q[, K_in]) one-sided noise PSD [V²/Hz]
    noise_on_quadrants: bool  # noise_psd is per quadrant (combined like the signals)
    peak: np.ndarray          # (P, C) largest |sample| of each noise-free record [V] (gain 1)


def clean_records(plan: Plan, response: ChannelResponse, scene: Scene, idx: np.ndarray, mode: str) -> Clean:
    s = plan.s
    H = combination_matrix(response.n_quadrants)
    P, L = len(idx), plan.n_leds
    n_p = plan.n_period
    need_q = s.noise.mode == "snr" and s.noise.snr_reference == "quadrant"
    f = front_end(plan, response, scene, idx, mode, quadrants=need_q)
    X, time = f.X, f.time
    corr = correlate_spectrum(X, plan.ref_spec, n_p)
    # noise-free lags and amplitudes, and the tables that make the MAI-cancelled PSR a matrix product
    lag0 = np.argmax(corr[:, 0], axis=-1)
    kk = np.arange(L)
    y0 = np.stack([corr[:, c][np.arange(P)[:, None], kk[None, :], lag0] for c in range(H.shape[0])], 1)
    amp0 = decorrelate(y0, lag0, plan.rho, np.ones_like(lag0, bool))[:, 0]
    T = plan.rho_windows[kk[None, :, None], kk[None, None, :], (n_p - lag0)[:, None, :]]   # (P, k, j, N_p)
    T = np.swapaxes(T, 1, 2) * (1.0 - np.eye(L))[None, :, :, None]                          # (P, j, k, N_p)
    ref_lag0 = plan.windows[kk[None, :], n_p - lag0]
    p_sig = _band_power(X[:, 0], *plan.signal_band, n_p)
    psd, on_q = noise_psd(plan, f, amp0 * plan.rho[kk, kk, 0][None])
    scale, p_noise = _noise_scale(plan, psd, on_q, H, P)
    time_lsb = None
    if s.adc.enabled:
        time_lsb = (time / channel_steps(s, H.shape[0])[None, :, None]).astype(adc_dtype(s))
    return Clean(X, time, time_lsb, corr, corr[:, 0].astype(np.float32), lag0, amp0, np.ascontiguousarray(ref_lag0),
                 T.reshape(P, L, L * n_p).astype(np.float32), p_sig, scale, p_noise, f.dc, psd, on_q,
                 np.abs(time).max(-1))


def adc_dtype(s: SignalSettings):
    return np.float32 if s.adc.bits <= 20 else np.float64   # float32 holds integers to 2^24 only


def _noise_scale(plan: Plan, psd: np.ndarray | None, on_quadrants: bool, H: np.ndarray, P: int):
    """Per-pose std of Re/Im of each noise bin of the generated record, and the V_sum noise power in
    the pass band (what the ``sum`` SNR divides by)."""
    if psd is None:
        return None, np.zeros(P)
    # with the ADC the whole record is generated (quantization acts per sample); without it the
    # period average is generated directly: noise of PSD S/periods on N_p samples
    n, (lo, hi), avg = noise_record(plan)
    df = plan.fs / n
    K = hi - lo + 1
    full = psd[..., None] * np.ones(K) if psd.ndim == 2 else psd                       # (P, C|Q, K)
    slo, shi = plan.signal_band_record if n == plan.n_record and plan.s.adc.enabled else plan.signal_band
    m = np.arange(lo, hi + 1)
    inband = (m >= slo) & (m <= shi)
    w = H[0] ** 2 if on_quadrants else np.eye(full.shape[1])[0]
    p_noise = np.einsum("j,pjk->p", w, full[..., inband]) * df
    return bin_scale(full / avg, n, df), p_noise


def noise_record(plan: Plan) -> tuple[int, tuple[int, int], float]:
    """Length, noise bins and averaging factor of the generated noise record."""
    if plan.s.adc.enabled:
        return plan.n_record, plan.noise_band_record, 1.0
    return plan.n_period, plan.noise_band, float(plan.s.periods)
