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
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from ..config import QADA, Grid, Scene, bundled, format_error, load_scene, read_toml
from ..config.files import file_hash, scene_files
from ..config.options import RUN_OPTIONS, EngineOptions
from ..config.signal import SNR_REFERENCES
from ..config.types import Count, Finite, SnrDb, Vec3
from ..engines import AUTO, engine_names, engine_options, resolve_engine
from ..errors import InputError, SceneError, StudyError
from ..estimate.pnp import check_planar
from ..estimate.solvers import Algorithm
from ..estimate.roomaware import check_assumed
from ..version import __version__

__all__ = ["Study", "load_study", "parse_study", "StudyError", "Engine", "identity", "scene_files", "what_changed",
           "MAX_ANGLES"]

#: most values an angle list or range may have
MAX_ANGLES = 3600


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Range(_Strict):
    """Inclusive range ``start, start + step, …  ≤ stop`` (``stop`` excluded when ``endpoint`` is false)."""

    start: Finite
    stop: Finite
    step: Finite = Field(gt=0)
    endpoint: bool = Field(False, strict=True)

    @model_validator(mode="after")
    def _check(self) -> "Range":
        if self.stop < self.start:
            raise ValueError(f"stop: reversed range (start {self.start} > stop {self.stop})")
        n = (self.stop - self.start) / self.step
        if n > MAX_ANGLES:
            raise ValueError(f"step: {self.step} gives {n:.3g} values (at most {MAX_ANGLES})")
        if not self.values():
            raise ValueError("stop: the range holds no value (stop equals start and endpoint is false)")
        return self

    def values(self) -> list[float]:
        n = int(math.floor((self.stop - self.start) / self.step + 1e-9))
        v = [self.start + i * self.step for i in range(n + 1)]
        if not self.endpoint and v and abs(v[-1] - self.stop) < 1e-9 * max(1.0, abs(self.stop)):
            v = v[:-1]
        return [round(x, 12) for x in v]


Angles = Annotated[list[Finite], Field(min_length=1, max_length=MAX_ANGLES)] | Range


class PoseSet(_Strict):
    grid: Grid | None = None
    points_m: list[Vec3] | None = None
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

    def size(self) -> int:
        """Number of poses [-] (computed without building them)."""
        n = self.grid.size if self.grid is not None else len(self.points_m)
        for a in (self.alpha_deg, self.beta_deg, self.gamma_deg):
            n *= len(self._vals(a))
        return n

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
    snr_db: Annotated[list[SnrDb], Field(max_length=1000)] = [10.0]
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
    """``[engine]``: ``name`` (``"auto"``, the default: the engine that sees the scene's room —
    :func:`qadasim.engines.resolve_engine` —, or any engine of :func:`qadasim.engines.engine_names`)
    and that engine's options (its options model, one default each; ``"auto"`` is resolved with
    the study's scene before they are checked). The engine's seed comes from the study's ``seed``
    as the engine's :meth:`~qadasim.engines.base.Engine.chunk_options` says: the ray tracer's from
    the study's seed and the chunk index; the hybrid engine keeps its probes' own seed, so every
    chunk, study and command of a room shares one set of probes."""

    model_config = ConfigDict(extra="allow", frozen=True)
    name: str = AUTO

    @field_validator("name")
    @classmethod
    def _known(cls, v: str) -> str:
        names = engine_names()
        if v != AUTO and v not in names:
            raise ValueError(f"unknown engine {v!r}; choose one of {AUTO}, {', '.join(names)}")
        return v

    @model_validator(mode="after")
    def _check(self) -> "Engine":
        extra = dict(self.model_extra or {})
        fixed = [k for k in extra if k in ("seed", *RUN_OPTIONS)]
        if fixed:
            raise ValueError(f"{fixed[0]}: not set in a study (the study's seed drives the engine; "
                             "run options come from the command line)")
        if self.name != AUTO:                 # "auto": checked once resolved with the scene
            engine_options(self.name, extra)
        return self

    def resolved(self, scene: Scene) -> "Engine":
        """This table with ``"auto"`` replaced by the engine it stands for in ``scene``."""
        if self.name != AUTO:
            return self
        return Engine.model_validate({"name": resolve_engine(AUTO, scene), **(self.model_extra or {})})

    def options(self) -> EngineOptions:
        """The validated engine options of this study."""
        return engine_options(self.name, dict(self.model_extra or {}))


