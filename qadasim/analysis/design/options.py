"""Options of the aperture design charts (validated where they are built)."""
from __future__ import annotations

import math
import re
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ...config.types import Finite, SnrDb
from ...config import HybridOptions, RaytraceOptions
from ...estimate.solvers import Algorithm
from ...estimate.imagepoints import INVERSES

__all__ = ["VARY_KEYS", "ZERO_OK", "UNITS", "VARIANTS", "COMPARE_KEYS", "HOODED_HEIGHT_MM", "Vary", "parse_vary",
           "DesignOptions", "Tolerances"]

#: varied key → (receiver sub-table, scene key, unit of the scene key)
VARY_KEYS = {
    "aperture.side": ("aperture", "side_mm", "mm"),
    "aperture.height": ("aperture", "height_mm", "mm"),
    "aperture.thickness": ("aperture", "thickness_mm", "mm"),
    "diode.diameter": ("diode", "diameter_mm", "mm"),
    "diode.gap": ("diode", "gap_um", "um"),
    "window.thickness": ("window", "thickness_mm", "mm"),
    "aperture.diameter": ("aperture", "diameter_mm", "mm"),
    "aperture.chamfer": ("aperture", "chamfer_mm", "mm"),
    "hood.height": ("hood", "height_mm", "mm"),
    "hood.inner_side": ("hood", "inner_side_mm", "mm"),
}
#: the varied keys whose range may start at 0 (0: no plate thickness, gap, chamfer or hood)
ZERO_OK = ("aperture.thickness", "diode.gap", "aperture.chamfer", "hood.height")

#: receivers compared in one run (``compare``): the scene's hole as a square, a round hole as wide
#: (diameter = the square's side), and the square under a black hood that starts to cut at the
#: straddle limit (:func:`~qadasim.analysis.design.variant_scene`)
VARIANTS = ("square", "round", "hooded")
#: the varied keys every variant has (``aperture.side`` is a round hole's diameter)
COMPARE_KEYS = ("aperture.side", "aperture.height", "aperture.thickness", "diode.diameter", "diode.gap",
                "window.thickness")
#: the hooded variant's hood height where the scene has no hood [mm] (an assumption: about twice
#: the paper's aperture height, enough to cut the walls' light beyond ≈ 30° from the hole)
HOODED_HEIGHT_MM = 5.0
UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6}


class Vary(BaseModel):
    """One varied key: ``key`` (a :data:`VARY_KEYS` name), range [lo, hi] in SI [m]."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    key: Literal[tuple(VARY_KEYS)]
    lo: float = Field(ge=0, allow_inf_nan=False)
    hi: float = Field(allow_inf_nan=False)

    @model_validator(mode="after")
    def _range(self) -> "Vary":
        if self.hi <= self.lo:
            raise ValueError(f"{self.key}: need LO < HI")
        if self.lo == 0 and self.key not in ZERO_OK:
            raise ValueError(f"{self.key}: values must be > 0")
        return self

    def values(self, steps: int) -> np.ndarray:
        """``steps`` equally spaced values [m]."""
        return np.linspace(self.lo, self.hi, steps)

    @property
    def unit(self) -> str:
        return VARY_KEYS[self.key][2]

    def to_scene_unit(self, v) -> np.ndarray:
        """SI values in the unit of the scene key."""
        return np.asarray(v, float) / UNITS[self.unit]


def parse_vary(spec: str) -> Vary:
    """``"aperture.side=2..4mm"`` (or ``2mm..4mm``; units m, mm, um/µm) → :class:`Vary`.

    Raises ValueError naming the problem (unknown key, missing unit, empty range)."""
    m = re.fullmatch(r"\s*([a-z_.]+)\s*=\s*([-+0-9.eE]+)\s*([a-zµ]*)\s*\.\.\s*([-+0-9.eE]+)\s*([a-zµ]*)\s*", spec)
    if not m:
        raise ValueError(f"{spec!r}: expected KEY=LO..HI<unit>, e.g. aperture.side=2..4mm")
    key, a, ua, b, ub = m.groups()
    if key not in VARY_KEYS:
        raise ValueError(f"{spec!r}: unknown key {key!r}; choose one of {', '.join(VARY_KEYS)}")
    unit = ub or ua
    if not unit:
        raise ValueError(f"{spec!r}: give a unit (m, mm, um), e.g. {key}=2..4mm")
    if ua and ub and ua != ub:
        raise ValueError(f"{spec!r}: the two ends have different units ({ua}, {ub})")
    if unit not in UNITS:
        raise ValueError(f"{spec!r}: unknown unit {unit!r}; use m, mm or um")
    try:
        lo, hi = float(a) * UNITS[unit], float(b) * UNITS[unit]
    except ValueError:
        raise ValueError(f"{spec!r}: LO and HI must be numbers") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        raise ValueError(f"{spec!r}: need LO < HI, got {a}..{b}")
    if lo < 0 or (lo == 0 and key not in ZERO_OK):
        raise ValueError(f"{spec!r}: values must be > 0" + ("" if lo >= 0 else f" (got {a})"))
    return Vary(key=key, lo=lo, hi=hi)


class Tolerances(BaseModel):
    """± amounts of the tolerance study (:mod:`.tolerance`): each is applied alone to the chosen
    design as built, with the calibration fitted to the nominal design kept."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    height_mm: float = Field(0.05, ge=0, allow_inf_nan=False, description="aperture height h_ap [mm]")
    side_mm: float = Field(0.02, ge=0, allow_inf_nan=False, description="hole side (or diameter) [mm]")
    offset_mm: float = Field(0.05, ge=0, allow_inf_nan=False, description="hole offset along x [mm]")
    rotation_deg: float = Field(1.0, ge=0, allow_inf_nan=False, description="hole rotation [deg]")
    tilt_deg: float = Field(2.0, ge=0, allow_inf_nan=False, description="receiver tilt α (mounting) [deg]")


