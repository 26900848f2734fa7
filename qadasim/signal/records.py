"""Everything a signal-chain run fixes before drawing noise: settings, the plan and the
noise-free records of a chunk of poses.

:func:`prepare` resolves the settings (with a call's overrides), the :class:`Plan` (codes,
waveforms, references, pass band, correlation tables; cached) and the channel mode.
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

from ..channel import ChannelResponse
from ..config import Scene, SignalSettings
from . import channel as chan
from .codes import bipolar, code_set
from .correlate import band_limited, correlate_spectrum, correlation_table, decorrelate, lag_windows
from .frontend import adc_step_v, combination_matrix, passband
from .noise import bin_scale, quadrant_noise_psd, snr_noise_psd
from .waveforms import modulation_waveforms

__all__ = ["Plan", "Clean", "make_plan", "resolve_settings", "prepare", "clean_records", "adc_dtype",
           "noise_record"]


# ============================================================================ settings
def resolve_settings(scene: Scene, snr_db: float | None = None, noise: str | None = None,
                     ratio_rule: str | None = None) -> SignalSettings:
    """The scene's signal settings with the call's overrides applied (validated)."""
    s = scene.signal
    upd_noise: dict[str, Any] = {}
    if snr_db is not None:
        upd_noise.update(snr_db=float(snr_db), mode="snr")
    if noise is not None:
        upd_noise["mode"] = noise
    d = s.model_dump()
    d["noise"].update(upd_noise)
    if ratio_rule is not None:
        d["ratio_rule"] = ratio_rule
    return SignalSettings.model_validate(d)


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
    noise_band*    bins that receive noise (pass band, or all but DC without band-pass)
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
    ref_t32: np.ndarray
    windows: np.ndarray
    band: tuple[int, int]
    band_record: tuple[int, int]
    noise_band: tuple[int, int]
    noise_band_record: tuple[int, int]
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
    wave_spec = sfft.rfft(b, axis=-1)
    ref_spec = band_limited(wave_spec, *band)
    ref_t = sfft.irfft(ref_spec, n=n_p, axis=-1)
    ref32 = ref_t.astype(np.float32)
    rho = correlation_table(wave_spec, ref_spec, n_p)
    plan = Plan(s=s, codes=tuple(codes), n_period=n_p, n_record=n, b=b, wave_spec=wave_spec,
                ref_spec=ref_spec, ref_t32=ref32,
                windows=lag_windows(ref32), band=band, band_record=band_rec,
                noise_band=band if s.bandpass else full, noise_band_record=band_rec if s.bandpass else full_rec,
                rho=rho, rho_windows=lag_windows(rho.astype(np.float32)),
                ref_conj32=np.conj(ref_spec).astype(np.complex64))
    for a in (plan.b, plan.wave_spec, plan.ref_spec, plan.ref_conj32, plan.ref_t32, plan.rho):
        a.setflags(write=False)
    return plan


# ============================================================================ noise-free records
@dataclass
class Clean:
    """Noise-free quantities of a chunk of poses (all per one code period)."""

    spec: np.ndarray          # (P, C, K) complex128, band-passed if enabled
    time: np.ndarray          # (P, C, N_p) float64 [V]
    time_lsb: np.ndarray | None  # (P, C, N_p) float32 in ADC steps (ADC enabled)
    corr: np.ndarray          # (P, C, L, N_p) float64 correlations
    corr_sum32: np.ndarray    # (P, L, N_p) float32
    lag0: np.ndarray          # (P, L) noise-free peak lags [samples]
    amp0: np.ndarray          # (P, L) noise-free decorrelated sum-channel amplitudes [V]
    ref_at_lag0: np.ndarray   # (P, L, N_p) float32: ref_k[(n − τ0_k) mod N_p]
    mai_table: np.ndarray     # (P, L_j, L_k·N_p) float32: ρ_kj(τ − τ0_j), zero for j = k
    signal_power: np.ndarray  # (P,) in-band AC power of V_sum [V²]
    noise_scale: np.ndarray | None  # (P, C or Q, K_in) std of Re/Im per noise bin [V or ADC steps]
    noise_power: np.ndarray   # (P,) expected noise power in V_sum of the record [V²]
    dc_current: np.ndarray    # (P, Q) mean quadrant photocurrent [A]


def clean_records(plan: Plan, response: ChannelResponse, scene: Scene, idx: np.ndarray, mode: str) -> Clean:
    s = plan.s
    Q = response.n_quadrants
    H = combination_matrix(Q)
    P, L = len(idx), plan.n_leds
    n_p, k_len = plan.n_period, plan.wave_spec.shape[-1]
    cur = response.current_a[idx]
    amb = chan.ambient_current_a(scene, s, Q)
    if mode == "cir":
        r_l = chan.responsivity(scene)
        # the transfer function is only needed where the signal survives the band-pass
        lo, hi = plan.band if s.bandpass else (0, k_len - 1)
        A = chan.cir_amplitudes(response.cir_w[idx], response.cir_bin_s, r_l, H, s,
                                np.arange(lo, hi + 1) * plan.fs / n_p)
        X = np.zeros((P, H.shape[0], k_len), complex)
        X[..., lo:hi + 1] = np.einsum("pclk,lk->pck", A, plan.wave_spec[:, lo:hi + 1])
        cur = r_l * response.cir_w[idx].sum(-1)            # DC currents of the delay profile
    else:
        A = chan.dc_amplitudes(cur, H, s)
        X = np.einsum("pcl,lk->pck", A, plan.wave_spec)
    # DC of the record: mean LED currents, ambient, dark (the κ·mean(b) part is already in X[..., 0])
    X[..., 0] += n_p * s.gain_v_per_a * np.einsum("cj,pj->pc", H, cur.sum(1) + amb + s.dark_current_a)
    if s.bandpass:
        X = band_limited(X, *plan.band)
    time = sfft.irfft(X, n=n_p, axis=-1)
    corr = correlate_spectrum(X, plan.ref_spec, n_p)
    # noise-free lags and amplitudes, and the tables that make the MAI-cancelled PSR a matrix product
    lag0 = np.argmax(corr[:, 0], axis=-1)
    kk = np.arange(L)
    y0 = np.stack([corr[:, c][np.arange(P)[:, None], kk[None, :], lag0] for c in range(H.shape[0])], 1)
    amp0 = decorrelate(y0, lag0, plan.rho, np.ones_like(lag0, bool))[:, 0]
    T = plan.rho_windows[kk[None, :, None], kk[None, None, :], (n_p - lag0)[:, None, :]]   # (P, k, j, N_p)
    T = np.swapaxes(T, 1, 2) * (1.0 - np.eye(L))[None, :, :, None]                          # (P, j, k, N_p)
    ref_lag0 = plan.windows[kk[None, :], n_p - lag0]
    lo, hi = plan.noise_band
    p_sig = 2.0 / n_p ** 2 * (np.abs(X[:, 0, lo:hi + 1]) ** 2).sum(-1)
    dc = chan.quadrant_dc_current_a(cur, plan.b.mean(-1), s, amb)
    scale, p_noise = _noise_scale(plan, mode_noise=s.noise.mode, p_sig=p_sig, dc=dc, H=H)
    time_lsb = None
    if s.adc.enabled:
        lsb = adc_step_v(s)
        time_lsb = (time / lsb).astype(adc_dtype(s))
        if scale is not None:
            scale = scale / lsb
    return Clean(X, time, time_lsb, corr, corr[:, 0].astype(np.float32), lag0, amp0, np.ascontiguousarray(ref_lag0),
                  T.reshape(P, L, L * n_p).astype(np.float32), p_sig, scale, p_noise, dc)


def adc_dtype(s: SignalSettings):
    return np.float32 if s.adc.bits <= 20 else np.float64   # float32 holds integers to 2^24 only


def _noise_scale(plan: Plan, mode_noise: str, p_sig: np.ndarray, dc: np.ndarray, H: np.ndarray):
    """Per-pose std of Re/Im of each noise bin of the generated record, and the V_sum noise power."""
    s = plan.s
    if mode_noise == "none":
        return None, np.zeros_like(p_sig)
    # with the ADC the whole record is generated (quantization acts per sample); without it the
    # period average is generated directly: band-limited noise of PSD S/periods on N_p samples
    n, (lo, hi), avg = noise_record(plan)
    df = plan.fs / n
    if mode_noise == "snr":
        psd = snr_noise_psd(p_sig, s.noise.snr_db, (hi - lo + 1) * df)      # (P,)
        scale = bin_scale(psd / avg, n, df)[:, None, None] * np.ones((1, H.shape[0], hi - lo + 1))
        return scale, psd * (hi - lo + 1) * df
    psd = quadrant_noise_psd(s, dc, plan.freqs(n, lo, hi))                  # (P, Q, K_in)
    p_noise = (np.einsum("j,pjk->p", H[0] ** 2, psd)) * df
    return bin_scale(psd / avg, n, df), p_noise


def noise_record(plan: Plan) -> tuple[int, tuple[int, int], float]:
    """Length, noise bins and averaging factor of the generated noise record."""
    if plan.s.adc.enabled:
        return plan.n_record, plan.noise_band_record, 1.0
    return plan.n_period, plan.noise_band, float(plan.s.periods)



def prepare(response: ChannelResponse, scene: Scene, snr_db, noise, ratio_rule):
    s = resolve_settings(scene, snr_db, noise, ratio_rule)
    if len(scene.leds) != len(response.led_ids):
        raise ValueError(f"response has {len(response.led_ids)} LEDs, the scene {len(scene.leds)}")
    plan = make_plan(s, tuple(int(l.code) for l in scene.leds))
    mode, spread = chan.choose_mode(response, s)
    return s, plan, mode, spread