class LEDPerturbation(_Strict):
    """Per realization, the solver's belief of one LED's position is off by N(0, σ²) per axis
    (the paper's Fig. 10: a transmitter whose location is known only to σ)."""

    kind: Literal["led_position"] = "led_position"
    led: str
    sigma_m: Finite | Vec3 = Field(0.01)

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
    realizations: Count = Field(50, ge=1, le=1_000_000)
    noise: Noise = Noise()
    algorithms: list[Algorithm] = ["ippe"]
    inverse: Literal["eq3", "exact"] = "eq3"
    engine: Engine = Engine()
    perturbations: list[LEDPerturbation] = []
    room_model: str | None = Field(None, description="room-aware estimation: the assumed room (a scene path "
                                   "relative to the study, or a bundled name); its fit replaces the algorithms' PnP")
    seed: Count = Field(0, ge=0)
    chunk_poses: Count = Field(32, ge=1, le=100_000, description="poses per work unit")
    requirement_m: Finite | None = Field(None, gt=0, description="coverage requirement on the position error "
                                         "[m]: the report maps where 90 % of realizations meet it")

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

    def resolve_probes(self, base: Path | None = None) -> "Study":
        """This study with ``[engine] probes = "file.npz"`` resolved against the study file's folder
        ``base``, like its scene (a name not found there is kept as given: relative to the working
        directory); stored absolute, what every worker and the identity read."""
        extra = dict(self.engine.model_extra or {})
        given = extra.get("probes")
        if base is None or not isinstance(given, str) or not given or Path(given).is_absolute():
            return self
        cand = Path(base) / given
        if not cand.is_file():
            return self
        engine = Engine.model_validate({"name": self.engine.name, **extra, "probes": str(cand.resolve())})
        return self.model_copy(update={"engine": engine})

    def resolve_room_model(self, base: Path | None = None) -> Scene | None:
        if self.room_model is None:
            return None
        p = Path(self.room_model)
        if base is not None and not p.is_absolute() and (base / p).is_file():
            return load_scene(base / p)
        return load_scene(self.room_model)

    def all_poses(self) -> np.ndarray:
        return self.poses.poses()

    def n_chunks(self) -> int:
        return -(-len(self.all_poses()) // self.chunk_poses)

    def n_rows(self) -> int:
        """Rows of the results table: poses × noise levels × algorithms × realizations [-]."""
        return self.poses.size() * len(self.noise.levels()) * len(self.algorithms) * self.realizations


# --------------------------------------------------------------------------- identity
def _sha(data) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def identity(study: "Study", scene: Scene) -> dict:
    """What a resumed run must share with the run that wrote the chunks: the validated study, the
    resolved scene, the content hash of every file the scene names and the qadasim version; the
    ``fingerprint`` hashes them all. The study and scene themselves are kept so that
    :func:`what_changed` can name the keys that differ."""
    sd, cd = study.model_dump(mode="json"), scene.model_dump(mode="json")
    parts = {"study": _sha(sd), "scene": _sha(cd), "files": {f: file_hash(f, StudyError) for f in scene_files(scene)},
             "qadasim": __version__}
    if study.room_model is not None:          # the assumed room's content, not just its name
        rm = load_scene(study.room_model)
        parts["room_model"] = _sha(rm.model_dump(mode="json"))
        parts["files"] |= {f: file_hash(f, StudyError) for f in scene_files(rm)}
    return {"fingerprint": _sha(parts)[:16], "parts": parts, "study_data": sd, "scene_data": cd}


def _diff(a, b, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b), key=str):
            out += _diff(a.get(k), b.get(k), f"{path}.{k}" if path else str(k))
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _diff(x, y, f"{path}[{i}]")]
    return [] if a == b else [f"{path}: {a!r} → {b!r}"]


def what_changed(old: dict, new: dict) -> str:
    """The differences between two :func:`identity` records, in words (empty if none)."""
    po, pn = old.get("parts", {}), new["parts"]
    out = []
    if po.get("qadasim") != pn["qadasim"]:
        out.append(f"qadasim version {po.get('qadasim')} → {pn['qadasim']}")
    for what in ("study", "scene"):
        if po.get(what) != pn[what]:
            d = _diff(old.get(f"{what}_data"), new[f"{what}_data"])
            out.append(f"the {what} changed ({'; '.join(d[:3])}{' …' if len(d) > 3 else ''})" if d
                       else f"the {what} changed")
    fo, fn = po.get("files", {}), pn["files"]
    for f in sorted(set(fo) | set(fn)):
        if f not in fo:
            out.append(f"the scene now names {f}")
        elif f not in fn:
            out.append(f"the scene no longer names {f}")
        elif fo[f] != fn[f]:
            out.append(f"file {f} changed")
    if not out and old.get("fingerprint") != new["fingerprint"]:
        out.append("the study's identity changed")
    return "; ".join(out)


def parse_study(data: dict, source: str = "<study>", base: Path | None = None) -> tuple[Study, Scene]:
    try:
        st = Study.model_validate(data)
    except ValidationError as e:
        raise StudyError(format_error(e, source, "study")) from None
    try:
        scene = st.resolve_scene(base)
    except SceneError as e:
        raise StudyError(f"{source}: scene: {e}") from None
    if not isinstance(scene.receiver, QADA):
        raise StudyError(f"{source}: scene: a {scene.receiver.type} receiver gives no image points; a study "
                         "needs a QADA receiver")
    try:
        st = st.model_copy(update={"engine": st.engine.resolved(scene)})
    except ValidationError as e:
        raise StudyError(format_error(e, source, "study").replace("\n  ", "\n  engine.", 1)) from None
    st = st.resolve_probes(base)
    ids = scene.led_ids
    for i, p in enumerate(st.perturbations):
        if p.led not in ids:
            raise StudyError(f"{source}: invalid study\n  perturbations[{i}].led: {p.led!r} is not an LED of "
                             f"scene {scene.name!r} ({ids})")
    for alg in st.algorithms:
        try:
            check_planar(alg, scene.led_positions)
        except InputError as e:
            raise StudyError(f"{source}: invalid study\n  algorithms: {str(e).removeprefix('algorithm: ')}") from None
    if st.room_model is not None:
        try:
            check_assumed(scene, st.resolve_room_model(base))
        except InputError as e:
            raise StudyError(f"{source}: room_model: {str(e).removeprefix('room_model: ')}") from None
        # the resolved file (or bundled name): what every worker and the identity read
        path = Path(st.room_model)
        if base is not None and not path.is_absolute() and (base / path).is_file():
            st = st.model_copy(update={"room_model": str((base / path).resolve())})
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

