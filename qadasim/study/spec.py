"""Validated study files: what to sweep, and how.

A study (TOML, see ``scenes/studies/``) names a scene and a set of receiver poses (a floor grid or
explicit points, times orientations), the noise settings, the algorithms, the engine, optional
perturbations and the seed. It is split into fixed chunks of poses (``chunk_poses``): the chunking
is part of the study, so the results do not depend on how many workers run it or in which order.
"""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ..config import Grid, Scene, bundled, engine_options, format_error, load_scene, read_toml
from ..config.options import RUN_OPTIONS, EngineOptions
from ..config.signal import SNR_REFERENCES
from ..errors import SceneError, StudyError
from ..estimate.pnp import ALGORITHMS, plane_frame

__all__ = ["Study", "load_study", "parse_study", "StudyError", "Engine"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Range(_Strict):
    """Inclusive range ``start, start + step, …  ≤ stop`` (``stop`` excluded when ``endpoint`` is false)."""

    start: float
    stop: float
    step: float = Field(gt=0)
    endpoint: bool = False

    def values(self) -> list[float]:
        n = int(math.floor((self.stop - self.start) / self.step + 1e-9))
        v = [self.start + i * self.step for i in range(n + 1)]
        if not self.endpoint and v and abs(v[-1] - self.stop) < 1e-9 * max(1.0, abs(self.stop)):
            v = v[:-1]
        return [round(x, 12) for x in v]


Angles = list[float] | Range


class PoseSet(_Strict):
    grid: Grid | None = None
    points_m: list[tuple[float, float, float]] | None = None
    alpha_deg: Angles = [0.0]
    beta_deg: Angles = [0.0]
    gamma_deg: Angles = [0.0]

    @model_validator(mode="after")
    def _one(self) -> "PoseSet":
        if (self.grid is None) == (self.points_m is None):
            raise ValueError("give exactly one of 'grid' or 'points_m'")
        if self.points_m is not None and len(self.points_m) == 0:
            raise ValueError("points_m: empty")
        return self

    @staticmethod
    def _vals(a: Angles) -> list[float]:
        return a.values() if isinstance(a, Range) else list(a)

    def positions(self) -> np.ndarray:
        return self.grid.points() if self.grid is not None else np.asarray(self.points_m, float)

    def poses(self) -> np.ndarray:
        """(N, 6) poses [m, rad], position-major then γ, β, α."""
        pos = self.positions()
        ang = [(a, b, g) for g in self._vals(self.gamma_deg) for b in self._vals(self.beta_deg)
               for a in self._vals(self.alpha_deg)]
        ang = np.radians(np.array(ang, float))
        P = np.repeat(pos, len(ang), axis=0)
        A = np.tile(ang, (len(pos), 1))
        return np.concatenate([P, A], axis=1)


class Noise(_Strict):
    mode: Literal["snr", "physical", "none"] = "snr"
    snr_db: list[float] = [10.0]
    ratio_rule: Literal["peak-lag", "paper-max"] | None = None
    snr_reference: Literal[(*SNR_REFERENCES, "paper")] | None = None   # None: the scene's (qadasim.signal.noise)

    @model_validator(mode="after")
    def _check(self) -> "Noise":
        if self.mode == "snr" and not self.snr_db:
            raise ValueError("snr_db: give at least one SNR for mode 'snr'")
        return self

    def levels(self) -> list[float | None]:
        return list(self.snr_db) if self.mode == "snr" else [None]


class Engine(BaseModel):
    """``[engine]``: ``name`` and that engine's options (:mod:`qadasim.config.options`, one default
    each). The ray tracer's seed comes from the study's ``seed`` and the chunk index."""

    model_config = ConfigDict(extra="allow", frozen=True)
    name: Literal["analytic", "raytrace"] = "analytic"

    @model_validator(mode="after")
    def _check(self) -> "Engine":
        extra = dict(self.model_extra or {})
        fixed = [k for k in extra if k in ("seed", *RUN_OPTIONS)]
        if fixed:
            raise ValueError(f"{fixed[0]}: not set in a study (the study's seed drives the engine; "
                             "run options come from the command line)")
        engine_options(self.name, extra)
        return self

    def options(self) -> EngineOptions:
        """The validated engine options of this study."""
        return engine_options(self.name, dict(self.model_extra or {}))


class LEDPerturbation(_Strict):
    """Per realization, the solver's belief of one LED's position is off by N(0, σ²) per axis
    (the paper's Fig. 10: a transmitter whose location is known only to σ)."""

    kind: Literal["led_position"] = "led_position"
    led: str
    sigma_m: float | tuple[float, float, float] = Field(0.01)

    @field_validator("sigma_m")
    @classmethod
    def _pos(cls, v):
        vals = v if isinstance(v, tuple) else (v,)
        if any(s < 0 for s in vals):
            raise ValueError("must be ≥ 0")
        return v


class Study(_Strict):
    name: str
    description: str = ""
    scene: str
    poses: PoseSet
    realizations: int = Field(50, ge=1)
    noise: Noise = Noise()
    algorithms: list[Literal[ALGORITHMS]] = ["ippe"]
    inverse: Literal["eq3", "exact"] = "eq3"
    engine: Engine = Engine()
    perturbations: list[LEDPerturbation] = []
    seed: int = Field(0, ge=0)
    chunk_poses: int = Field(32, ge=1, description="poses per work unit")

    @field_validator("algorithms")
    @classmethod
    def _algs(cls, v):
        if not v:
            raise ValueError("give at least one algorithm")
        if len(set(v)) != len(v):
            raise ValueError("duplicate algorithm")
        return v

    # -- derived
    def resolve_scene(self, base: Path | None = None) -> Scene:
        p = Path(self.scene)
        cand = [base / p] if base is not None and not p.is_absolute() else []
        for c in cand:
            if c.is_file():
                return load_scene(c)
        return load_scene(self.scene)

    def all_poses(self) -> np.ndarray:
        return self.poses.poses()

    def n_chunks(self) -> int:
        return -(-len(self.all_poses()) // self.chunk_poses)

    def fingerprint(self) -> str:
        """Hash of the validated study: a resumed run must be the same study."""
        return hashlib.sha256(json.dumps(self.model_dump(mode="json"), sort_keys=True).encode()).hexdigest()[:16]


def parse_study(data: dict, source: str = "<study>", base: Path | None = None) -> tuple[Study, Scene]:
    try:
        st = Study.model_validate(data)
    except ValidationError as e:
        raise StudyError(format_error(e, source, "study")) from None
    try:
        scene = st.resolve_scene(base)
    except SceneError as e:
        raise StudyError(f"{source}: scene: {e}") from None
    ids = scene.led_ids
    for i, p in enumerate(st.perturbations):
        if p.led not in ids:
            raise StudyError(f"{source}: invalid study\n  perturbations[{i}].led: {p.led!r} is not an LED of "
                             f"scene {scene.name!r} ({ids})")
    if "ippe" in st.algorithms:
        if not plane_frame(scene.led_positions[None])[2][0]:
            raise StudyError(f"{source}: invalid study\n  algorithms: 'ippe' needs coplanar LEDs")
    return st, scene


def load_study(path: str | Path) -> tuple[Study, Scene, str, Path]:
    """Load and validate a study file; returns the study, its scene, the file's text and path.

    A bare name (``paper-fig3-6``) finds a bundled study in ``scenes/studies``.
    """
    p = Path(path)
    if not p.suffix and not p.exists():
        p = bundled("studies") / f"{p}.toml"
    if not p.is_file():
        raise StudyError(f"{path}: study file not found")
    data = read_toml(p, StudyError)
    text = p.read_text(encoding="utf-8")
    st, scene = parse_study(data, str(p), p.resolve().parent)
    return st, scene, text, p

