"""The hand-off type between engines and the signal chain: optical power per pose, LED and quadrant,
with the engine's resolved options and its typed diagnostics (how the response was computed)."""
from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import numpy as np

from .config import EngineOptions
from .errors import InputError
from .geometry import POSE_COLUMNS, as_poses
from .sensor.qada import ratios

__all__ = ["ChannelResponse", "STATUS", "STATUS_CODE", "status_name", "delay_statistics", "DIMS", "UNITS",
           "Diagnostics", "Truncation", "RaytraceDiagnostics", "ProbeUse", "HybridDiagnostics"]

#: per (pose, LED) status codes; anything but ``ok`` means the LED gives no usable measurement
STATUS = {
    0: "ok",
    1: "behind",        # LED below the receiver's horizon (z_cam ≤ 0)
    2: "not_emitted",   # receiver outside the LED's emission pattern (I = 0)
    3: "outside_fov",   # LED above the horizon but the spot misses the diode
    4: "occluded",      # line of sight blocked by room geometry
    5: "outside_room",  # the receiver lies outside the room box, under its floor or inside furniture
    # the response broke the conservation invariant (:mod:`qadasim.engines.invariant`):
    6: "nonfinite_power",     # a quadrant's power is NaN or infinite
    7: "negative_power",      # a quadrant's power is below zero beyond its noise
    8: "nonconservative",     # more power on the receiver than the LED can put there
    9: "ratio_out_of_range",  # p_x or p_y outside [-1, 1]
}
STATUS_CODE = {v: k for k, v in STATUS.items()}


#: named dimensions of the array fields (a field not listed gets pose, led, quadrant and then
#: ``<field>_index`` for its further axes, so new fields convert without a change here)
DIMS = {"power_w": ("pose", "led", "quadrant"), "current_a": ("pose", "led", "quadrant"),
        "status": ("pose", "led"), "direct_w": ("pose", "led", "quadrant"),
        "multipath_w": ("pose", "led", "quadrant", "order"), "multipath_tail_w": ("pose", "led", "quadrant"),
        "stderr_w": ("pose", "led", "quadrant"), "cir_w": ("pose", "led", "quadrant", "delay"),
        "led_power_w": ("led",), "direct_stderr_w": ("pose", "led", "quadrant"),
        "multipath_stderr_w": ("pose", "led", "quadrant", "order"),
        "multipath_tail_stderr_w": ("pose", "led", "quadrant"),
        "reflected_stderr_w": ("pose", "led", "quadrant")}
#: unit of a name by its suffix
UNITS = {"_w": "W", "_a": "A", "_s": "s", "_m": "m", "_rad": "rad", "_deg": "deg"}
_ORDER = ("pose", "led", "quadrant")


def _elements(q: int) -> list[str]:
    """Names of the receiver's elements: Q1…Q4 (QADA) or PD (a bare photodiode)."""
    return [f"Q{j + 1}" for j in range(q)] if q != 1 else ["PD"]


def _unit(name: str) -> str:
    return next((u for suf, u in UNITS.items() if name.endswith(suf)), "1")


def status_name(code: np.ndarray) -> np.ndarray:
    return np.vectorize(STATUS.get, otypes=[object])(code)


