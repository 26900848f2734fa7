"""The CDMA signal chain: rendered channel → V_sum, V_lr, V_bt under noise → p_x, p_y per LED.

``measure`` runs, for every pose and noise realization, the receiver of the seed paper
(Algorithm 1): periodic LED emission (:mod:`~qadasim.signal.codes`,
:mod:`~qadasim.signal.waveforms`), channel (:mod:`~qadasim.signal.channel`), front end with
band-pass and ADC (:mod:`~qadasim.signal.frontend`), noise (:mod:`~qadasim.signal.noise`),
matched filters and ratio read-out (:mod:`~qadasim.signal.correlate`).

Linearity is used for speed and precision, never as an approximation: the noise-free record of a
pose and its correlations are computed once, in float64; per realization only the noise is drawn
(as pass-band DFT coefficients), taken to time, added, quantized by the ADC, and the *difference*
to the noise-free record is correlated in float32. Its rounding error therefore scales with the
noise, not with the signal, and a noise-free run reproduces the rendered ratios to float64
precision. With ``periods`` > 1 the record is averaged coherently over the periods after the ADC
(the periodic correlation over k periods equals the correlation of the period average).

Seeding: realizations [64 b, 64 b + 64) of pose ``pose_id`` draw from the stream
SeedSequence([seed, pose_id, b]): the numbers do not depend on the batch of poses, the number of
realizations asked for, or the thread count.

==============  ==================================================================
response        :class:`~qadasim.channel.ChannelResponse` (P poses, L LEDs, 4 or 1 quadrants)
scene           :class:`~qadasim.config.Scene` (LED codes, receiver, ``scene.signal`` settings)
realizations    R noise realizations per pose (reuse the one rendered channel)
seed            non-negative noise seed
pose_ids        (P,) non-negative ids for the noise streams (default 0 … P−1); pass global ids
                when rendering in chunks
snr_db          override ``signal.noise.snr_db`` [dB] (implies mode ``snr``)
noise           override ``signal.noise.mode``: ``"snr"``, ``"physical"``, ``"none"``
snr_reference   override ``signal.noise.snr_reference`` (:mod:`~qadasim.signal.noise`)
ratio_rule      override ``signal.ratio_rule``: ``"peak-lag"``, ``"paper-max"``
gain_over       (N, 6) with ``signal.gain_poses = "call"``: the poses the automatic gain covers
                besides the grid [m, rad] (default: the response's); a study passes all of its
                poses, so that its chunks share one gain (:mod:`~qadasim.signal.gain`)
workers         threads (default: the CPUs this process may use)
returns         :class:`Measurement`
==============  ==================================================================
"""
from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.fft as sfft

from ..channel import ChannelResponse
from ..config import Scene, SignalSettings
from ..config.args import count, ids
from ..geometry import as_poses
from .correlate import decorrelate, peak_psr, read_at_lags
from .frontend import CHANNELS, channel_gains, channel_steps, combination_matrix, quantize
from .noise import BLOCK, draw_spectrum, rng_for
from .asbuilt import measure_as_built
from .electronics import band_cost, band_mask
from .gain import GainChoice, prepare
from .records import Clean, Plan, adc_dtype, clean_records, make_plan, noise_record, resolve_settings

__all__ = [
    "REASONS",
    "REASON_CODE",
    "reason_codes",
    "Measurement",
    "Plan",
    "Trace",
    "make_plan",
    "measure",
    "resolve_settings",
    "trace",
]

#: per (pose, realization, LED) reason codes; anything but 0 gives p_x = p_y = NaN
REASONS = {0: "ok", 1: "not_rendered", 2: "undetected", 3: "clipped", 4: "saturated"}
REASON_CODE = {v: k for k, v in REASONS.items()}

_POSE_CHUNK = 16     # poses whose noise-free records are held at once (memory ~ 0.2 MB per pose)


# ============================================================================ one block of realizations
def _to_time(spec_in: np.ndarray, lo: int, n: int) -> np.ndarray:
    """Real records (…, n) from pass-band bins lo … lo+K−1 (…, K) (zeros elsewhere), float32."""
    full = np.zeros(spec_in.shape[:-1] + (n // 2 + 1,), np.complex64)
    full[..., lo:lo + spec_in.shape[-1]] = spec_in
    return sfft.irfft(full, n=n, axis=-1)


def _noise_corr(spec: np.ndarray, ref_conj: np.ndarray, n: int) -> np.ndarray:
    """Circular correlation of spectra (R, K) with every reference, given conj(REF) (L, K) → (R, L, n).

    The references are zero outside the pass band, so the full-length product is exact."""
    return sfft.irfft(spec[:, None, :] * ref_conj, n=n, axis=-1)


def _read(cl: Clean, i: int, plan: Plan, nc, nlrbt, lrbt_scale: float, lag: np.ndarray, C: int) -> np.ndarray:
    """Correlator outputs y (R, C, L) of every channel at the sum channel's lags, float64.

    The noise-free part is read from the float64 correlations; the lr/bt differences are
    correlated at the lags directly (one product with the references at the noise-free lags for
    the realizations whose lags did not move, a gather of shifted references for the others)."""
    L = lag.shape[1]
    kk = np.arange(L)[None, :]
    y = np.empty((lag.shape[0], C, L))
    for ch in range(C):
        y[:, ch] = cl.corr[i, ch][kk, lag]
    if nc is not None:
        y[:, 0] += np.take_along_axis(nc, lag[..., None], -1)[..., 0]
        if C > 1:
            same = (lag == cl.lag0[i]).all(axis=1)
            if same.all():
                y[:, 1:] += np.einsum("rcn,kn->rck", nlrbt, cl.ref_at_lag0[i]) * lrbt_scale
            else:
                y[same, 1:] += np.einsum("rcn,kn->rck", nlrbt[same], cl.ref_at_lag0[i]) * lrbt_scale
                y[~same, 1:] += read_at_lags(nlrbt[~same], plan.windows, lag[~same]) * lrbt_scale
    return y


def _mai(plan: Plan, amp: np.ndarray, lag: np.ndarray) -> np.ndarray:
    """Σ_{j≠k} a_j ρ_kj(τ − τ_j): the other LEDs' part of LED k's correlation (R, L, N_p), float32."""
    L, n_p = plan.n_leds, plan.n_period
    k = np.arange(L)[None, :]
    out = np.zeros((lag.shape[0], L, n_p), np.float32)
    for j in range(L):
        g = plan.rho_windows[k, j, (n_p - lag[:, j:j + 1])]      # (R, L, N_p): ρ_kj(τ − τ_j)
        w = np.where(np.arange(L) == j, 0.0, amp[:, j:j + 1]).astype(np.float32)
        out += w[:, :, None] * g
    return out


def _block(plan: Plan, cl: Clean, i: int, n_real: int, rng: np.random.Generator | None, H: np.ndarray,
           keep: bool = False) -> dict[str, np.ndarray]:
    """Realizations of pose ``i`` of the chunk: noise, ADC, matched filters, ratios.

    The noise-free record's correlations come from ``cl``; here only the difference
    (noisy, quantized record) − (noise-free record) is correlated: ``nc`` (sum channel, all
    lags) and ``nlrbt`` (lr/bt records, read at the peak lags)."""
    s = plan.s
    C, L, n_p = H.shape[0], plan.n_leds, plan.n_period
    M = s.periods
    out: dict[str, np.ndarray] = {}
    rows = n_real if rng is not None else 1
    # ---------------------------------------------------------------- noise spectrum (pass band only)
    zs = None
    n, (lo, hi), _ = noise_record(plan)
    # the noise bins inside the band of the ``sum`` SNR (all of them unless the noise is wide-band)
    slo, shi = plan.signal_band_record if s.adc.enabled else plan.signal_band
    sb = slice(max(slo, lo) - lo, min(shi, hi) - lo + 1)
    if rng is not None:
        zs = draw_spectrum(rng, (n_real, cl.noise_scale.shape[1], hi - lo + 1), cl.noise_scale[i])
        if zs.shape[1] != C:                                   # physical: quadrants → channels
            zs = np.einsum("cj,rjk->rck", H.astype(np.float32), zs)
    # ---------------------------------------------------------------- ADC, or straight to the filters
    nsum = nlrbt = None                                        # difference records, period-averaged
    lrbt_scale = 1.0
    if s.adc.enabled:
        steps = channel_steps(s, C)                            # the record is kept in each channel's ADC steps
        lsb, lrbt_scale = steps[0], steps[-1]
        dt = adc_dtype(s)
        if zs is not None:
            zs *= (1.0 / steps).astype(np.float32)[None, :, None]
        v = _to_time(zs, lo, n).astype(dt, copy=False) if zs is not None else np.zeros((1, C, n), dt)
        if zs is not None:
            p_n = 2.0 / n ** 2 * (np.abs(zs[:, 0, sb]) ** 2).sum(-1) * lsb ** 2
        v4 = v.reshape(rows, C, M, n_p)
        v4 += cl.time_lsb[i][:, None, :]
        out["clipped"] = quantize(v, s.adc.bits)
        if keep:
            out["record_v"] = v.astype(float) * steps[:, None]
        v4 -= cl.time_lsb[i][:, None, :]
        dif = (v4[:, :, 0] if M == 1 else v4.mean(axis=2)).astype(np.float32, copy=False)
        nsum = sfft.rfft(dif[:, 0], axis=-1)
        nsum *= np.float32(lsb)
        nlrbt = dif[:, 1:]
    else:
        out["clipped"] = np.zeros(rows, bool)
        if zs is not None:
            p_n = 2.0 / n ** 2 * (np.abs(zs[:, 0, sb]) ** 2).sum(-1) * M
            nsum = np.zeros((n_real, n_p // 2 + 1), np.complex64)
            nsum[:, lo:hi + 1] = zs[:, 0]
            nlrbt = _to_time(zs[:, 1:], lo, n_p) if C > 1 else np.zeros((n_real, 0, n_p), np.float32)
        if keep:
            out["record_v"] = cl.time[i][None] + (0 if zs is None else _to_time(zs, lo, n_p))
    if zs is not None:
        with np.errstate(divide="ignore", invalid="ignore"):  # no signal at all: NaN dB
            out["snr_db"] = 10 * np.log10(cl.signal_power[i] / p_n)
    # ---------------------------------------------------------------- matched filters
    if nsum is None:
        nc = None
        c = cl.corr_sum32[i][None].copy()
    else:
        nc = _noise_corr(nsum, plan.ref_conj32, n_p)            # (R, L, N_p) [V]
        c = nc + cl.corr_sum32[i]
    lag = np.argmax(c, axis=-1)
    y = _read(cl, i, plan, nc, nlrbt, lrbt_scale, lag, C)
    rho_kk = plan.rho[np.arange(L), np.arange(L), 0]
    if s.mai_cancellation:
        # MAI-cancelled PSR: remove every other LED's reconstructed contribution (amplitudes from
        # a first decorrelation over all LEDs) from LED k's sum-channel correlation, then re-find
        # the peak and measure the sidelobes. The plain PSR of a weak LED is limited by the strong
        # LEDs' cross-correlation (≈ 2 noise-free at the room's edge, under a threshold of 3).
        a1 = decorrelate(y, lag, plan.rho, np.ones_like(lag, bool))[:, 0]
        same = (lag == cl.lag0[i]).all(axis=1)
        moved = None if same.all() else c[~same].copy()
        # lags at their noise-free values (the usual case): the MAI is one matrix product with the
        # table ρ_kj(τ − τ0_j); realizations whose lags moved take the general (gather) path
        # (einsum, not matmul: multithreaded BLAS on this small product only spins against our threads)
        c -= np.einsum("rj,jn->rn", a1.astype(np.float32), cl.mai_table[i]).reshape(rows, L, n_p)
        if moved is not None:
            c[~same] = moved - _mai(plan, a1[~same], lag[~same])
        lag2, _, psr = peak_psr(c, s.samples_per_chip, overwrite=True)
        if (lag2 != lag).any():
            lag = lag2
            y = _read(cl, i, plan, nc, nlrbt, lrbt_scale, lag, C)
    else:
        _, _, psr = peak_psr(c, s.samples_per_chip, overwrite=True)
    detect = psr >= s.detection_psr
    # ---------------------------------------------------------------- ratios
    full = None
    if s.ratio_rule == "paper-max" or keep:
        full = np.broadcast_to(cl.corr[i][None], (rows, C, L, n_p)).copy()
        if nc is not None:
            full[:, 0] += nc
            for ch in range(1, C):
                spec = sfft.rfft(nlrbt[:, ch - 1], axis=-1) * np.float32(lrbt_scale)
                full[:, ch] += _noise_corr(spec, plan.ref_conj32, n_p)
    if s.ratio_rule == "paper-max":
        mx = full.max(axis=-1)                                 # (R, C, L)
        a = mx / rho_kk
        a[:, 0] = y[:, 0] / rho_kk
        with np.errstate(divide="ignore", invalid="ignore"):
            ratios = mx[:, 1:] / mx[:, :1]
    else:
        a = decorrelate(y, lag, plan.rho, detect) if s.mai_cancellation else y / rho_kk
        with np.errstate(divide="ignore", invalid="ignore"):
            ratios = a[:, 1:] / a[:, :1]
    out.update(lag=lag, psr=psr, detect=detect, amplitude=a[:, 0])
    if C == 3:
        out["px"], out["py"] = ratios[:, 0], ratios[:, 1]
    else:
        out["px"] = out["py"] = np.full((rows, L), np.nan)
    if keep:
        out["corr"] = full
    if rows == 1 and n_real > 1:
        out = {k: np.repeat(v, n_real, axis=0) for k, v in out.items()}
    return out


# ============================================================================ result
@dataclass
class Measurement:
    """Output of :func:`measure` for P poses, R realizations, L LEDs.

    ================  =============================================================
    px, py            (P, R, L) ratios [-]; NaN wherever ``reason_code`` ≠ 0
    detected          (P, R, L) PSR ≥ threshold and the LED rendered (status 0)
    psr               (P, R, L) peak-to-sidelobe ratio of the sum channel, the detection statistic:
                      with ``mai_cancellation`` after the other LEDs' reconstructed contributions
                      are removed, else of the plain matched filter [-]
    lag               (P, R, L) peak lag of the sum channel [samples]
    amplitude         (P, R, L) LED's modulation amplitude in V_sum (after MAI removal) [V]
    clipped           (P, R) the ADC clipped somewhere in the record
    saturated         (P, R) a TIA or combining stage left its rails (``signal.hardware.front_end.rail_v``);
                      None on the ideal path
    saturated_parts   (P, R, Q + C) which: the quadrants' TIAs, then the V_sum, V_lr, V_bt stages
    hardware          the receiver as built, as used (JSON-ready; None on the ideal path): profile, coupling,
                      rails, acquisition, the DC restoration's settling time to 1e-3 [s], the fraction of
                      the codes' in-band energy the rejecting pass band removes, flat field applied
    reason_code       (P, R, L) int8, see :data:`REASONS`: 0 ok, 1 not_rendered (render status ≠ 0),
                      2 undetected (PSR below threshold), 3 clipped, 4 saturated (every LED of the record)
    false_alarm       (P, R, L) PSR passed although the LED did not render
    snr_db_measured   (P, R) P_s over the power of the noise actually drawn in V_sum in the pass band:
                      the realized SNR in qadasim's ``sum`` definition, whatever ``snr_reference`` [dB]
    signal_power_v2   (P,) P_s, in-band AC power of the noise-free V_sum [V²]
    noise_power_v2    (P,) expected noise power in V_sum, pass band [V²]
    gain_v_per_a      the TIA gain R_f used [V/A]
    gain              how it was chosen (:class:`~qadasim.signal.gain.GainChoice`), None if fixed
    adc_utilisation   (P,) largest |sample| of the noise-free acquired records (V_sum, and V_lr, V_bt
                      after their difference gain) over FS/2 [-]
    channel_mode      ``"dc"`` or ``"cir"`` (automatic choice, see :mod:`.channel`)
    delay_spread_s    largest RMS delay spread of the CIR [s], None without CIR
    settings          the :class:`SignalSettings` used (overrides applied)
    ================  =============================================================
    """

    px: np.ndarray
    py: np.ndarray
    detected: np.ndarray
    psr: np.ndarray
    lag: np.ndarray
    amplitude: np.ndarray
    clipped: np.ndarray
    reason_code: np.ndarray
    false_alarm: np.ndarray
    snr_db_measured: np.ndarray
    signal_power_v2: np.ndarray
    noise_power_v2: np.ndarray
    channel_mode: str
    delay_spread_s: float | None
    settings: SignalSettings
    pose_ids: np.ndarray
    seed: int
    led_ids: list[str] = field(default_factory=list)
    gain: GainChoice | None = None
    adc_utilisation: np.ndarray | None = None
    saturated: np.ndarray | None = None
    saturated_parts: np.ndarray | None = None
    hardware: dict[str, Any] | None = None

    @property
    def gain_v_per_a(self) -> float:
        return self.settings.gain_v_per_a

    @property
    def quantized(self) -> bool:
        """Whether the ADC's quantization and clipping were applied."""
        return self.settings.adc.enabled

    def front_end_json(self) -> dict[str, Any]:
        """The front end as used: gain, ADC, utilisation and clipping (JSON-ready)."""
        s = self.settings
        u = self.adc_utilisation
        return {"gain": "auto" if self.gain is not None else "fixed", "gain_v_per_a": s.gain_v_per_a,
                "difference_gain": s.difference_gain,
                "gain_choice": None if self.gain is None else self.gain.to_json(),
                "adc": {"enabled": s.adc.enabled, "quantization": "applied" if s.adc.enabled else "off (ideal ADC)",
                        "bits": s.adc.bits, "full_scale_v": s.adc.full_scale_v,
                        "utilisation_max": float(np.max(u)) if u is not None and u.size else None,
                        "utilisation_median": float(np.median(u)) if u is not None and u.size else None,
                        "clipped_rate": float(self.clipped.mean()) if self.clipped.size else 0.0},
                **({} if self.saturated is None else
                   {"saturated_rate": float(self.saturated.mean()) if self.saturated.size else 0.0,
                    "saturated_parts": dict(zip([f"tia_q{j + 1}" for j in range(self.saturated_parts.shape[-1] - 3)]
                                                + list(CHANNELS), map(float, self.saturated_parts.mean((0, 1)))))
                    if self.saturated_parts is not None and self.saturated_parts.shape[-1] > 3 and
                    self.saturated_parts.size else {}}),
                "noise": s.noise.mode,
                "snr_reference": s.noise.snr_reference if s.noise.mode == "snr" else None,
                **({} if self.hardware is None else {"hardware": self.hardware})}

    @property
    def reason(self) -> np.ndarray:
        """(P, R, L) reason names (object array of str)."""
        return np.vectorize(REASONS.get, otypes=[object])(self.reason_code)

    @property
    def ok(self) -> np.ndarray:
        """(P, R, L) True where p_x, p_y are numbers."""
        return self.reason_code == 0

    @property
    def snr_db_target(self) -> float | None:
        return self.settings.noise.snr_db if self.settings.noise.mode == "snr" else None

    @property
    def sample_rate_hz(self) -> float:
        return self.settings.sample_rate_hz

    def summary(self) -> dict[str, Any]:
        """JSON-ready overview: detection rate, reasons, clipping, SNR, channel mode."""
        rc = self.reason_code
        return {"channel_mode": self.channel_mode, "delay_spread_s": self.delay_spread_s,
                "noise": self.settings.noise.mode, "snr_db_target": self.snr_db_target,
                "snr_db_measured_mean": float(np.mean(self.snr_db_measured)) if self.snr_db_measured.size else None,
                "detection_rate": float(self.detected.mean()), "clipped_rate": float(self.clipped.mean()),
                "reasons": {REASONS[k]: int((rc == k).sum()) for k in REASONS},
                "ratio_rule": self.settings.ratio_rule, "mai_cancellation": self.settings.mai_cancellation,
                "front_end": self.front_end_json()}


def _workers(workers: int | None) -> int:
    if workers is not None:
        return count("workers", workers, 1, 1024)
    env = os.environ.get("QADASIM_THREADS")
    if env:
        return max(1, int(env))
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


# ============================================================================ public API

def reason_codes(detect: np.ndarray, clipped, rendered: np.ndarray, saturated=None) -> np.ndarray:
    """Why an LED's ratios of a record are not kept (``REASON_CODE``; 0: kept): ``detect`` (…, L),
    ``clipped`` and ``saturated`` one flag per record (…), ``rendered`` broadcastable to ``detect``.
    A saturated amplifier passes no code, so saturation outranks detection (a PSR on a railed
    record means nothing)."""
    detect, rendered = np.broadcast_arrays(np.asarray(detect, bool), np.asarray(rendered, bool))
    reason = np.zeros(detect.shape, np.int8)
    reason[np.asarray(clipped, bool)[..., None] & detect & rendered] = REASON_CODE["clipped"]
    reason[~detect] = REASON_CODE["undetected"]
    if saturated is not None:
        reason[np.broadcast_to(np.asarray(saturated, bool)[..., None], reason.shape)] = REASON_CODE["saturated"]
    reason[~rendered] = REASON_CODE["not_rendered"]
    return reason

def measure(response: ChannelResponse, scene: Scene, realizations: int = 1, seed: int = 0,
            pose_ids: np.ndarray | None = None, snr_db: float | None = None, noise: str | None = None,
            ratio_rule: str | None = None, workers: int | None = None,
            snr_reference: str | None = None, on_record=None, gain_over=None) -> Measurement:
    """Run the signal chain on every pose of ``response`` (parameters: module docstring).
    ``on_record(p, r0, records)`` receives the acquired records (and runs the chain as built,
    :func:`~qadasim.signal.asbuilt.measure_as_built`, whose receiver decodes them)."""
    R, seed = count("realizations", realizations, 1), count("seed", seed, 0)   # 2.5 must not run 2
    over = None if gain_over is None else as_poses(gain_over)
    s, plan, mode, spread, gain = prepare(response, scene, snr_db, noise, ratio_rule, snr_reference, over)
    P, L = response.n_poses, plan.n_leds
    pose_ids = np.arange(P) if pose_ids is None else ids("pose_ids", pose_ids, P)
    H = combination_matrix(response.n_quadrants)
    if not s.hardware.ideal or on_record is not None:
        return _as_built(plan, response, scene, mode, spread, gain, R, seed, pose_ids, on_record)
    o = {k: np.full((P, R, L), np.nan) for k in ("px", "py", "psr", "amplitude")}
    o["lag"] = np.zeros((P, R, L), np.int64)
    o["detect"] = np.zeros((P, R, L), bool)
    o["clipped"] = np.zeros((P, R), bool)
    o["snr_db"] = np.full((P, R), np.inf)
    p_sig, p_noise, util = np.zeros(P), np.zeros(P), np.zeros(P)
    noisy = s.noise.mode != "none"
    n_blocks = math.ceil(R / BLOCK)

    def run(job) -> None:
        cl, i, p, b = job
        # noisy: fixed blocks of BLOCK realizations, one stream each; noise-free: one deterministic
        # block for all R (rows are computed once and repeated)
        r0, r1 = (b * BLOCK, min(R, (b + 1) * BLOCK)) if noisy else (0, R)
        rng = rng_for(seed, pose_ids[p], b) if noisy else None
        res = _block(plan, cl, i, r1 - r0, rng, H)
        for k in ("px", "py", "psr", "amplitude", "lag", "detect"):
            o[k][p, r0:r1] = res[k]
        o["clipped"][p, r0:r1] = res["clipped"]
        if "snr_db" in res:
            o["snr_db"][p, r0:r1] = res["snr_db"]

    nw = _workers(workers)
    pool = ThreadPoolExecutor(nw) if nw > 1 else None
    pending: list = []
    try:
        for c0 in range(0, P, _POSE_CHUNK):
            idx = np.arange(c0, min(P, c0 + _POSE_CHUNK))
            cl = clean_records(plan, response, scene, idx, mode)   # overlaps the previous chunk's jobs
            p_sig[idx], p_noise[idx] = cl.signal_power, cl.noise_power
            util[idx] = (cl.peak * channel_gains(s, H.shape[0])).max(-1) / (0.5 * s.adc.full_scale_v)
            jobs = [(cl, i, int(p), b) for i, p in enumerate(idx) for b in range(n_blocks if noisy else 1)]
            if pool is None:
                for j in jobs:
                    run(j)
                continue
            for f in pending:           # at most two chunks' noise-free records alive at once
                f.result()
            pending = [pool.submit(run, j) for j in jobs]   # threads write disjoint output slices
        for f in pending:
            f.result()
    finally:
        if pool is not None:
            pool.shutdown()
    rendered = (response.status == 0)[:, None, :]
    detected = o["detect"] & rendered
    reason = reason_codes(o["detect"], o["clipped"], rendered)
    bad = reason != 0
    px = np.where(bad, np.nan, o["px"])
    py = np.where(bad, np.nan, o["py"])
    return Measurement(px=px, py=py, detected=detected, psr=o["psr"], lag=o["lag"],
                       amplitude=o["amplitude"],
                       clipped=o["clipped"], reason_code=reason, false_alarm=o["detect"] & ~rendered,
                       snr_db_measured=o["snr_db"], signal_power_v2=p_sig, noise_power_v2=p_noise,
                       channel_mode=mode, delay_spread_s=spread, settings=s, pose_ids=pose_ids, seed=int(seed),
                       led_ids=list(response.led_ids), gain=gain, adc_utilisation=util)


def _as_built(plan, response, scene, mode, spread, gain, R, seed, pose_ids, on_record=None) -> Measurement:
    """:func:`measure` through the receiver as built (:mod:`.asbuilt`)."""
    s = plan.s
    o = measure_as_built(plan, response, scene, mode, R, seed, pose_ids, on_record)
    hw = s.hardware
    fe = hw.front_end
    info = {"profile": hw.profile, "ideal": hw.ideal, "coupling": fe.coupling, "rail_v": fe.rail_v,
            "acquisition": hw.receiver.acquisition,
            # a first-order high-pass settles to 1e-3 of a step in ln(1000) time constants
            "settling_s": math.log(1e3) / (2 * math.pi * fe.highpass_hz) if fe.coupling == "ac" else None,
            "rejected_code_energy": band_cost(plan.wave_spec, plan.band,
                                              band_mask(s, plan.band, plan.n_period, plan.n_period)),
            "flat_field": hw.receiver.quadrant_gains is not None}
    rendered = (response.status == 0)[:, None, :]
    reason = reason_codes(o["detect"], o["clipped"], rendered, o["saturated"])
    bad = reason != 0
    util = (o["peak"] * channel_gains(s, o["peak"].shape[1])).max(-1) / (0.5 * s.adc.full_scale_v)
    return Measurement(px=np.where(bad, np.nan, o["px"]), py=np.where(bad, np.nan, o["py"]),
                       detected=o["detect"] & rendered & ~o["saturated"][..., None], psr=o["psr"], lag=o["lag"],
                       amplitude=o["amplitude"], clipped=o["clipped"], reason_code=reason,
                       false_alarm=o["detect"] & ~rendered, snr_db_measured=o["snr_db"],
                       signal_power_v2=o["signal_power"], noise_power_v2=o["noise_power"], channel_mode=mode,
                       delay_spread_s=spread, settings=s, pose_ids=pose_ids, seed=int(seed),
                       led_ids=list(response.led_ids), gain=gain, adc_utilisation=util, saturated=o["saturated"],
                       saturated_parts=o["saturated_parts"], hardware=info)


# ============================================================================ debug trace
@dataclass
class Trace:
    """One realization's time signals and correlations (for :func:`qadasim.plots.signal.plot_acquisition`).

    ============  ==============================================================
    t_s           (N,) sample times of the record [s]
    record_v      (C, N) ADC output (or the noisy record without ADC): V_sum, V_lr, V_bt [V]
    clean_v       (C, N) noise-free band-passed record [V]
    lag_s         (N_p,) correlation lags [s]
    corr          (C, L, N_p) correlations of the period-averaged record with each reference
    lag           (L,) peak lags [samples]; psr (L,); px, py (L,); detected (L,)
    channels      channel names; led_ids LED ids
    ============  ==============================================================
    """

    t_s: np.ndarray
    record_v: np.ndarray
    clean_v: np.ndarray
    lag_s: np.ndarray
    corr: np.ndarray
    lag: np.ndarray
    psr: np.ndarray
    px: np.ndarray
    py: np.ndarray
    detected: np.ndarray
    clipped: bool
    channels: tuple[str, ...]
    led_ids: list[str]
    settings: SignalSettings
    channel_mode: str
    snr_db_measured: float


def trace(response: ChannelResponse, scene: Scene, pose: int = 0, realization: int = 0, seed: int = 0,
          pose_id: int | None = None, snr_db: float | None = None, noise: str | None = None,
          ratio_rule: str | None = None, snr_reference: str | None = None, gain_over=None) -> Trace:
    """Realization ``realization`` of pose ``pose`` with its time signals: the same numbers as
    :func:`measure` gives for that pose id, seed and realization (and ``gain_over``)."""
    over = None if gain_over is None else as_poses(gain_over)
    s, plan, mode, _, _ = prepare(response, scene, snr_db, noise, ratio_rule, snr_reference, over)
    H = combination_matrix(response.n_quadrants)
    pid = pose if pose_id is None else int(pose_id)
    cl = clean_records(plan, response, scene, np.array([pose]), mode)
    b, j = divmod(int(realization), BLOCK)
    noisy = s.noise.mode != "none"
    res = _block(plan, cl, 0, j + 1, rng_for(seed, pid, b) if noisy else None, H, keep=True)
    pick = lambda k: res[k][min(j, res[k].shape[0] - 1)]
    rendered = response.status[pose] == 0
    det = pick("detect") & rendered
    ch = CHANNELS[:H.shape[0]]
    bad = reason_codes(pick("detect"), pick("clipped"), rendered) != 0        # as measure: clipped too
    px = np.where(bad, np.nan, pick("px"))
    py = np.where(bad, np.nan, pick("py"))
    rec = np.asarray(pick("record_v"), float)
    n = rec.shape[-1]       # the whole record with the ADC, else one (averaged) period
    return Trace(t_s=np.arange(n) / plan.fs, record_v=rec,
                 clean_v=np.tile(cl.time[0], (1, n // plan.n_period)), lag_s=np.arange(plan.n_period) / plan.fs,
                 corr=pick("corr"), lag=pick("lag"), psr=pick("psr"), px=px, py=py, detected=det,
                 clipped=bool(pick("clipped")), channels=ch, led_ids=list(response.led_ids), settings=s,
                 channel_mode=mode, snr_db_measured=float(pick("snr_db")) if "snr_db" in res else math.inf)
