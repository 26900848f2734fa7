"""Engine options: one typed, validated model per engine, with ONE default per option.

The command line (``--samples`` …), the Python API (``render(..., samples=…)``), study files
(``[engine]``), ``validate`` and ``design`` all build their engine options through
:func:`qadasim.engines.engine_options` (which finds the model of an engine by its name), so the
defaults below are the only ones and unknown options are errors.

Ray tracer (:class:`RaytraceOptions`):

==============  ==================================================================================
option          meaning [unit] (default)
==============  ==================================================================================
bounces         reflection orders of multipath: an integer N ≤ 100 (exactly N orders) or
                ``"all"`` (converged to ``tolerance``) [-] (None: 0 in free space, "all" in a room)
orders          with ``bounces = "all"``: orders traced one by one; every further order is
                the tail ``multipath_tail_w`` [-] (3)
tolerance       with ``bounces = "all"``: bound on the truncation error of the tail,
                relative to the total reflected power [-] (1e-3)
samples         direct-light lattice points per (pose, LED), over all replicas [-] (98304; ≤ 2²⁶)
paths           multipath paths per pose and quadrant [-] (2048; 4·paths are traced per pose; ≤ 2²²)
photons         first-bounce photons per LED over all replicas [-] (16384; 0 = gathering only; ≤ 2²⁶)
replicas        independent randomisations for the standard errors [-] (None: 4 direct, 8 multipath)
seed            Monte Carlo seed; the same seed gives identical results [-] (0)
cir_bin_s       delay-bin width of the channel impulse response [s] (1e-9)
source          ``"point"``: rays diverge from each LED (physics); ``"parallel"``: the analytic
                model's far-field assumption ("point")
multipath       ``"path"``: path tracing with NEE at every vertex; ``"cache"``: bounces ≥ 2 from a
                radiance cache (diffuse box rooms); ``"auto"``: the cache where it applies and the
                call has ≥ 16 poses ("auto")
angular         ``"table"``: the receiver's angular response traced once and looked up; ``"rays"``:
                receiver rays per path; ``"auto"``: the table when the housing leaves one entry
                face ("auto")
progress        progress bar on stderr; None: when stderr is a terminal (None)
variant         Mitsuba variant: ``"llvm_ad_mono"``, ``"cuda_ad_mono"``, ``"auto"`` (None: env
                ``QADASIM_VARIANT``, else auto)
threads         Dr.Jit worker threads [-] (None: env ``QADASIM_THREADS``, else the usable CPUs)
==============  ==================================================================================

The analytic engine (:class:`AnalyticOptions`) has no options. The cost of a whole call (rays,
delay bins, memory, ``bounces`` ≤ 100) is checked before it starts (:mod:`qadasim.engines.limits`).
"""
from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

__all__ = ["EngineOptions", "AnalyticOptions", "RaytraceOptions", "HybridOptions", "RUN_OPTIONS"]

Count = Annotated[int, Field(strict=True)]

#: upper bounds of the ray tracer's counts (the cost of a whole call is checked by
#: :mod:`qadasim.engines.limits`): 2²⁶ direct samples is 680× the default, whose error is ≤ 0.2 %
MAX_SAMPLES = 1 << 26
MAX_PATHS = 1 << 22
MAX_PHOTONS = 1 << 26
MAX_BOUNCES = 100           # a fixed number of orders; "all" converges instead

#: options that steer a run, not its physics (kept out of study files and fingerprints)
RUN_OPTIONS = ("progress", "variant", "threads")


class EngineOptions(BaseModel):
    """Base of the engine option models: strict, frozen, unknown keys rejected."""

    model_config = ConfigDict(extra="forbid", frozen=True, defer_build=True)

    def given(self) -> dict[str, Any]:
        """The options set explicitly (not left at their defaults)."""
        return {k: getattr(self, k) for k in self.model_fields_set}


class AnalyticOptions(EngineOptions):
    """The analytic engine: exact closed-form line-of-sight model; no options."""


