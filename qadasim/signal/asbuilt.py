"""The signal chain through the receiver as built (``signal.hardware`` not ideal).

Per pose and block of realizations: the drawn timing and interference (:class:`~qadasim.signal.synth.Draws`),
the noise-free records of the LEDs and lines through this receiver's parts
(:func:`~qadasim.signal.synth.records`), the same noise as the ideal chain draws (its stream, its
spectrum and level: the SNR stays referred to the ideal front end's signal), the ADC's extra noise
below its nominal bits (``enob``), quantization and clipping, the saturation check against the
rails, and the receiver (:func:`~qadasim.signal.receiver.receive`). Unlike the ideal chain the whole
record is built per realization: a clock offset or an interference line is not periodic in the
record, so nothing is shared between realizations but the plan.

Draws: the noise of realizations [64 b, 64 b + 64) of pose ``pose_id`` comes from the ideal chain's
stream SeedSequence([seed, pose_id, b]) (so an effect is compared on the same noise), the timing,
interference phases and ENOB noise from SeedSequence([seed, pose_id, b, 0x4857]).
"""
from __future__ import annotations

import math

import numpy as np
import scipy.fft as sfft

from ..channel import ChannelResponse
from ..config import Scene, SignalSettings
from . import channel as chan
from .electronics import draw_unit, tia_dc_v
from .frontend import channel_gains, channel_steps, combination_matrix, quantize
from .noise import BLOCK, draw_spectrum, rng_for
from .receiver import receive
from .records import Plan, clean_records, make_plan, noise_record
from .synth import Draws, records

__all__ = ["measure_as_built", "HW_STREAM"]

#: the fourth word of the hardware draws' seed sequence ("HW")
HW_STREAM = 0x4857
#: poses whose noise levels are computed together (the ideal chain's chunk)
_POSE_CHUNK = 16


def _draws(s: SignalSettings, rng: np.random.Generator, R: int, L: int, n_tones: int) -> Draws:
    t = s.hardware.timing
    spc = s.samples_per_chip
    n_p = s.code.length * spc
    if t.offset_chips is not None:
        if len(t.offset_chips) != L:
            raise ValueError(f"signal.hardware.timing.offset_chips: {len(t.offset_chips)} offsets for {L} LEDs")
        tau = np.broadcast_to(np.asarray(t.offset_chips, float) * spc, (R, L)).copy()
    elif t.offsets == "random":
        tau = rng.uniform(0.0, n_p, (R, L))
    else:
        tau = np.zeros((R, L))
    if t.jitter_s > 0:
        tau += rng.normal(0.0, t.jitter_s * s.sample_rate_hz, (R, L))
    eps = rng.uniform(-1.0, 1.0, (R, L)) * t.clock_ppm * 1e-6 if t.clock_ppm > 0 else np.zeros((R, L))
    return Draws(tau=tau, eps=eps, phase=rng.uniform(0.0, 2 * np.pi, (R, n_tones)))


