"""The hand-off type between engines and the signal chain: optical power per pose, LED and quadrant."""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .geometry import POSE_COLUMNS, as_poses
from .sensor.qada import ratios

__all__ = ["ChannelResponse", "STATUS", "STATUS_CODE", "status_name", "delay_statistics", "DIMS", "UNITS"]

#: per (pose, LED) status codes; anything but ``ok`` means the LED gives no usable measurement
STATUS = {
    0: "ok",
    1: "behind",        # LED below the receiver's horizon (z_cam ≤ 0)
    2: "not_emitted",   # receiver outside the LED's emission pattern (I = 0)
    3: "outside_fov",   # LED above the horizon but the spot misses the diode
    4: "occluded",      # line of sight blocked by room geometry
    5: "outside_room",  # the receiver lies outside the room box or under its floor (every engine)
}
STATUS_CODE = {v: k for k, v in STATUS.items()}


#: named dimensions of the array fields (a field not listed gets pose, led, quadrant and then
#: ``<field>_index`` for its further axes, so new fields convert without a change here)
DIMS = {"power_w": ("pose", "led", "quadrant"), "current_a": ("pose", "led", "quadrant"),
        "status": ("pose", "led"), "direct_w": ("pose", "led", "quadrant"),
        "multipath_w": ("pose", "led", "quadrant", "order"), "multipath_tail_w": ("pose", "led", "quadrant"),
        "stderr_w": ("pose", "led", "quadrant"), "cir_w": ("pose", "led", "quadrant", "delay"),
        "led_power_w": ("led",)}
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
    engine           ``"analytic"`` or ``"raytrace"``
    rays_traced      rays launched (ray tracer) [-]
    led_power_w      (L,) optical power of each LED [W] (for the DC gains), or None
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
    meta: dict[str, Any] = field(default_factory=dict)
    led_power_w: np.ndarray | None = None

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

    def subset(self, idx) -> "ChannelResponse":
        """The response for a subset of poses (index or mask on the pose axis)."""
        pick = lambda a: None if a is None else a[idx]
        return replace(self, poses=self.poses[idx], led_ids=list(self.led_ids), power_w=self.power_w[idx],
                       current_a=self.current_a[idx], status=self.status[idx], direct_w=self.direct_w[idx],
                       multipath_w=pick(self.multipath_w), multipath_tail_w=pick(self.multipath_tail_w),
                       stderr_w=pick(self.stderr_w), cir_w=pick(self.cir_w), meta=dict(self.meta))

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
            raise ValueError("delay_stats: no channel impulse response (render with engine='raytrace')")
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

    # ----------------------------------------------------------------- tables out
    def _arrays(self) -> dict[str, tuple[tuple[str, ...], np.ndarray]]:
        """Every array-valued field (and (P, L, …) arrays in ``meta``) with its named dims."""
        P, L = self.status.shape
        out = {}
        fields = [(f.name, getattr(self, f.name)) for f in dataclasses.fields(self) if f.name not in ("poses", "meta")]
        fields += [(f"meta.{k}", v) for k, v in self.meta.items()
                   if isinstance(v, np.ndarray) and v.shape[:2] == (P, L)]
        for name, v in fields:
            if isinstance(v, np.ndarray) and v.shape == (L,):       # per LED (e.g. its power)
                out[name] = (("led",), v)
                continue
            if not isinstance(v, np.ndarray) or v.ndim < 2 or v.shape[:2] != (P, L):
                continue
            base = name.removeprefix("meta.")
            dims = DIMS.get(base) if not name.startswith("meta.") or base.endswith("_w") else None
            if dims is None or len(dims) != v.ndim:
                dims = _ORDER[: min(v.ndim, 3)] + tuple(f"{base}_index{'' if k == 3 else k - 2}" for k in range(3, v.ndim))
                if base.startswith("multipath") and v.ndim == 4:
                    dims = DIMS["multipath_w"]
            out[name] = (dims, v)
        return out

    def to_xarray(self):
        """The response as an :class:`xarray.Dataset`: dims ``pose``, ``led``, ``quadrant`` and, where
        present, ``order`` (reflection order 1…B) and ``delay`` (CIR bin start [s]); the pose as
        coordinates ``x``, ``y``, ``z`` [m], ``alpha``, ``beta``, ``gamma`` [rad]; ``status`` as codes
        (names in the attribute ``status_names``); units in each variable's ``units``; the
        scalar metadata as JSON in the attribute ``meta``. :meth:`from_xarray` inverts it."""
        import xarray as xr

        P, L = self.status.shape
        coords: dict[str, Any] = {"pose": np.arange(P), "led": list(self.led_ids)}
        for i, c in enumerate(POSE_COLUMNS):
            coords[c] = ("pose", self.poses[:, i], {"units": "m" if i < 3 else "rad"})
        data = {}
        for name, (dims, v) in self._arrays().items():
            attrs = {"units": _unit(name.removeprefix("meta."))}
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
        scalar = {k: v for k, v in self.meta.items() if not (isinstance(v, np.ndarray) and v.shape[:2] == (P, L))}
        attrs = {"engine": self.engine, "rays_traced": int(self.rays_traced),
                 "cir_bin_s": float("nan") if self.cir_bin_s is None else float(self.cir_bin_s),
                 "meta": json.dumps(_jsonable(scalar)), "quadrant_signs": "Q1 (+x,+y), Q2 (−x,+y), Q3 (−x,−y), Q4 (+x,−y)"}
        return xr.Dataset(data, coords=coords, attrs=attrs)

    @classmethod
    def from_xarray(cls, ds) -> "ChannelResponse":
        """The response back from :meth:`to_xarray` (arrays bit for bit; JSON metadata as JSON)."""
        poses = np.stack([np.asarray(ds[c].values, float) for c in POSE_COLUMNS], axis=1)
        kw: dict[str, Any] = {}
        meta = json.loads(ds.attrs.get("meta", "{}"))
        for name in ds.data_vars:
            v = np.asarray(ds[name].values)
            if name.startswith("meta."):
                meta[name.removeprefix("meta.")] = v
            else:
                kw[name] = v
        bin_s = float(ds.attrs.get("cir_bin_s", float("nan")))
        return cls(poses=poses, led_ids=[str(x) for x in ds["led"].values], meta=meta,
                   cir_bin_s=None if np.isnan(bin_s) else bin_s, engine=str(ds.attrs.get("engine", "analytic")),
                   rays_traced=int(ds.attrs.get("rays_traced", 0)), **kw)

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
                    "cir_bin_s": self.cir_bin_s, "meta": json.dumps(_jsonable(
                        {k: v for k, v in self.meta.items() if not isinstance(v, np.ndarray)}))}
        return df

    @classmethod
    def from_dataframe(cls, df) -> "ChannelResponse":
        """The response back from :meth:`to_dataframe` (every array field; scalar metadata)."""
        P = df.index.get_level_values("pose").nunique()
        leds = list(dict.fromkeys(df.index.get_level_values("led")))
        L, Q = len(leds), df.index.get_level_values("quadrant").nunique()
        df = df.sort_index(level="pose", sort_remaining=False)
        first = df.xs(leds[0], level="led").xs(df.index.get_level_values("quadrant")[0], level="quadrant")
        poses = np.stack([first[c].to_numpy() for c in POSE_COLUMNS], axis=1)
        kw: dict[str, Any] = {}
        meta = json.loads(df.attrs.get("meta", "{}"))
        groups: dict[str, list[tuple[int, str]]] = {}
        for c in df.columns:
            if c in POSE_COLUMNS or c == "status":
                continue
            head, _, tail = c.rpartition("_")
            if tail.isdigit() and head in ("multipath_w", "cir_w") or (tail.isdigit() and head.startswith("meta.")):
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
            if name.startswith("meta."):
                meta[name.removeprefix("meta.")] = a
            else:
                kw[name] = a
        status = np.vectorize(STATUS_CODE.get)(df["status"].to_numpy().reshape(P, L, Q)[:, :, 0]).astype(np.int8)
        return cls(poses=poses, led_ids=leds, status=status, meta=meta, cir_bin_s=df.attrs.get("cir_bin_s"),
                   engine=df.attrs.get("engine", "analytic"), rays_traced=int(df.attrs.get("rays_traced", 0)), **kw)


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj
