"""The hand-off type between engines and the signal chain: optical power per pose, LED and quadrant."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import dataclasses
import json

import numpy as np

from .geometry import POSE_COLUMNS, as_poses
from .sensor.qada import ratios

__all__ = ["ChannelResponse", "STATUS", "STATUS_CODE", "status_name", "DIMS", "UNITS"]

#: per (pose, LED) status codes; anything but ``ok`` means the LED gives no usable measurement
STATUS = {
    0: "ok",
    1: "behind",        # LED below the receiver's horizon (z_cam ≤ 0)
    2: "not_emitted",   # receiver outside the LED's emission pattern (I = 0)
    3: "outside_fov",   # LED above the horizon but the spot misses the diode
    4: "occluded",      # line of sight blocked by room geometry
}
STATUS_CODE = {v: k for k, v in STATUS.items()}


#: named dimensions of the array fields (a field not listed gets pose, led, quadrant and then
#: ``<field>_index`` for its further axes, so new fields convert without a change here)
DIMS = {"power_w": ("pose", "led", "quadrant"), "current_a": ("pose", "led", "quadrant"),
        "status": ("pose", "led"), "direct_w": ("pose", "led", "quadrant"),
        "multipath_w": ("pose", "led", "quadrant", "order"), "stderr_w": ("pose", "led", "quadrant"),
        "cir_w": ("pose", "led", "quadrant", "delay")}
#: unit of a name by its suffix
UNITS = {"_w": "W", "_a": "A", "_s": "s", "_m": "m", "_rad": "rad", "_deg": "deg"}
_ORDER = ("pose", "led", "quadrant")


def _unit(name: str) -> str:
    return next((u for suf, u in UNITS.items() if name.endswith(suf)), "1")


def status_name(code: np.ndarray) -> np.ndarray:
    return np.vectorize(STATUS.get, otypes=[object])(code)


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
    stderr_w         (P, L, Q) Monte Carlo standard error of ``power_w`` [W]; zeros if exact
    cir_w            (P, L, Q, T) power per delay bin [W], or None
    cir_bin_s        delay-bin width [s]; bin k spans [k, k+1)·cir_bin_s of path delay
    engine           ``"analytic"`` or ``"raytrace"``
    rays_traced      rays launched (ray tracer) [-]
    ===============  ===================================================================
    """

    poses: np.ndarray
    led_ids: list[str]
    power_w: np.ndarray
    current_a: np.ndarray
    status: np.ndarray
    direct_w: np.ndarray
    multipath_w: np.ndarray | None = None
    stderr_w: np.ndarray | None = None
    cir_w: np.ndarray | None = None
    cir_bin_s: float | None = None
    engine: str = "analytic"
    rays_traced: int = 0
    meta: dict[str, Any] = field(default_factory=dict)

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
        return ChannelResponse(self.poses[idx], list(self.led_ids), self.power_w[idx], self.current_a[idx],
                               self.status[idx], self.direct_w[idx], pick(self.multipath_w),
                               pick(self.stderr_w), pick(self.cir_w), self.cir_bin_s, self.engine,
                               self.rays_traced, dict(self.meta))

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
                    coords[d] = [f"Q{j + 1}" for j in range(v.shape[k])]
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
        idx = pd.MultiIndex.from_product([np.arange(P), list(self.led_ids), [f"Q{j + 1}" for j in range(Q)]],
                                         names=["pose", "led", "quadrant"])
        cols: dict[str, np.ndarray] = {}
        units: dict[str, str] = {}
        for i, c in enumerate(POSE_COLUMNS):
            cols[c] = np.repeat(self.poses[:, i], L * Q)
            units[c] = "m" if i < 3 else "rad"
        for name, (dims, v) in self._arrays().items():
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
        first = df.xs(leds[0], level="led").xs("Q1", level="quadrant")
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
        for name, parts in groups.items():
            if parts[0][0] < 0:
                a = df[parts[0][1]].to_numpy().reshape(P, L, Q)
                a = a[:, :, 0] if name in ("status",) else a
            else:
                a = np.stack([df[c].to_numpy() for _, c in sorted(parts)], axis=-1).reshape(P, L, Q, -1)
            if name.startswith("meta."):
                meta[name.removeprefix("meta.")] = a
            else:
                kw[name] = a
        codes = {v: k for k, v in STATUS.items()}
        status = np.vectorize(codes.get)(df["status"].to_numpy().reshape(P, L, Q)[:, :, 0]).astype(np.int8)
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
