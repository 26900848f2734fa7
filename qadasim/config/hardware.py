"""The receiver as it is built (the ``[signal.hardware]`` table): front-end DC and rails, component
tolerances, converter, ambient interference, emitter timing and the receiver's acquisition.

``profile`` names a bundled set of values (:data:`PROFILES`); keys given beside it override the
profile's. ``ideal`` (the default) turns every effect off: the signal chain then runs exactly as
without this table, bit for bit (:attr:`Hardware.ideal`).

=================================  ==============================================================
profile                            ``"ideal"`` | ``"aparicio2021"`` (the seed paper's prototype,
                                   every value's source in :data:`SOURCES`)
front_end.rail_v                   output swing of the TIA and the combining stages about their
                                   reference [V]; None: no rails (ideal)
front_end.coupling                 ``"dc"``: the TIA carries the whole photocurrent's DC;
                                   ``"ac"``: DC restoration (a servo sinks the DC photocurrent at
                                   the TIA input), a first-order high-pass of corner ``highpass_hz``
front_end.highpass_hz              corner of the DC restoration [Hz]
front_end.tia_pole_hz              first-order bandwidth of each TIA [Hz]; None: unlimited
front_end.offset_v                 TIA output offset, ± bound [V] (matters for the DC headroom)
tolerances.quadrant_gain           R_f tolerance per quadrant, ± relative bound [-]
tolerances.tia_pole                TIA pole tolerance, ± relative bound [-]
tolerances.difference_gain         V_lr, V_bt stage gain tolerance, ± relative bound [-]
tolerances.unit                    which receiver of the production lot (seeds the draws) [-]
converter.channel_delay_s          sampling instants of V_sum, V_lr, V_bt after the nominal [s]
                                   (a multiplexed ADC: 0, 1/(3 f_s), 2/(3 f_s))
converter.enob                     effective bits of the ADC; None: its ``bits``
interference.flicker_hz            lamp flicker fundamental (twice the mains) [Hz]
interference.flicker_depth         peak depth of the ambient light's flicker at the fundamental [-]
interference.flicker_harmonics     relative amplitudes of harmonics 2, 3, … of the fundamental [-]
interference.lines                 extra lines ``{hz, depth}`` (electronic ballasts, LED drivers),
                                   depth relative to the ambient level [-]
timing.offsets                     ``"synchronous"`` (every code starts on the sample grid) or
                                   ``"random"`` (each LED's start uniform over a code period, drawn
                                   per realization)
timing.offset_chips                fixed start offset of each LED [chips] (None: by ``offsets``)
timing.clock_ppm                   each LED clock's offset from the receiver's, ± bound, drawn per
                                   realization [ppm]
timing.jitter_s                    RMS jitter of each LED's start (synchronisation) [s]
timing.emission                    ``"continuous"`` (periodic codes) or ``"burst"`` (one-shot: each LED
                                   modulates for one record length from its start, at its mean power
                                   before and after)
receiver.acquisition               ``"grid"``: code phase at whole-sample lags and the L×L
                                   decorrelator of the nominal codes (qadasim's receiver so far);
                                   ``"fractional"``: code phase, clock offset and amplitudes fitted
                                   jointly by least squares to sub-sample precision
receiver.track_clock               the fractional receiver also fits each LED's clock offset
receiver.reject                    ``"auto"``: the pass band's lower edge is raised above the
                                   declared flicker harmonics and declared lines get a notch;
                                   ``"none"``: the pass band as set
receiver.quadrant_gains            flat-field gains of Q1 … Q4 relative to their mean (``qadasim
                                   calibrate --flat-field``); the receiver removes them from the
                                   ratios; None: no correction
=================================  ==============================================================

The ambient model is diffuse light of ``signal.noise.ambient_w_m2`` on the aperture plane, split
evenly over the quadrants, flickering as ``interference`` says.
"""
from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .types import Count, Finite, Flag

__all__ = ["Hardware", "FrontEnd", "Tolerances", "Converter", "Interference", "Line", "Timing", "Receiver",
           "PROFILES", "SOURCES"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, defer_build=True)


#: a relative tolerance: beyond ±50 % a part is not a tolerance but another part
_TOL = dict(ge=0.0, le=0.5)