def delay_statistics(cir: np.ndarray, bin_s: float) -> dict[str, np.ndarray]:
    """Delay statistics of impulse responses ``cir`` (..., T) [W per bin] [s]: ``first`` arrival,
    ``mean`` delay τ̄ = Σ τ h / Σ h, ``mean_excess`` delay τ̄ − first and ``rms_spread``
    √(Σ (τ − τ̄)² h / Σ h), all at bin centres τ_k = (k + ½)·bin_s (so exact to half a bin); NaN
    where the CIR is empty."""
    h = np.asarray(cir, float)
    tau = (np.arange(h.shape[-1]) + 0.5) * bin_s
    tot = h.sum(-1)
    empty = ~(tot > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = (h * tau).sum(-1) / tot
        var = (h * (tau - mean[..., None]) ** 2).sum(-1) / tot
    nz = h > 0
    first = np.where(nz.any(-1), (np.argmax(nz, axis=-1) + 0.5) * bin_s, np.nan)
    return {"first": first, "mean": np.where(empty, np.nan, mean), "mean_excess": np.where(empty, np.nan, mean - first),
            "rms_spread": np.where(empty, np.nan, np.sqrt(np.maximum(var, 0.0)))}

# --------------------------------------------------------------------------- diagnostics
@dataclass(frozen=True)
class Diagnostics:
    """How an engine computed a response. The base holds what every engine reports; an engine's
    subclass (its class attribute ``engine`` names it) adds typed fields. ``extra`` keeps the fields
    of a subclass that is not loaded when a response is read back (:meth:`restore`).

    ======  ==========================================================
    time_s  wall time of the stages [s], e.g. ``{"direct": …, "total": …}``
    ======  ==========================================================
    """

    engine: ClassVar[str] = ""
    _types: ClassVar[dict[str, type["Diagnostics"]]] = {}
    time_s: dict[str, float] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if cls.engine:
            Diagnostics._types[cls.engine] = cls

    def to_json(self) -> dict[str, Any]:
        """JSON-ready fields (nested diagnostics as dicts, arrays as lists); ``extra`` merged in."""
        out = {f.name: _jsonable(getattr(self, f.name)) for f in dataclasses.fields(self) if f.name != "extra"}
        return out | _jsonable(self.extra)

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "Diagnostics":
        """The inverse of :meth:`to_json` (nested diagnostics rebuilt from their type hints)."""
        hints = typing.get_type_hints(cls)
        names = {f.name for f in dataclasses.fields(cls)} - {"extra"}
        kw: dict[str, Any] = {}
        for k in names & set(d):
            v = d[k]
            for t in (hints[k], *typing.get_args(hints[k])):
                if isinstance(t, type) and issubclass(t, Diagnostics) and isinstance(v, dict):
                    v = t.from_json(v)
                    break
            kw[k] = v
        return cls(**kw, extra={k: v for k, v in d.items() if k not in names})

    @staticmethod
    def restore(engine: str, d: dict[str, Any]) -> "Diagnostics":
        """Diagnostics of ``engine`` from their JSON: typed when its class is loaded, else the base."""
        return Diagnostics._types.get(engine, Diagnostics).from_json(d)


@dataclass(frozen=True)
class Truncation(Diagnostics):
    """What an all-orders result leaves out, and how sure that is.

    =====================  ================================================================
    method                 how the orders beyond the traced ones were summed
    orders                 orders iterated (radiance cache) or the longest path (roulette) [-]
    tolerance              the stated bound, relative to the reflected power [-], or None
    converged              whether the bound was met
    ratio_per_order        order-to-order ratio of the reflected power per LED [-], or None
    extrapolated_fraction  fraction of the reflected power from the geometric tail per LED [-]
    error_fraction         the truncation-error bound per LED [-] (roulette: the cut's, one number; None: unbounded)
    =====================  ================================================================
    """

    method: str = ""
    orders: int = 0
    tolerance: float | None = None
    converged: bool = True
    ratio_per_order: list | None = None
    extrapolated_fraction: list | None = None
    error_fraction: list | float | None = None

    def to_json(self) -> dict[str, Any]:
        out = super().to_json()
        out.pop("time_s")
        return out


@dataclass(frozen=True)
class RaytraceDiagnostics(Diagnostics):
    """The ray tracer's run (:mod:`qadasim.engines.raytrace`): the Mitsuba variant and threads, the
    receiver type, the source model, the seed, direct samples and replicas, reflection orders (the
    resolved ``bounces``, the orders traced one by one), multipath paths per pose, photons per LED,
    replicas and estimator (``"cache"`` | ``"path"``), the angular response used (``"table"`` |
    ``"rays"`` | ``"exact"``), the rays per scene, and the truncation of an all-orders result."""

    engine: ClassVar[str] = "raytrace"
    variant: str = ""
    threads: int = 0
    receiver: str = ""
    source: str | None = None
    seed: int = 0
    samples: int = 0
    direct_replicas: int = 0
    bounces: int | str = 0
    orders_traced: int = 0
    paths_per_pose: int = 0
    photons_per_led: int = 0
    multipath_replicas: int = 0
    multipath_mode: str | None = None
    angular: str | None = None
    rays_by_scene: dict[str, int] = field(default_factory=dict)
    truncation: Truncation | None = None


@dataclass(frozen=True)
class ProbeUse(Diagnostics):
    """The light probes a hybrid response used: their key, degree, replicas, grid step [m] and
    planes [m], and how they were built (time [s], cache orders, truncation-error bounds)."""

    key: str = ""
    degree: int = 0
    replicas: int = 0
    step_m: float = 0.0
    heights_m: list = field(default_factory=list)
    build_time_s: float | None = None
    cache_orders: list | None = None
    truncation_error: list | None = None

    def to_json(self) -> dict[str, Any]:
        out = super().to_json()
        out.pop("time_s")
        return out


@dataclass(frozen=True)
class HybridDiagnostics(Diagnostics):
    """The hybrid engine's run (:mod:`qadasim.engines.hybrid`): the direct light's model
    (``"analytic"`` | ``"raytrace"``, with the ray tracer's run for the latter), the probes used;
    reflected light of every order (``bounces = "all"``, none traced one by one)."""

    engine: ClassVar[str] = "hybrid"
    direct: str = "analytic"
    bounces: str = "all"
    orders_traced: int = 0
    multipath_mode: str = "probes"
    probes: ProbeUse | None = None
    direct_raytrace: RaytraceDiagnostics | None = None


@dataclass
class ChannelResponse:
    """Optical channel for P poses, L LEDs and Q quadrants.

    ===============  ===================================================================
    poses            (P, 6) receiver poses [m, rad]
    led_ids          L LED ids
    power_w          (P, L, Q) total optical power on each quadrant [W]
    current_a        (P, L, Q) photocurrent R_λ · power [A]
    status           (P, L) int status code (:data:`STATUS`)
    direct_w         (P, L, Q) line-of-sight part of ``power_w`` [W]
    multipath_w      (P, L, Q, B) power per reflection order 1..B [W], or None
    multipath_tail_w (P, L, Q) power of all orders after B (``bounces = "all"``) [W], or None
    stderr_w         (P, L, Q) Monte Carlo standard error of ``power_w`` [W]; zeros if exact
    cir_w            (P, L, Q, T) power per delay bin [W], or None
    cir_bin_s        delay-bin width [s]; bin k spans [k, k+1)·cir_bin_s of path delay
    engine           the engine's name (:mod:`qadasim.engines.plugins`)
    rays_traced      rays launched (ray tracer) [-]
    led_power_w      (L,) optical power of each LED [W] (for the DC gains), or None
    direct_stderr_w  (P, L, Q) standard error of ``direct_w`` [W], or None (exact)
    multipath_stderr_w  (P, L, Q, B) standard error of each order of ``multipath_w`` [W], or None
    multipath_tail_stderr_w  (P, L, Q) standard error of ``multipath_tail_w`` [W], or None
    reflected_stderr_w  (P, L, Q) standard error of all reflected light (orders and tail) [W],
                     or None
    options          the engine's resolved options (:class:`~qadasim.config.EngineOptions`)
    diagnostics      how the engine computed it (:class:`Diagnostics`, typed per engine)
    ===============  ===================================================================

    VLC channel quantities: :meth:`dc_gain` (H(0) = P_rx / P_t by order and in total) and
    :meth:`delay_stats` (mean excess delay and RMS delay spread from the CIR).
    """

    poses: np.ndarray
    led_ids: list[str]
    power_w: np.ndarray
    current_a: np.ndarray
    status: np.ndarray
    direct_w: np.ndarray
    multipath_w: np.ndarray | None = None
    multipath_tail_w: np.ndarray | None = None
    stderr_w: np.ndarray | None = None
    cir_w: np.ndarray | None = None
    cir_bin_s: float | None = None
    engine: str = "analytic"
    rays_traced: int = 0
    led_power_w: np.ndarray | None = None
    direct_stderr_w: np.ndarray | None = None
    multipath_stderr_w: np.ndarray | None = None
    multipath_tail_stderr_w: np.ndarray | None = None
    reflected_stderr_w: np.ndarray | None = None
    options: EngineOptions | None = None
    diagnostics: Diagnostics = field(default_factory=Diagnostics)

    def __post_init__(self):
        self.poses = as_poses(self.poses)
        if self.stderr_w is None:
            self.stderr_w = np.zeros_like(self.power_w)

    @property
    def n_poses(self) -> int:
        return self.power_w.shape[0]

    @property
    def n_quadrants(self) -> int:
        return self.power_w.shape[2]

    @property
    def ok(self) -> np.ndarray:
        """(P, L) True where the LED gives a usable measurement."""
        return self.status == 0

    def ratios(self) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free (p_x, p_y) per pose and LED (P, L) [-], NaN where the LED is not ``ok``."""
        if self.n_quadrants != 4:
            nan = np.full(self.status.shape, np.nan)
            return nan, nan.copy()
        px, py = ratios(self.power_w)
        return np.where(self.ok, px, np.nan), np.where(self.ok, py, np.nan)

    @classmethod
    def scatter(cls, sub: "ChannelResponse | None", mask: np.ndarray, poses: np.ndarray, led_ids: list[str],
                quadrants: int, engine: str, options: EngineOptions | None = None) -> "ChannelResponse":
        """A response for ``poses`` that holds ``sub`` (the response of ``poses[mask]``) where ``mask``
        is True and no light elsewhere (status 0 there: the caller says why, e.g. ``outside_room``)."""
        P, L = len(poses), len(led_ids)
        if sub is None:
            z = np.zeros((P, L, quadrants))
            return cls(poses=poses, led_ids=list(led_ids), power_w=z, current_a=z.copy(),
                       status=np.zeros((P, L), np.int8), direct_w=z.copy(), engine=engine, options=options)
        kw: dict[str, Any] = {}
        for k, dims in DIMS.items():
            v = getattr(sub, k)
            if v is None or dims[0] != "pose":
                continue
            full = np.zeros((P,) + v.shape[1:], v.dtype)
            full[mask] = v
            kw[k] = full
        return replace(sub, poses=np.asarray(poses, float), **kw)

    def subset(self, idx) -> "ChannelResponse":
        """The response for a subset of poses (index or mask on the pose axis)."""
        per_pose = {k: getattr(self, k)[idx] for k, d in DIMS.items()
                    if d[0] == "pose" and getattr(self, k, None) is not None}
        return replace(self, poses=self.poses[idx], led_ids=list(self.led_ids), **per_pose)

    # ------------------------------------------------------------------ VLC channel quantities
    def dc_gain(self) -> dict[str, np.ndarray]:
        """DC gains H(0) = P_rx / P_t [-] per pose, LED and element: ``los`` (P, L, Q), ``orders``
        (P, L, Q, B) reflection orders 1..B, ``tail`` (P, L, Q) all further orders (zeros unless
        ``bounces = "all"``), ``reflected`` and ``total`` (P, L, Q), and ``stderr`` of the total."""
        if self.led_power_w is None:
            raise ValueError("dc_gain: the response does not know the LED powers (led_power_w)")
        pt = np.asarray(self.led_power_w, float)[None, :, None]
        orders = (self.multipath_w if self.multipath_w is not None
                  else np.zeros(self.power_w.shape + (0,))) / pt[..., None]
        tail = (self.multipath_tail_w if self.multipath_tail_w is not None else np.zeros_like(self.power_w)) / pt
        los = self.direct_w / pt
        refl = orders.sum(-1) + tail
        return {"los": los, "orders": orders, "tail": tail, "reflected": refl, "total": los + refl,
                "stderr": self.stderr_w / pt}

    def delay_stats(self) -> dict[str, np.ndarray]:
        """:func:`delay_statistics` of the CIR, per pose, LED and element [s]."""
        if self.cir_w is None or self.cir_bin_s is None:
            raise InputError("delay_stats: no channel impulse response (render with engine='raytrace')")
        return delay_statistics(self.cir_w, self.cir_bin_s)

    def to_json(self, cir: bool = False) -> list[dict[str, Any]]:
        """One JSON-ready dict per pose (keys documented in README, "render JSON")."""
        px, py = self.ratios()
        out = []
        for p in range(self.n_poses):
            x, y, z, a, b, g = self.poses[p]
            rec: dict[str, Any] = {
                "pose": {"x": x, "y": y, "z": z, "alpha_deg": float(np.degrees(a)),
                         "beta_deg": float(np.degrees(b)), "gamma_deg": float(np.degrees(g))},
                "leds": [],
            }
            for k, lid in enumerate(self.led_ids):
                led = {
                    "id": lid,
                    "status": STATUS[int(self.status[p, k])],
                    "power_w": self.power_w[p, k].tolist(),
                    "current_a": self.current_a[p, k].tolist(),
                    "px": None if np.isnan(px[p, k]) else float(px[p, k]),
                    "py": None if np.isnan(py[p, k]) else float(py[p, k]),
                }
                if self.engine != "analytic":
                    led["direct_w"] = self.direct_w[p, k].tolist()
                    led["multipath_w"] = (self.multipath_w[p, k].T.tolist()
                                          if self.multipath_w is not None else [])
                    if self.multipath_tail_w is not None:
                        led["multipath_tail_w"] = self.multipath_tail_w[p, k].tolist()
                    led["stderr_w"] = self.stderr_w[p, k].tolist()
                    if cir and self.cir_w is not None:
                        led["cir_w"] = self.cir_w[p, k].tolist()
                rec["leds"].append(led)
            out.append(rec)
        return out

    def document(self, scene: str, cir: bool = False) -> dict[str, Any]:
        """The render's JSON document (README, "render JSON"): the scene's name, the engine, units
        and elements, the rays, one record per pose (:meth:`to_json`) with each LED's DC gains,
        the CIR's bin width, and the engine's diagnostics under its name."""
        out: dict[str, Any] = {"scene": scene, "engine": self.engine, "units": "W, A; pose in m and degrees",
                               "quadrants": _elements(self.n_quadrants), "rays_traced": int(self.rays_traced),
                               "poses": self.to_json(cir=cir)}
        if self.led_power_w is not None:
            h = self.dc_gain()
            for p, rec in enumerate(out["poses"]):
                for k, led in enumerate(rec["leds"]):
                    led["dc_gain"] = {"los": h["los"][p, k].tolist(), "orders": h["orders"][p, k].T.tolist(),
                                      "tail": h["tail"][p, k].tolist(), "total": h["total"][p, k].tolist()}
        if self.cir_bin_s is not None:
            out["cir_bin_s"] = self.cir_bin_s
        diag = self.diagnostics.to_json()
        if set(diag) - {"time_s"}:            # how the engine computed it (the ray tracer's orders, samples …)
            out[self.engine] = diag | {"time_s": {k: round(v, 3) for k, v in diag["time_s"].items()}}
        return out

    # ----------------------------------------------------------------- tables out
    def _arrays(self) -> dict[str, tuple[tuple[str, ...], np.ndarray]]:
        """Every array-valued field with its named dims (:data:`DIMS`; a field not listed gets pose,
        led, quadrant and then ``<field>_index`` for its further axes)."""
        P, L = self.status.shape
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "poses" or not isinstance(v, np.ndarray):
                continue
            if v.shape == (L,) and f.name not in DIMS or DIMS.get(f.name) == ("led",):   # per LED (its power)
                out[f.name] = (("led",), v)
                continue
            if v.ndim < 2 or v.shape[:2] != (P, L):
                continue
            dims = DIMS.get(f.name)
            if dims is None or len(dims) != v.ndim:
                dims = _ORDER[: min(v.ndim, 3)] + tuple(f"{f.name}_index{'' if k == 3 else k - 2}"
                                                        for k in range(3, v.ndim))
            out[f.name] = (dims, v)
        return out

    def to_xarray(self):
        """The response as an :class:`xarray.Dataset`: dims ``pose``, ``led``, ``quadrant`` and, where
        present, ``order`` (reflection order 1…B) and ``delay`` (CIR bin start [s]); the pose as
        coordinates ``x``, ``y``, ``z`` [m], ``alpha``, ``beta``, ``gamma`` [rad]; ``status`` as codes
        (names in the attribute ``status_names``); units in each variable's ``units``; the
        options and diagnostics as JSON in the attributes ``options`` and ``diagnostics``. :meth:`from_xarray`
        inverts it."""
        import xarray as xr

        P, L = self.status.shape
        coords: dict[str, Any] = {"pose": np.arange(P), "led": list(self.led_ids)}
        for i, c in enumerate(POSE_COLUMNS):
            coords[c] = ("pose", self.poses[:, i], {"units": "m" if i < 3 else "rad"})
        data = {}
        for name, (dims, v) in self._arrays().items():
            attrs = {"units": _unit(name)}
            if name == "status":
                attrs = {"units": "1", "status_names": json.dumps(STATUS)}
            data[name] = (dims, v, attrs)
            for k, d in enumerate(dims):
                if d in coords:
                    continue
                if d == "quadrant":
                    coords[d] = _elements(v.shape[k])
                elif d == "order":
                    coords[d] = np.arange(1, v.shape[k] + 1)
                elif d == "delay" and self.cir_bin_s:
                    coords[d] = ("delay", np.arange(v.shape[k]) * self.cir_bin_s, {"units": "s"})
                else:
                    coords[d] = np.arange(v.shape[k])
        attrs = {"engine": self.engine, "rays_traced": int(self.rays_traced),
                 "cir_bin_s": float("nan") if self.cir_bin_s is None else float(self.cir_bin_s),
                 **self._json_attrs(), "quadrant_signs": "Q1 (+x,+y), Q2 (−x,+y), Q3 (−x,−y), Q4 (+x,−y)"}
        return xr.Dataset(data, coords=coords, attrs=attrs)

    def _json_attrs(self) -> dict[str, str]:
        """The options and diagnostics as JSON attributes (what :meth:`_from_json_attrs` reads)."""
        opts = None if self.options is None else self.options.model_dump(mode="json")
        return {"options": json.dumps(opts), "diagnostics": json.dumps(self.diagnostics.to_json())}

    @staticmethod
    def _from_json_attrs(attrs, engine: str) -> dict[str, Any]:
        """Diagnostics (typed where the engine's class is loaded) from the JSON attributes; the
        options are left unset (their model belongs to the engine: ``engine_options(engine,
        json.loads(attrs["options"]))`` rebuilds them)."""
        return {"diagnostics": Diagnostics.restore(engine, json.loads(attrs.get("diagnostics") or "{}"))}

    @classmethod
    def from_xarray(cls, ds) -> "ChannelResponse":
        """The response back from :meth:`to_xarray` (arrays bit for bit; the diagnostics from JSON)."""
        poses = np.stack([np.asarray(ds[c].values, float) for c in POSE_COLUMNS], axis=1)
        kw: dict[str, Any] = {name: np.asarray(ds[name].values) for name in ds.data_vars}
        bin_s = float(ds.attrs.get("cir_bin_s", float("nan")))
        engine = str(ds.attrs.get("engine", "analytic"))
        return cls(poses=poses, led_ids=[str(x) for x in ds["led"].values],
                   cir_bin_s=None if np.isnan(bin_s) else bin_s, engine=engine,
                   rays_traced=int(ds.attrs.get("rays_traced", 0)), **cls._from_json_attrs(ds.attrs, engine), **kw)

    def to_dataframe(self):
        """One row per (pose, led, quadrant) (a :class:`pandas.DataFrame` with that MultiIndex):
        the pose columns, ``status`` (name), each (P, L, Q) field, and one column per further index
        of a field (``multipath_w_1`` … per order, ``cir_w_0`` … per delay bin). Units in
        ``df.attrs["units"]``; :meth:`from_dataframe` inverts it."""
        import pandas as pd

        P, L = self.status.shape
        Q = self.n_quadrants
        idx = pd.MultiIndex.from_product([np.arange(P), list(self.led_ids), _elements(Q)],
                                         names=["pose", "led", "quadrant"])
        cols: dict[str, np.ndarray] = {}
        units: dict[str, str] = {}
        for i, c in enumerate(POSE_COLUMNS):
            cols[c] = np.repeat(self.poses[:, i], L * Q)
            units[c] = "m" if i < 3 else "rad"
        for name, (dims, v) in self._arrays().items():
            if dims == ("led",):
                cols[name] = np.tile(np.repeat(v, Q), P)
                units[name] = _unit(name)
                continue
            if dims[:2] != ("pose", "led"):
                continue
            if len(dims) == 2:
                cols[name] = np.repeat(v.reshape(P * L), Q)
                units[name] = "1"
                continue
            flat = v.reshape(P * L * Q, -1)
            if v.ndim == 3:
                cols[name] = flat[:, 0]
                units[name] = _unit(name)
            else:
                first = 1 if dims[3] == "order" else 0
                for k in range(flat.shape[1]):
                    cols[f"{name}_{k + first}"] = flat[:, k]
                    units[f"{name}_{k + first}"] = _unit(name)
        df = pd.DataFrame(cols, index=idx)
        df["status"] = np.repeat(status_name(self.status).reshape(P * L), Q)
        df.attrs = {"units": units, "engine": self.engine, "rays_traced": int(self.rays_traced),
                    "cir_bin_s": self.cir_bin_s, **self._json_attrs()}
        return df

    @classmethod
    def from_dataframe(cls, df) -> "ChannelResponse":
        """The response back from :meth:`to_dataframe` (every array field; the diagnostics)."""
        P = df.index.get_level_values("pose").nunique()
        leds = list(dict.fromkeys(df.index.get_level_values("led")))
        L, Q = len(leds), df.index.get_level_values("quadrant").nunique()
        df = df.sort_index(level="pose", sort_remaining=False)
        first = df.xs(leds[0], level="led").xs(df.index.get_level_values("quadrant")[0], level="quadrant")
        poses = np.stack([first[c].to_numpy() for c in POSE_COLUMNS], axis=1)
        kw: dict[str, Any] = {}
        groups: dict[str, list[tuple[int, str]]] = {}
        wide = [k for k, d in DIMS.items() if len(d) == 4]
        for c in df.columns:
            if c in POSE_COLUMNS or c == "status":
                continue
            head, _, tail = c.rpartition("_")
            if tail.isdigit() and head in wide:
                groups.setdefault(head, []).append((int(tail), c))
            else:
                groups.setdefault(c, []).append((-1, c))
        per_led = {f.name for f in dataclasses.fields(cls) if DIMS.get(f.name) == ("led",)}
        for name, parts in groups.items():
            if parts[0][0] < 0:
                a = df[parts[0][1]].to_numpy().reshape(P, L, Q)
                a = a[0, :, 0] if name in per_led else a
            else:
                a = np.stack([df[c].to_numpy() for _, c in sorted(parts)], axis=-1).reshape(P, L, Q, -1)
            kw[name] = a
        status = np.vectorize(STATUS_CODE.get)(df["status"].to_numpy().reshape(P, L, Q)[:, :, 0]).astype(np.int8)
        engine = df.attrs.get("engine", "analytic")
        return cls(poses=poses, led_ids=leds, status=status, cir_bin_s=df.attrs.get("cir_bin_s"), engine=engine,
                   rays_traced=int(df.attrs.get("rays_traced", 0)), **cls._from_json_attrs(df.attrs, engine), **kw)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Diagnostics):
        return obj.to_json()
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj
