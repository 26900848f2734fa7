"""Options of :func:`~qadasim.analysis.validate.run_validation` (validated where they are built)."""
from __future__ import annotations


from pydantic import BaseModel, ConfigDict, Field

from ...config.types import Finite
from ...config import RaytraceOptions
from ...engines import engine_options
from ...estimate.solvers import Algorithm

__all__ = ["ValidateOptions", "QUICK_RAYTRACE"]

#: what ``quick`` changes in the ray tracer's options, where the caller left them unset
QUICK_RAYTRACE = {"samples": 4096, "paths": 512}


class ValidateOptions(BaseModel):
    """What :func:`run_validation` computes and how.

    ==================  ==========================================================================
    quick               grid subsampled to 0.5 m, coarser ray-traced sweeps, and the ray tracer at
                        :data:`QUICK_RAYTRACE` where its options are not given
    gammas_deg          receiver yaw angles of the pose grid [deg] (paper: 0, 120, 240); ray-traced
                        grid parts use the first one
    algorithm           PnP algorithm (default ``lm``: maximum likelihood, exact on exact points)
    raytrace            run the ray-traced parts (d), (e)
    engine              the ray tracer's options (:class:`~qadasim.config.RaytraceOptions`, the same
                        defaults as everywhere; ``bounces`` is the number of multipath orders)
    thickness_mm        plate thickness of the thickness variant when the scene's is 0 [mm]
    window_mm,          window of the window variant when the scene has none [mm], [-]
    window_index
    small_diode_mm      diode diameter of the disc-edge stress variant [mm]
    pattern_half_deg    half-power half angle of the narrow LED-pattern variant [deg]
    sweep_points        points of the analytic incidence sweeps [-]
    electronics         run the electronics error budget (:mod:`.electronics`; not with ``quick``)
    electronics_poses   its random floor poses [-] and realizations per pose [-]
    electronics_realizations
    ==================  ==========================================================================
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    quick: bool = False
    gammas_deg: tuple[Finite, ...] = Field((0.0, 120.0, 240.0), min_length=1)
    algorithm: Algorithm = "lm"
    raytrace: bool = True
    engine: RaytraceOptions = RaytraceOptions()
    thickness_mm: float = Field(0.3, gt=0, allow_inf_nan=False)
    window_mm: float = Field(0.5, gt=0, allow_inf_nan=False)
    window_index: float = Field(1.5, ge=1, allow_inf_nan=False)
    small_diode_mm: float = Field(6.0, gt=0, allow_inf_nan=False)
    pattern_half_deg: float = Field(30.0, gt=0, lt=90)
    sweep_points: int = Field(1601, ge=11, le=100_001)
    electronics: bool = True
    electronics_poses: int = Field(12, ge=2, le=10_000)
    electronics_realizations: int = Field(6, ge=1, le=1000)

    def raytrace_options(self, **kw) -> RaytraceOptions:
        """The ray tracer's options for one call: the quick preset where unset, then ``kw``."""
        given = self.engine.given()
        quick = {k: v for k, v in QUICK_RAYTRACE.items() if k not in given} if self.quick else {}
        return engine_options("raytrace", self.engine, **(quick | {"progress": False} | kw))