class FrontEnd(_Strict):
    """The TIAs and combining stages: rails, DC coupling or restoration, bandwidth, offset."""

    rail_v: Finite | None = Field(None, gt=0, le=100)
    coupling: Literal["dc", "ac"] = "dc"
    highpass_hz: Finite = Field(100.0, gt=0, le=1e6)
    tia_pole_hz: Finite | None = Field(None, gt=0, le=1e9)
    offset_v: Finite = Field(0.0, ge=0, le=1)


class Tolerances(_Strict):
    """Part tolerances, ± bounds drawn uniformly once per receiver (``unit`` picks it)."""

    quadrant_gain: Finite = Field(0.0, **_TOL)
    tia_pole: Finite = Field(0.0, **_TOL)
    difference_gain: Finite = Field(0.0, **_TOL)
    unit: Count = Field(0, ge=0, le=2 ** 32)


class Converter(_Strict):
    """The ADC beyond its bits: sampling instants per channel, effective bits."""

    channel_delay_s: tuple[Finite, Finite, Finite] = (0.0, 0.0, 0.0)
    enob: Finite | None = Field(None, ge=1, le=32)

    @model_validator(mode="after")
    def _check(self) -> Converter:
        if any(abs(d) > 1e-3 for d in self.channel_delay_s):
            raise ValueError("channel_delay_s: beyond ±1 ms a channel is not sampled with the others")
        return self


class Line(_Strict):
    """An interference line: frequency and depth relative to the ambient level."""

    hz: Finite = Field(gt=0, le=1e8)
    depth: Finite = Field(ge=0, le=1)


class Interference(_Strict):
    """Ambient-light interference: lamp flicker and its harmonics, ballast and driver lines."""

    flicker_hz: Finite = Field(100.0, gt=0, le=1e4)
    flicker_depth: Finite = Field(0.0, ge=0, le=1)
    flicker_harmonics: tuple[Finite, ...] = Field((), max_length=64)
    lines: tuple[Line, ...] = Field((), max_length=64)

    @model_validator(mode="after")
    def _check(self) -> Interference:
        if any(not 0 <= a <= 1 for a in self.flicker_harmonics):
            raise ValueError("flicker_harmonics: relative amplitudes must lie in [0, 1]")
        return self

    @property
    def tones(self) -> list[tuple[float, float]]:
        """(frequency [Hz], depth [-]) of every declared line, flicker harmonics included."""
        out = []
        if self.flicker_depth > 0:
            out.append((self.flicker_hz, self.flicker_depth))
            out += [((h + 2) * self.flicker_hz, a * self.flicker_depth)
                    for h, a in enumerate(self.flicker_harmonics) if a > 0]
        return out + [(l.hz, l.depth) for l in self.lines if l.depth > 0]


class Timing(_Strict):
    """Emitter timing: start offsets, clock offsets, synchronisation jitter, continuous or burst emission."""

    offsets: Literal["synchronous", "random"] = "synchronous"
    offset_chips: tuple[Finite, ...] | None = Field(None, max_length=1024)
    clock_ppm: Finite = Field(0.0, ge=0, le=1e4)
    jitter_s: Finite = Field(0.0, ge=0, le=1e-3)
    emission: Literal["continuous", "burst"] = "continuous"


class Receiver(_Strict):
    """The receiver's processing: code-phase acquisition, clock tracking, rejection, flat field."""

    acquisition: Literal["grid", "fractional"] = "grid"
    track_clock: Flag = True
    reject: Literal["auto", "none"] = "auto"
    quadrant_gains: tuple[Finite, Finite, Finite, Finite] | None = None

    @model_validator(mode="after")
    def _gains(self) -> Receiver:
        g = self.quadrant_gains
        if g is not None and not all(0.5 <= x <= 2.0 for x in g):
            raise ValueError("quadrant_gains: flat-field gains relative to their mean lie within 0.5 … 2 "
                             "(a quadrant off by more is broken, not mismatched)")
        return self


