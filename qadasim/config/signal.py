"""Validated signal-chain settings (the ``[signal]`` table of a scene file).

Keys carry their unit in the name (``chip_rate_hz``, ``gain_v_per_a``); the signal chain reads
the SI values straight from these fields (``diode_capacitance_pf`` is the one non-SI key, in pF).

=========================  ==============================================================
code.family                ``"kasami"`` (small set, n even: 63/255/1023) or ``"gold"``
                           (n odd or n ≡ 2 mod 4: 31/63/127/511/1023)
code.length                code length 2^n − 1 [chips]
modulation                 ``"bpsk"`` (chips on a sine carrier) or ``"baseband"``
chip_rate_hz               chip rate R_c [Hz]
cycles_per_chip            carrier cycles per chip (BPSK), f_c = cycles · R_c [Hz]; ≤ 64
samples_per_chip           ADC samples per chip, f_s = samples · R_c [Hz]; ≤ 256
periods                    code periods acquired synchronously, averaged coherently [-]; ≤ 64
modulation_depth           κ in P̄ (1 + κ b(t)), 0 < κ ≤ 1 keeps the intensity ≥ 0 [-]
dark_current_a             dark current per quadrant [A]
gain                       ``"auto"``: the TIA gain R_f is chosen from the scene so that the acquired
                           signals fill ``gain_fill`` of the ADC's half range (:mod:`qadasim.signal.gain`);
                           ``"fixed"``: R_f = ``gain_v_per_a``
gain_v_per_a               transimpedance R_f of each quadrant's TIA with ``gain = "fixed"`` [V/A] (= [Ω])
difference_gain            gain of the V_lr and V_bt stages relative to V_sum's with ``gain = "fixed"``
                           [-]; ``"auto"`` chooses it so that V_lr and V_bt fill the ADC as V_sum does
gain_fill                  with ``gain = "auto"``: the fraction of the ADC's half range FS/2 reached by the
                           largest noise-free sample plus 4σ of noise, over the poses ``gain_poses`` says [-]
gain_poses                 with ``gain = "auto"``: the poses R_f is sized over. ``"grid"`` (the default,
                           which keeps every earlier result): the scene's ``[grid]``; ``"call"``: the grid
                           and every pose of the call (a study: of the whole study) that the grid does not
                           stand for — at another height, tilted, or outside the grid's rectangle
bandpass                   apply the band-pass (else only the matched filter's reference is
                           band-limited and DC reaches the ADC)
bandpass_low_hz/high_hz    pass band [Hz]; None = automatic: BPSK main lobe
                           [f_c − R_c, f_c + R_c], baseband (0, R_c]; DC always stopped,
                           the upper edge kept below f_s/2
channel                    ``"auto"`` | ``"dc"`` | ``"cir"``: use the DC gain or the impulse
                           response; auto picks ``cir`` when the RMS delay spread of a
                           quadrant's CIR exceeds ``cir_spread_chips`` chips
cir_spread_chips           threshold of the automatic choice [chips]
adc.bits / full_scale_v    ADC resolution [bit] and input span [V]; bipolar input range
                           [−FS/2, +FS/2) (AC-coupled after the band-pass, mid-scale bias)
adc.enabled                quantize and clip (False: ideal, infinitely fine converter)
noise.mode                 ``"snr"`` (target SNR), ``"physical"`` or ``"none"``
noise.snr_db               target SNR [dB]
noise.snr_reference        what the target SNR is measured on (:mod:`qadasim.signal.noise`): ``"sum"``
                           (qadasim's definition), ``"measured"`` (each acquired signal, MATLAB
                           ``awgn(x, snr, 'measured')``), ``"quadrant"`` (each quadrant before the sums),
                           ``"led"`` (one LED's part of V_sum), ``"matched"`` (the matched-filter output),
                           or ``"paper"``, the preset :data:`PAPER_SNR_REFERENCE` (resolved when a call runs)
noise.ambient_w_m2         ambient irradiance on the aperture plane [W/m²]
noise.ambient_spectrum     the ambient's spectrum (:mod:`.spectrum`: gaussian with peak_nm, flat or table),
                           used with a diode ``responsivity_curve`` only; default flat 400–1100 nm
noise.temperature_k        TIA feedback-resistor temperature [K], 1 … 1000 K
noise.amp_current_noise_a_rthz  op-amp input current noise density [A/√Hz]
noise.amp_voltage_noise_v_rthz  op-amp input voltage noise density [V/√Hz]
noise.diode_capacitance_pf      quadrant capacitance at the TIA input [pF] (e_n noise gain)
ratio_rule                 ``"peak-lag"`` (signed, read at the sum channel's peak) or
                           ``"paper-max"`` (max(r)/max(s), eqs. 1–2 literally)
mai_cancellation           remove the multiple-access interference: detection on the PSR after
                           the other LEDs' reconstructed contributions are subtracted, and
                           (peak-lag) ratios from the L×L decorrelator (exact noise-free)
detection_psr              detection threshold on the peak-to-sidelobe ratio [-]
hardware                   the receiver as built: rails, DC coupling, tolerances, converter,
                           interference, timing, acquisition (:mod:`.hardware`; ``profile =
                           "ideal"`` by default, which changes nothing)
=========================  ==============================================================

Every number must be finite, counts are integers and flags booleans (:mod:`.types`).
"""
from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from .hardware import Hardware
from .spectrum import NM_RANGE, FlatSpectrum, GaussianSpectrum, Spectrum
from .types import Count, Finite, Flag, SnrDb


#: upper bounds of the record length (a record has length · samples_per_chip · periods samples per
#: channel; the bounds keep one period under 2^18 samples and the record under 2^24)
MAX_SAMPLES_PER_CHIP = 256
MAX_CYCLES_PER_CHIP = 64
MAX_PERIODS = 64


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, defer_build=True)


class CodeSettings(_Strict):
    family: Literal["kasami", "gold"] = "kasami"
    length: Literal[31, 63, 127, 255, 511, 1023] = 255

    @model_validator(mode="after")
    def _check(self) -> CodeSettings:
        n = (self.length + 1).bit_length() - 1
        if self.family == "kasami" and n % 2:
            raise ValueError(f"length: the Kasami small set needs 2^n − 1 with n even (63, 255, 1023), "
                             f"got {self.length}")
        if self.family == "gold" and n % 4 == 0:
            raise ValueError(f"length: Gold preferred pairs do not exist for n ≡ 0 mod 4 "
                             f"(length {self.length}); use 31, 63, 127, 511 or 1023")
        return self

    @property
    def size(self) -> int:
        """Codes in the set (valid ``leds[i].code`` are 0 … size − 1): Kasami small set 2^{n/2},
        Gold N + 2 (:mod:`qadasim.signal.codes`)."""
        n = (self.length + 1).bit_length() - 1
        return 1 << (n // 2) if self.family == "kasami" else self.length + 2


class ADCSettings(_Strict):
    bits: Count = Field(12, ge=1, le=32)
    full_scale_v: Finite = Field(3.3, gt=0)
    enabled: Flag = True


#: what an SNR is measured on (definitions: :mod:`qadasim.signal.noise`)
SNR_REFERENCES = ("sum", "measured", "quadrant", "led", "matched")

#: the ``paper`` preset: the literal reading of the seed paper's "Gaussian noise has been added in the
#: received signal in order to have a SNR of 10 dB" (MATLAB awgn 'measured' on each received signal),
#: chosen from its text. No reading reproduces the paper's error levels (docs/findings.md, §7).
PAPER_SNR_REFERENCE = "measured"


#: plausible TIA feedback-resistor temperature [K]: below 1 K (cryogenic) and above 1000 K (solder
#: melts near 460 K, silicon stops being a semiconductor long before 1000 K) no front end of this
#: kind works, so such a value is a unit slip (°C, mK), not a design
TEMPERATURE_K = (1.0, 1000.0)


class NoiseSettings(_Strict):
    mode: Literal["snr", "physical", "none"] = "snr"
    snr_db: SnrDb = 10.0
    snr_reference: Literal[(*SNR_REFERENCES, "paper")] = "sum"
    ambient_w_m2: Finite = Field(0.0, ge=0)
    ambient_spectrum: Spectrum = Field(FlatSpectrum(), description="the ambient's spectrum, used with a diode "
                                       "responsivity_curve only (without one the ambient gets responsivity_a_per_w): "
                                       "type = 'flat' (default 400–1100 nm: silicon's whole band, no lamp's or the "
                                       "sun's in particular), 'gaussian' (with peak_nm) or 'table'")
    temperature_k: Finite = Field(300.0, ge=TEMPERATURE_K[0], le=TEMPERATURE_K[1],
                                  description="TIA feedback-resistor temperature [K]; 1 … 1000 K: below 1 K no "
                                  "room-temperature front end works, above 1000 K its solder and silicon have failed")
    amp_current_noise_a_rthz: Finite = Field(1e-14, ge=0)
    amp_voltage_noise_v_rthz: Finite = Field(5e-9, ge=0)
    diode_capacitance_pf: Finite = Field(0.0, ge=0)

    @field_validator("ambient_spectrum")
    @classmethod
    def _ambient_line(cls, v):
        if isinstance(v, GaussianSpectrum):
            if v.peak_nm is None:
                raise ValueError("peak_nm: required for a Gaussian ambient spectrum")
            lo, hi = v.support()
            if lo < NM_RANGE[0] or hi > NM_RANGE[1]:
                raise ValueError(f"fwhm_nm: the line {v.peak_nm:g} ± 3·{v.fwhm_nm:g} nm spans {lo:g}–{hi:g} nm, "
                                 f"beyond {NM_RANGE[0]:g}–{NM_RANGE[1]:g} nm")
        return v

    @field_validator("temperature_k", mode="before")
    @classmethod
    def _plausible_temperature(cls, v):
        lo, hi = TEMPERATURE_K
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and not lo <= v <= hi:
            raise ValueError(f"{v:g} K is outside the plausible {lo:g} … {hi:g} K (no front end works below 1 K, "
                             "and its solder and silicon fail long before 1000 K: a unit slip, °C or mK?)")
        return v


class SignalSettings(_Strict):
    """Signal chain: codes, waveforms, front end, noise and matched filters (table above)."""

    code: CodeSettings = CodeSettings()
    modulation: Literal["bpsk", "baseband"] = "bpsk"
    chip_rate_hz: Finite = Field(12.5e3, gt=0)
    cycles_per_chip: Count = Field(1, ge=1, le=MAX_CYCLES_PER_CHIP)
    samples_per_chip: Count = Field(8, ge=1, le=MAX_SAMPLES_PER_CHIP)
    periods: Count = Field(1, ge=1, le=MAX_PERIODS)
    modulation_depth: Finite = Field(1.0, gt=0, le=1)
    dark_current_a: Finite = Field(1e-9, ge=0)
    gain: Literal["auto", "fixed"] = "auto"
    gain_v_per_a: Finite = Field(1e6, gt=0)
    difference_gain: Finite = Field(1.0, gt=0)
    gain_fill: Finite = Field(0.8, gt=0, le=1)
    gain_poses: Literal["grid", "call"] = "grid"
    bandpass: Flag = True
    bandpass_low_hz: Finite | None = Field(None, ge=0)
    bandpass_high_hz: Finite | None = Field(None, gt=0)
    channel: Literal["auto", "dc", "cir"] = "auto"
    cir_spread_chips: Finite = Field(1e-3, gt=0)
    adc: ADCSettings = ADCSettings()
    noise: NoiseSettings = NoiseSettings()
    ratio_rule: Literal["peak-lag", "paper-max"] = "peak-lag"
    mai_cancellation: Flag = True
    detection_psr: Finite = Field(3.0, ge=0)
    hardware: Hardware = Hardware()

    @model_validator(mode="after")
    def _gain(self) -> SignalSettings:
        if self.gain == "auto" and self.gain_v_per_a != type(self).model_fields["gain_v_per_a"].default:
            raise ValueError("gain_v_per_a: only used with gain = 'fixed' (gain = 'auto' chooses R_f from the "
                             "scene); set signal.gain = 'fixed' as well")
        if self.gain == "auto" and self.difference_gain != 1.0:
            raise ValueError("difference_gain: only used with gain = 'fixed' (gain = 'auto' chooses it); "
                             "set signal.gain = 'fixed' as well")
        return self

    @model_validator(mode="after")
    def _check(self) -> SignalSettings:
        if self.modulation == "bpsk" and self.samples_per_chip < 4 * self.cycles_per_chip:
            raise ValueError(f"samples_per_chip: BPSK needs ≥ 4 samples per carrier cycle "
                             f"(≥ {4 * self.cycles_per_chip} for {self.cycles_per_chip} cycles per chip)")
        lo, hi = self.bandpass_low_hz, self.bandpass_high_hz
        if lo is not None and hi is not None and hi <= lo:
            raise ValueError("bandpass_high_hz: must exceed bandpass_low_hz")
        if hi is not None and hi <= 0.5 * self.chip_rate_hz * self.samples_per_chip / self.code.length:
            raise ValueError("bandpass_high_hz: the pass band holds no frequency bin")
        return self

    @property
    def sample_rate_hz(self) -> float:
        """ADC sampling rate f_s = samples_per_chip · chip_rate [Hz]."""
        return self.samples_per_chip * self.chip_rate_hz

    @property
    def carrier_hz(self) -> float:
        """BPSK carrier f_c = cycles_per_chip · chip_rate [Hz] (0 for baseband)."""
        return self.cycles_per_chip * self.chip_rate_hz if self.modulation == "bpsk" else 0.0