def measure_as_built(plan: Plan, response: ChannelResponse, scene: Scene, mode: str, R: int, seed: int,
                     pose_ids: np.ndarray, on_record=None) -> dict[str, np.ndarray]:
    """(P, R, L) ``px``, ``py``, ``psr``, ``amplitude``, ``lag``, ``detect``; (P, R) ``clipped``,
    ``saturated``, ``snr_db``; (P,) ``signal_power``, ``noise_power``, ``peak`` (gain 1, (P, C));
    (P, R, Q + C) ``saturated_parts`` (TIAs, then stages).

    ``on_record(p, r0, records)``, if given, receives each block's acquired records (R_b, C, N) [V,
    referred to the nominal stage gains; ADC codes × :func:`~qadasim.signal.frontend.channel_steps`
    with the ADC], exactly what the receiver processes."""
    s = plan.s
    r_l = chan.responsivity(scene)
    P, L = response.n_poses, plan.n_leds
    Q = response.n_quadrants
    H = combination_matrix(Q)
    C = H.shape[0]
    # noise on the whole record, whatever the ADC setting: the records are not periodic
    s_n = s if s.adc.enabled else s.model_copy(update={"adc": s.adc.model_copy(update={"enabled": True})})
    plan_n = make_plan(s_n, plan.codes)
    n, (lo, hi), _ = noise_record(plan_n)
    slo, shi = plan_n.signal_band_record
    sb = slice(max(slo, lo) - lo, min(shi, hi) - lo + 1)
    unit = draw_unit(s, Q)
    amb = chan.ambient_current_a(scene, s, Q)
    tones = s.hardware.interference.tones
    rail = s.hardware.front_end.rail_v
    gains = channel_gains(s, C)
    steps = channel_steps(s, C)
    enob = s.hardware.converter.enob
    o = {k: np.full((P, R, L), np.nan) for k in ("px", "py", "psr", "amplitude")}
    o["lag"] = np.zeros((P, R, L), np.int64)
    o["detect"] = np.zeros((P, R, L), bool)
    for k in ("clipped", "saturated"):
        o[k] = np.zeros((P, R), bool)
    o["saturated_parts"] = np.zeros((P, R, Q + C), bool)
    o["snr_db"] = np.full((P, R), np.inf)
    o["signal_power"], o["noise_power"], o["peak"] = np.zeros(P), np.zeros(P), np.zeros((P, C))
    noisy = s.noise.mode != "none"
    cl = None
    for p in range(P):
        i = p % _POSE_CHUNK
        if i == 0:             # the noise levels of a chunk of poses at once, as the ideal chain does
            cl = clean_records(plan_n, response, scene, np.arange(p, min(P, p + _POSE_CHUNK)), mode)
        o["signal_power"][p], o["noise_power"][p] = cl.signal_power[i], cl.noise_power[i]
        o["peak"][p] = cl.peak[i]
        dc_v = tia_dc_v(s, unit, cl.dc_current[i])                    # (Q,)
        for b in range(math.ceil(R / BLOCK)):
            r0, r1 = b * BLOCK, min(R, (b + 1) * BLOCK)
            nr = r1 - r0
            hw_rng = np.random.default_rng(np.random.SeedSequence([seed, int(pose_ids[p]), b, HW_STREAM]))
            d = _draws(s, hw_rng, nr, L, len(tones))
            cir = (response.cir_w[p], response.cir_bin_s, r_l) if mode == "cir" else None
            cur = r_l[:, None] * response.cir_w[p].sum(-1) if mode == "cir" else response.current_a[p]
            rec = records(s, unit, plan.wave_spec, cur, amb, tones, d, H, plan.band, plan.n_period, n, cir)
            quad, v = rec[:, :Q], rec[:, Q:]
            if noisy:
                zs = draw_spectrum(rng_for(seed, pose_ids[p], b), (nr, cl.noise_scale.shape[1], hi - lo + 1),
                                   cl.noise_scale[i]).astype(complex)
                if zs.shape[1] != C:
                    zs = np.einsum("cj,rjk->rck", H, zs)
                full = np.zeros((nr, C, n // 2 + 1), complex)
                full[..., lo:hi + 1] = zs
                v = v + sfft.irfft(full, n=n, axis=-1)
                p_n = 2.0 / n ** 2 * (np.abs(zs[:, 0, sb]) ** 2).sum(-1)
                with np.errstate(divide="ignore", invalid="ignore"):
                    o["snr_db"][p, r0:r1] = 10 * np.log10(cl.signal_power[i] / p_n)
            if s.adc.enabled and enob is not None and enob < s.adc.bits:
                extra = np.sqrt((2.0 ** (-2 * enob) - 2.0 ** (-2 * s.adc.bits)) / 12.0) * s.adc.full_scale_v
                v = v + hw_rng.normal(0.0, 1.0, v.shape) * (extra / gains)[None, :, None]
            if rail is not None:
                tia = np.abs(dc_v[None, :, None] + quad).max(-1) > rail            # (R, Q)
                stage = np.abs(v * gains[None, :, None]).max(-1) > rail            # (R, C)
                o["saturated"][p, r0:r1] = tia.any(-1) | stage.any(-1)
                o["saturated_parts"][p, r0:r1] = np.concatenate([tia, stage], -1)
            if s.adc.enabled:
                q = v / steps[None, :, None]
                o["clipped"][p, r0:r1] = quantize(q, s.adc.bits)
                v = q * steps[None, :, None]
            if on_record is not None:
                on_record(p, r0, v)
            res = receive(s, v, plan.wave_spec, plan.band, plan.n_period)
            for k in ("px", "py", "psr", "amplitude", "lag"):
                o[k][p, r0:r1] = res[k]
            o["detect"][p, r0:r1] = res["detect"]
    return o