#: bundled profiles; every number of ``aparicio2021`` has its source in :data:`SOURCES`
PROFILES: dict[str, dict] = {
    "ideal": {},
    "aparicio2021": {
        "front_end": {"rail_v": 1.55, "coupling": "dc", "tia_pole_hz": 1e5, "offset_v": 2e-3},
        "tolerances": {"quadrant_gain": 0.01, "tia_pole": 0.05, "difference_gain": 0.005},
        "converter": {"channel_delay_s": (0.0, 0.0, 0.0), "enob": 10.0},
        "timing": {"offsets": "synchronous", "clock_ppm": 50.0, "jitter_s": 0.5e-6},
        "receiver": {"acquisition": "grid"},
    },
}

#: where each value of the prototype profile comes from
SOURCES: dict[str, str] = {
    "front_end.rail_v": "assumption: op-amps on the STM32F469I Discovery's 3.3 V supply (paper ref. [29]), "
                        "mid-rail reference 1.65 V, 0.1 V rail-to-rail output headroom → ±1.55 V",
    "front_end.coupling": "assumption: the paper names 'a filtering stage' after the QADA, no DC restoration; "
                          "a TIA ahead of that filter carries the photocurrent's DC",
    "front_end.tia_pole_hz": "assumption: a TIA designed with its pole at 4× the 25 kHz edge of the BPSK main lobe",
    "front_end.offset_v": "assumption: a precision op-amp's output offset, ±2 mV",
    "tolerances.quadrant_gain": "assumption: 1 % feedback resistors (E96), the common grade",
    "tolerances.tia_pole": "assumption: 5 % C0G feedback capacitors",
    "tolerances.difference_gain": "assumption: 0.1 % resistors in the difference amplifiers (≈ 0.5 % gain)",
    "converter.channel_delay_s": "assumption: the STM32F469's three ADCs in simultaneous mode (no skew)",
    "converter.enob": "assumption: a 12-bit SAR ADC of the STM32F4 class, ≈ 10 effective bits",
    "timing.offsets": "paper §2: 'a synchronized approach where the receiver starts to acquire at the same time as "
                      "the transmitters emit'",
    "timing.clock_ppm": "assumption: each beacon on its own ±50 ppm crystal",
    "timing.jitter_s": "assumption: 0.5 µs RMS detection jitter of the synchronisation pulse",
    "receiver.acquisition": "paper Algorithm 1: matched filters at whole-sample lags",
}


#: the key table of the module docstring, appended to every sub-table's docstring (docs/scene.md)
_TABLE = __doc__[__doc__.index("====="):__doc__.rindex("=====") + 5]
for _cls in (FrontEnd, Tolerances, Converter, Interference, Timing, Receiver):
    _cls.__doc__ += "\n\n" + _TABLE


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


class Hardware(_Strict):
    """The receiver as built: its electronics, its processing and its environment's interference;
    ``profile`` sets a bundled set of values, keys beside it override them, and ``"ideal"`` (the
    default) changes nothing."""

    profile: Literal[tuple(PROFILES)] = "ideal"
    front_end: FrontEnd = FrontEnd()
    tolerances: Tolerances = Tolerances()
    converter: Converter = Converter()
    interference: Interference = Interference()
    timing: Timing = Timing()
    receiver: Receiver = Receiver()

    @model_validator(mode="before")
    @classmethod
    def _profile(cls, data):
        if isinstance(data, dict) and data.get("profile") in PROFILES:
            return _merge(PROFILES[data["profile"]], data)
        return data

    __doc__ += "\n\n" + _TABLE

    @property
    def ideal(self) -> bool:
        """Every effect off: the chain's synchronous, identical-channel path applies."""
        f, t, c, tm = self.front_end, self.tolerances, self.converter, self.timing
        return (f.rail_v is None and f.coupling == "dc" and f.tia_pole_hz is None and f.offset_v == 0
                and t.quadrant_gain == t.tia_pole == t.difference_gain == 0
                and not any(c.channel_delay_s) and c.enob is None and not self.interference.tones
                and tm.offsets == "synchronous" and tm.offset_chips is None and tm.clock_ppm == 0
                and tm.jitter_s == 0 and tm.emission == "continuous" and self.receiver.acquisition == "grid"
                and self.receiver.quadrant_gains is None)
