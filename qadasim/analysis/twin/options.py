"""Options of the experiment twin (validated where they are built)."""
from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from ...config import RaytraceOptions
from ...config.types import Finite
from ...estimate.solvers import Algorithm

__all__ = ["TwinOptions", "PLACEMENTS"]

#: where the paper's three points may lie (it gives no coordinates: points 1 and 2 "near the corners of
#: the room", point 3 "near the centre"); the first is the twin's, the others show the sensitivity [m]
PLACEMENTS = {
    "A": ((-0.7, -0.7), (0.7, 0.7), (0.1, 0.1)),
    "B (nearer the centre)": ((-0.5, -0.5), (0.5, 0.5), (0.0, 0.0)),
    "C (nearer the walls)": ((-0.85, 0.85), (0.85, -0.85), (0.2, -0.1)),
}


class TwinOptions(BaseModel):
    """What :func:`~qadasim.analysis.twin.run_twin` simulates.

    ===================  =============================================================================
    reflectances         the room's reflectance (every surface) per case [-]; empty: no room cases
    bounces              ``"all"``: the ray tracer's converged reflected light (every order); an integer N:
                         N orders traced [-]
    tail                 with an integer ``bounces``: add the orders beyond it as a geometric series
                         (:func:`~qadasim.analysis.twin.with_tail`)
    gammas_deg           yaws of the evaluation (the paper's Table 2) [deg]
    realizations         noise realizations per evaluation pose (the paper's 50)
    calibration_step_m   grid step of the known calibration poses over the floor [m]
    calibration_gammas   yaws of the calibration poses [deg]
    ambient_w_m2         ambient infrared irradiance on the aperture plane [W/m²]
    led_sigma_m          LED position error of the 'LED positions' case (one fixed draw) [m]
    geometry_in_room     add the case 'aperture geometry + multipath' at the scene's reflectance
    outlier_sigmas       the paper's rule: errors beyond this many σ of their group are dropped [-]
    algorithm            PnP of the evaluation and of the calibration objective (the paper's IPPE)
    seed                 noise and LED-error seed
    quick                one reflectance (0.5), 0.6 m calibration grid, 10 realizations
    engine               the ray tracer's options (samples, paths, …)
    ===================  =============================================================================
    """

    model_config = ConfigDict(extra="forbid", frozen=True)
    reflectances: tuple[float, ...] = (0.1, 0.3, 0.5, 0.7, 0.9)
    bounces: Annotated[int, Field(ge=1, le=40)] | Literal["all"] = "all"
    tail: bool = True
    gammas_deg: tuple[Finite, ...] = Field((0.0, 120.0, 210.0, 300.0), min_length=1)
    realizations: int = Field(50, ge=2, le=1000)
    calibration_step_m: float = Field(0.3, gt=0.05, le=1.0, allow_inf_nan=False)
    calibration_gammas: tuple[Finite, ...] = Field((0.0, 90.0, 180.0, 270.0), min_length=1)
    ambient_w_m2: float = Field(1.0, ge=0, allow_inf_nan=False)
    led_sigma_m: float = Field(0.01, ge=0, allow_inf_nan=False)
    geometry_in_room: bool = True
    outlier_sigmas: float = Field(3.0, gt=0, allow_inf_nan=False)
    algorithm: Algorithm = "ippe"
    seed: int = Field(0, ge=0)
    quick: bool = False
    engine: RaytraceOptions = RaytraceOptions(samples=16384, paths=1024)

    @field_validator("reflectances")
    @classmethod
    def _rho(cls, v):
        if any(not (0 <= r < 1) or not math.isfinite(r) for r in v):
            raise ValueError("each reflectance must lie in [0, 1)")
        return v

    def effective(self) -> "TwinOptions":
        """The options with the ``quick`` preset applied."""
        if not self.quick:
            return self
        return self.model_copy(update={"reflectances": (0.5,), "calibration_step_m": 0.6, "realizations": 10})