class DesignOptions(BaseModel):
    """What :func:`~qadasim.analysis.design.run_design` evaluates and how.

    ==================  ==========================================================================
    vary                list of :class:`Vary` (one or two)
    steps               grid points per varied key [-] (2 … 41)
    gammas_deg          yaw angles of the pose grid [deg]
    quick               grid every 0.5 m, first γ only, ≤ 5 realizations (3 Monte Carlo poses with ``mc = "table1"``)
    noise, snr_db       noise mode of the CRLB and the Monte Carlo (``physical`` | ``snr``), SNR [dB]
    ambient_w_m2        ambient irradiance on the aperture plane (physical mode) [W/m²]
    realizations        Monte Carlo realizations per pose (0: skip the simulated error)
    mc                  Monte Carlo poses: ``grid`` (every covered grid pose, all γ: the RMSE has a
                        standard error) or ``table1`` (the paper's Table 1 points at the first γ)
    tolerances          ± amounts of the tolerance study of the best design (:class:`Tolerances`);
                        ``tolerance_study`` turns it off
    algorithm           PnP algorithm of the Monte Carlo (default ``lm``, maximum likelihood)
    linearity           relative tolerance of the linear range [-]
    seed                Monte Carlo seed
    inverse             ratios → image points in the simulated error: ``eq3`` (calibrated eq. 3),
                        ``exact`` (exact inverse of the analytic model: removes the thick-plate,
                        window and disc-edge nonlinearity that eq. 3 leaves as bias) or ``auto``
                        (the default: ``exact`` for holes other than an unturned square — eq. 3
                        leaves a round hole ≈ 0.5 m of bias —, ``eq3`` for a square or a mesh)
    compare             receivers compared over the same sweep (:data:`VARIANTS`: square, round,
                        hooded), one ``vary`` key of :data:`COMPARE_KEYS`; empty: the scene's own
    ideal_adc           disable the ADC's quantization and clipping
    engine              the ray tracer's options for mesh apertures (:class:`RaytraceOptions`)
    room                the scene (file or bundled name) whose room and LEDs judge each design's
                        multipath (:mod:`.multipath`); None: the design scene's own room, if it
                        has one; ``"none"``: no multipath panels
    probes              the hybrid engine's options for that room's light probes
                        (:class:`HybridOptions`: ``probe_step_m``, ``degree``, ``directions``, …)
    ==================  ==========================================================================
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    vary: list[Vary] = Field(default_factory=list, max_length=2)
    steps: int = Field(5, ge=2, le=41)
    gammas_deg: tuple[Finite, ...] = Field((0.0, 120.0, 240.0), min_length=1)
    quick: bool = False
    noise: Literal["physical", "snr"] = "physical"
    snr_db: SnrDb | None = None
    ambient_w_m2: float | None = Field(None, ge=0, allow_inf_nan=False)
    realizations: int = Field(5, ge=0, le=10_000)
    mc: Literal["grid", "table1"] = "grid"
    tolerances: Tolerances = Tolerances()
    tolerance_study: bool = True
    algorithm: Algorithm = "lm"
    linearity: float = Field(0.01, gt=0, lt=1)
    seed: int = Field(0, ge=0)
    ideal_adc: bool = False
    inverse: Literal[("auto", *INVERSES)] = "auto"
    compare: tuple[Literal[VARIANTS], ...] = ()
    engine: RaytraceOptions = RaytraceOptions()
    room: str | None = None
    probes: HybridOptions = HybridOptions()

    @model_validator(mode="after")
    def _check(self) -> "DesignOptions":
        if len({v.key for v in self.vary}) != len(self.vary):
            raise ValueError("vary: the same key is given twice")
        if self.snr_db is not None and self.noise != "snr":
            raise ValueError("snr_db: only with noise = 'snr'")
        if self.ambient_w_m2 is not None and self.noise != "physical":
            raise ValueError("ambient_w_m2: only with noise = 'physical'")
        if self.compare:
            if len(set(self.compare)) != len(self.compare) or len(self.compare) < 2:
                raise ValueError(f"compare: two or three different receivers of {', '.join(VARIANTS)}")
            if len(self.vary) != 1 or self.vary[0].key not in COMPARE_KEYS:
                raise ValueError(f"compare: needs one varied key every receiver has ({', '.join(COMPARE_KEYS)})")
        return self

    def inverse_for(self, receiver) -> str:
        """The inverse a design with ``receiver`` is read with (``auto`` resolved)."""
        if self.inverse != "auto":
            return self.inverse
        a = receiver.aperture
        return "eq3" if a.axis_aligned or a.shape == "mesh" else "exact"

    def effective(self) -> "DesignOptions":
        """The options with the ``quick`` preset applied."""
        if not self.quick:
            return self
        return self.model_copy(update={"realizations": min(self.realizations, 5),
                                       "gammas_deg": self.gammas_deg[:1]})