class RaytraceOptions(EngineOptions):
    """Options of the Mitsuba ray tracer (table in the module docstring)."""

    bounces: Annotated[int, Field(strict=True, ge=0, le=MAX_BOUNCES)] | Literal["all"] | None = Field(
        None, description="reflection orders of multipath: N or 'all' [-]; default 0 in free space, all in a room")
    orders: Count = Field(3, ge=1, le=32, description="with bounces='all': orders traced one by one, the rest "
                          "is the tail [-]")
    tolerance: float = Field(1e-3, gt=0, lt=1, allow_inf_nan=False, description="with bounces='all': "
                             "truncation bound relative to the total reflected power [-]")
    samples: Count = Field(98304, ge=2, le=MAX_SAMPLES, description="direct-light samples per pose and LED [-]")
    paths: Count = Field(2048, ge=1, le=MAX_PATHS, description="multipath paths per pose and quadrant [-]")
    photons: Count = Field(16384, ge=0, le=MAX_PHOTONS, description="first-bounce photons per LED, combined with "
                           "gathering by MIS [-] (0: off)")
    replicas: Count | None = Field(None, ge=2, le=1024, description="independent replicas for the standard "
                                   "errors [-] (default 4 direct, 8 multipath)")
    seed: Count = Field(0, ge=0, description="Monte Carlo seed [-]")
    cir_bin_s: float = Field(1e-9, gt=0, allow_inf_nan=False, strict=True, description="CIR delay-bin width [s]")
    source: Literal["point", "parallel"] = Field("point", description="LED as a point source "
                                                  "(physics) or parallel rays (the analytic model)")
    multipath: Literal["auto", "cache", "path"] = Field("auto", description="radiance cache for "
                                                         "bounces ≥ 2 (box rooms) or full path tracing")
    angular: Literal["auto", "table", "rays"] = Field("auto", description="receiver angular-response "
                                                       "table for multipath, or receiver rays per path")
    progress: bool | None = Field(None, description="progress bar on stderr (default: on a terminal)")
    variant: Literal["auto", "llvm_ad_mono", "cuda_ad_mono"] | None = Field(
        None, description="Mitsuba variant (default: env QADASIM_VARIANT, else auto)")
    threads: Count | None = Field(None, ge=1, description="Dr.Jit worker threads [-]")

    def resolved_bounces(self, has_room: bool) -> int | str:
        """The reflection orders this call traces: an integer, or ``"all"`` [-]."""
        if self.bounces is not None:
            return self.bounces
        return "all" if has_room else 0


class HybridOptions(EngineOptions):
    """Options of the hybrid engine: direct light exact, reflected light from light probes
    (:mod:`qadasim.engines.hybrid`, :mod:`qadasim.engines.probes`).

    The probe options (``probe_*``, ``degree``, ``directions``, ``replicas``, ``tolerance``,
    ``seed``) are part of the probes' identity: probes built with other values are rebuilt."""

    direct: Literal["analytic", "raytrace"] = Field("analytic", description="direct light and the receiver's "
                                                     "angular response: the exact analytic model, or the ray "
                                                     "tracer (receiver geometry, point sources)")
    probes: str | None = Field(None, description="a probes file (qadasim probes build); default: the probe "
                               "cache, built when missing")
    probe_step_m: float = Field(0.1, gt=0, le=1.0, allow_inf_nan=False, strict=True,
                                description="probe grid step over the floor [m]")
    probe_heights_m: tuple[Annotated[float, Field(allow_inf_nan=False)], ...] | None = Field(None, min_length=1, max_length=16,
                                                      description="probe heights [m] (default: the scene grid's)")
    degree: Count = Field(16, ge=2, le=32, description="spherical-harmonic degree of the probes [-]")
    directions: Count = Field(128, ge=16, le=1024, description="probe directions: Gauss-Legendre nodes in "
                              "cos θ (twice as many in φ) [-]")
    replicas: Count = Field(4, ge=2, le=64, description="independent probe sets for the standard errors [-]")
    tolerance: float = Field(1e-3, gt=0, lt=1, allow_inf_nan=False, description="truncation bound of the "
                             "probes' reflected light [-]")
    seed: Count = Field(0, ge=0, description="Monte Carlo seed of the probes and the ray-traced direct light [-]")
    samples: Count = Field(98304, ge=2, le=MAX_SAMPLES, description="direct='raytrace': direct-light samples "
                           "per pose and LED [-]")
    progress: bool | None = Field(None, description="progress bar on stderr (default: on a terminal)")

    @field_validator("directions")
    @classmethod
    def _resolves_degree(cls, v: int, info: ValidationInfo) -> int:
        n = info.data.get("degree")
        if n is not None and v <= n:     # the quadrature is exact up to degree directions − 1
            raise ValueError(f"must exceed the degree ({n}) to resolve its harmonics")
        return v

    def probe_spec(self) -> dict:
        """The options that make a set of probes (their identity; the heights are in its grid)."""
        return {k: getattr(self, k) for k in ("probe_step_m", "degree", "directions", "replicas", "tolerance",
                                              "seed")}
