"""The end-to-end path for a batch of poses: render → ratios → image points → PnP → errors.

``locate`` is the noise-free path (ratios read straight from the rendered powers); ``estimate``
puts the time-domain CDMA signal chain in between, with noise realizations that reuse one render.
"""
from __future__ import annotations

import os
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .channel import STATUS, STATUS_CODE, ChannelResponse
from pathlib import Path

from .config import QADA, Scene, load_scene
from .config.signal import SNR_REFERENCES
from .config.types import SNR_DB_RANGE
from .config.args import choice, count, finite, ids, points
from .config.resources import check_memory
from .engines import render
from .engines.analytic import los_geometry
from .engines.invariant import CHECKS
from .errors import InputError, OptionsError, ResourceError
from .estimate.imagepoints import INVERSES, SATURATION_SIGMAS, eq3, exact_inverse, image_sigma
from .estimate.pnp import solve_pnp
from .estimate.solvers import solver_names
from .estimate.roomaware import RESIDUAL_LIMIT, RoomModel, fit, judge, room_model, starts
from .geometry import POSE_COLUMNS, as_poses, pose_errors
from .sensor.qada import linear_range, ratio_stderr
from .signal import measure, predict_ratio_std
from .signal.chain import REASON_CODE, REASONS, Measurement
from .signal.frontend import channel_steps
from .signal.noise import BLOCK

__all__ = ["image_points", "solve", "locate", "estimate", "Estimate", "Estimates", "RoomAwareFit", "summarize", "pose_json",
           "INVERSES", "pnp_limits", "linear_leds",
           "RMS_SIGMAS", "RMS_FLOOR", "VOLUME_MARGIN", "MAX_REALIZATIONS", "MAX_SIGNAL_SAMPLES", "signal_samples",
           "check_signal_work"]

NOISE_MODES = ("snr", "physical", "none")
RATIO_RULES = ("peak-lag", "paper-max")

#: the sanity limits of a pose (:func:`pnp_limits`)
RMS_SIGMAS = 10.0      # reprojection limit in units of the measured image-point noise [-]
RMS_FLOOR = 0.2        # ... and never below this fraction of the calibrated half side (l/2)·λ [-]
VOLUME_MARGIN = 3.0    # plausible volume: the LED box grown by this many LED heights [-]
#: most noise realizations per pose in one call
MAX_REALIZATIONS = 1_000_000
#: most record samples the signal chain computes in one call (:func:`check_signal_work`): at the
#: measured 4.5e-8 s per sample on two cores (441 poses × 1000 realizations, 9e8 samples: 40 s),
#: about 3 min; 20 000 poses × 200 realizations (8e9) would take six
MAX_SIGNAL_SAMPLES = 4e9


def pnp_limits(scene: Scene, image_points: np.ndarray | None = None) -> dict[str, Any]:
    """The sanity limits a pose must pass to be ``ok`` (:func:`~qadasim.estimate.pnp.solve_pnp`'s
    ``max_rms``, ``bounds`` and ``max_image``), from the scene and the measured image points.

    * ``max_image``: the largest |x_r| the receiver can produce, where the spot still touches the
      diode, h_cal/h_ap · (r + l/√2 + |offset|), and never below eq. (3)'s own range
      (l/2)·λ·(1 + |δ|) + |c| [m]. Points beyond it (e.g. given in mm instead of m) are refused.
    * ``max_rms`` (P, R): the RMS reprojection residual on the sensor may reach ``RMS_SIGMAS`` ×
      the image-point noise σ̂ measured over the realizations of each pose (RMS over its LEDs and
      axes; 0 with one realization or without noise), and never less than ``RMS_FLOOR`` × (l/2)·λ:
      at 10 σ̂ a correct pose is refused with probability e⁻¹⁰⁰ (χ² with 2n − 6 degrees of
      freedom), and the floor leaves the model's own inconsistency (saturated eq. (3) points,
      ≤ 0.2 mm on the bundled grid) alone while refusing poses that do not fit their points.
    * ``bounds``: the box of the LEDs grown by ``VOLUME_MARGIN`` × H on every side (H: the LEDs'
      mean height above the scene's pose grid), and capped at the highest LED when every LED
      points downwards (a receiver above them sees no light). It is deliberately wider than any
      room: the multipath bias of a room puts estimates metres below its floor, and that is a
      finding to report, not a failed pose.
    """
    cal = scene.calibration
    half = 0.5 * cal.side * cal.focal_scale
    eq3_range = half * (1 + abs(cal.skew_rad)) + float(np.hypot(*cal.center))
    out: dict[str, Any] = {}
    rcv = scene.receiver
    if isinstance(rcv, QADA):
        a = rcv.aperture
        reach = rcv.diode.radius + a.reach + float(np.hypot(*a.offset))
        out["max_image"] = max(cal.height / a.height * reach, eq3_range)
    floor = RMS_FLOOR * half
    if image_points is not None:
        xr = np.asarray(image_points, float)            # (P, R, L, 2)
        sig = np.zeros(xr.shape[0])
        if xr.shape[1] >= 2:
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                sig = np.sqrt(np.nanmean(np.nanvar(xr, axis=1), axis=(1, 2)))
            sig = np.nan_to_num(sig)
        out["max_rms"] = np.broadcast_to(np.maximum(RMS_SIGMAS * sig, floor)[:, None], xr.shape[:2])
    else:
        out["max_rms"] = floor
    led = scene.led_positions
    H = float(led[:, 2].mean() - scene.grid.z_m)
    if H <= 0:
        H = max(float(np.ptp(led, axis=0).max()), 1.0)
    lo, hi = led.min(0) - VOLUME_MARGIN * H, led.max(0) + VOLUME_MARGIN * H
    if all(l.pointing[2] < 0 for l in scene.leds):
        hi[2] = led[:, 2].max()
    out["bounds"] = (lo, hi)
    return out


def _need_qada(scene: Scene, what: str) -> None:
    if not isinstance(scene.receiver, QADA):
        raise InputError(f"receiver: a {scene.receiver.type} gives one signal per LED and no image points; "
                         f"{what} needs a QADA receiver (receiver.type = 'qada'); render and channel give its "
                         "power and channel gains")


def _no_options_with_response(response, render_options: dict) -> None:
    if response is not None and render_options:
        raise OptionsError(f"{next(iter(render_options))}: an engine option has no effect when a rendered "
                           "response is given")


def _algorithms(algorithm) -> list[str]:
    algs = [algorithm] if isinstance(algorithm, str) else algorithm
    names = solver_names()
    if not isinstance(algs, (list, tuple)) or not algs:
        raise OptionsError(f"algorithm: must be one of {', '.join(names)} or a list of them, got {algorithm!r}")
    if len(set(algs)) != len(algs):
        raise InputError(f"algorithm: {list(algs)} names an algorithm twice")
    return [choice("algorithm", a, names) for a in algs]


def _signal_bytes(scene: Scene, P: int, R: int, L: int) -> float:
    """Peak memory of the signal chain and the solvers for P poses × R realizations [bytes]:
    the per-realization results (~200 B per pose, realization and LED), and the records of the
    blocks in flight (noise spectrum and time record, 16 B per sample, one block per thread)."""
    s = scene.signal
    n = s.code.length * s.samples_per_chip * s.periods
    threads = max(1, len(os.sched_getaffinity(0))) if hasattr(os, "sched_getaffinity") else 1
    return 200.0 * P * R * L + 16.0 * 3 * n * min(R, BLOCK) * threads + 2 * 16 * 3 * L * n * 16


def signal_samples(scene: Scene, P: int, R: int) -> float:
    """Record samples the signal chain computes for P poses × R realizations [-]: one record of
    code length × samples per chip × periods per (pose, realization)."""
    s = scene.signal
    return float(P) * R * s.code.length * s.samples_per_chip * s.periods


def check_signal_work(scene: Scene, P: int, R: int) -> None:
    """Refuse a signal-chain call beyond :data:`MAX_SIGNAL_SAMPLES` or this machine's memory,
    before the render: the message names the arguments to lower."""
    n = signal_samples(scene, P, R)
    if n > MAX_SIGNAL_SAMPLES:
        raise ResourceError(f"poses/realizations: {P:,} poses × {R:,} realizations would compute about {n:.2g} "
                            f"record samples, beyond the bound of {MAX_SIGNAL_SAMPLES:.0e} per call (minutes on "
                            "two cores); split the poses over several calls (pose_ids keeps the noise the same) "
                            "(a study: lower chunk_poses)")
    check_memory(_signal_bytes(scene, P, R, len(scene.leds)), f"estimate ({P} poses × {R} realizations)",
                 "lower the realizations, the poses per call, or signal.samples_per_chip / periods")


def _response(response, scene: Scene, truth: np.ndarray) -> ChannelResponse:
    """A ``response=`` given to locate/estimate must be a render of this scene's LEDs and receiver
    at these poses: one of another scene or pose count would give errors against the wrong truth."""
    if not isinstance(response, ChannelResponse):
        raise OptionsError(f"response: a ChannelResponse (from render), got {type(response).__name__}")
    if response.led_ids != scene.led_ids or response.n_quadrants != scene.receiver.quadrants:
        raise InputError(f"response: rendered for LEDs {response.led_ids} and {response.n_quadrants} elements, "
                         f"but the scene has LEDs {scene.led_ids} and {scene.receiver.quadrants}: render it with this scene")
    if response.led_power_w is not None and not np.allclose(response.led_power_w, [l.power_w for l in scene.leds]):
        raise InputError("response: rendered with other LED powers than this scene's: render it with this scene")
    if response.poses.shape != truth.shape:
        raise InputError(f"response: rendered at {response.n_poses} poses, but {len(truth)} poses are given")
    off = ~np.all(np.isclose(response.poses, truth, rtol=0, atol=1e-12), axis=1)
    if off.any():
        raise InputError(f"response: rendered at other poses than those given (pose {int(np.flatnonzero(off)[0])} "
                         "differs)")
    return response


def _room_arg(model):
    """``room_model`` as given: None, a scene (or its path or bundled name) or a RoomModel."""
    if model is not None and not isinstance(model, (Scene, RoomModel, str, Path)):
        raise OptionsError(f"room_model: an assumed room (a Scene, a path, a bundled scene name or a RoomModel), "
                           f"got {type(model).__name__}")
    return model


def image_points(scene: Scene, px: np.ndarray, py: np.ndarray, inverse: str = "eq3") -> tuple[np.ndarray, np.ndarray]:
    """Image points (..., 2) [m] from ratios, by eq. (3) or the exact inverse of the analytic model.

    Returns the points and a bool mask of the ones that are determined.
    """
    _need_qada(scene, "image points")
    px, py = (points(n, v, None, "(…, L)", finite=False) for n, v in (("px", px), ("py", py)))
    if inverse == "eq3":
        xr = eq3(px, py, scene.calibration)
        return xr, np.all(np.isfinite(xr), axis=-1)
    if inverse == "exact":
        return exact_inverse(px, py, scene.receiver, scene.calibration)
    raise InputError(f"inverse: unknown {inverse!r}; choose one of {INVERSES}")


@dataclass(frozen=True)
class RoomAwareFit:
    """How the room-aware fit went over a batch: the assumed room, the fits that did not converge
    and those with too few LEDs; ``reprojection_rms`` then holds the RMS ratio residual [-]."""

    room: str
    not_converged: int
    too_few_leds: int

    def to_json(self) -> dict[str, Any]:
        return {"room": self.room, "not_converged": self.not_converged, "too_few_leds": self.too_few_leds,
                "residual": "RMS ratio residual [-]"}


@dataclass
class Estimate:
    """Pose estimates of one algorithm for P poses × R realizations.

    ================  ===============================================================
    truth             (P, 6) true poses [m, rad]
    poses             (P, R, 6) estimates [m, rad], NaN where not ok
    ok                (P, R) bool
    reason            (P, R) str, ``"ok"`` or why no pose was produced
    errors            dict of (P, R) arrays from :func:`qadasim.geometry.pose_errors`
    detected          (P, R, L) LEDs detected (signal chain) or rendered ok (noise-free)
    image_points      (P, R, L, 2) [m]
    reprojection_rms  (P, R) RMS reprojection residual on the sensor [m] (room-aware fit:
                      the RMS ratio residual [-])
    algorithm         the solver's name (:func:`~qadasim.estimate.solvers.solver_names`)
    led_ids           the L LED ids
    engine            the engine that rendered the light
    inverse           ratios → image points: ``"eq3"`` or ``"exact"``
    noise             the noise mode (``"none"``: noise-free, the rendered ratios)
    room_aware        the room-aware fit that replaced PnP, or None
    nonlinear         (P, L) the LED is seen but its spot, at the true pose, leaves the linear
                      range (it saturates a quadrant pair or the diode's edge cuts it:
                      :func:`~qadasim.sensor.qada.linear_range`), or None (a mesh hole: no
                      known outline)
    ================  ===============================================================
    """

    truth: np.ndarray
    poses: np.ndarray
    ok: np.ndarray
    reason: np.ndarray
    errors: dict[str, np.ndarray]
    detected: np.ndarray
    image_points: np.ndarray
    reprojection_rms: np.ndarray
    algorithm: str
    led_ids: list[str] = field(default_factory=list)
    engine: str = "analytic"
    inverse: str = "eq3"
    noise: str = "none"
    room_aware: RoomAwareFit | None = None
    nonlinear: np.ndarray | None = None

    @property
    def fit(self) -> str:
        """What produced the poses: ``"room-aware fit"`` or the PnP solver's name."""
        return "room-aware fit" if self.room_aware is not None else self.algorithm

    def to_json(self) -> dict[str, Any]:
        """JSON-ready (README, "estimate JSON"): the algorithm, engine and inverse, and per pose its
        truth and per realization ``ok``, ``reason``, the estimate and its error (None when not
        ok), the reprojection residual and the LEDs detected; positions in m, angles in degrees."""
        P, R = self.ok.shape
        ids = self.led_ids or [str(k) for k in range(self.detected.shape[-1])]
        det = np.broadcast_to(self.detected, (P, R, len(ids)))
        poses = []
        for i in range(P):
            reals = []
            for j in range(R):
                ok = bool(self.ok[i, j])
                reals.append({"ok": ok, "reason": str(self.reason[i, j]),
                              "estimate": pose_json(self.poses[i, j]) if ok else None,
                              "error": _error_json(self.errors, i, j) if ok else None,
                              "reprojection_rms_m": _num(self.reprojection_rms[i, j]),
                              "leds_detected": [ids[k] for k in np.flatnonzero(det[i, j])]})
            rec = {"truth": pose_json(self.truth[i]), "realizations": reals}
            if self.nonlinear is not None:
                rec["leds_outside_linear_range"] = [ids[k] for k in np.flatnonzero(self.nonlinear[i])]
            poses.append(rec)
        return {"algorithm": self.algorithm, "engine": self.engine, "inverse": self.inverse, "poses": poses}

    def to_xarray(self):
        """The estimates as an :class:`xarray.Dataset` with dims ``pose``, ``realization``, ``led``,
        ``axis`` (x_r, y_r) and ``component`` (x … gamma): ``truth``, ``estimate`` [m, rad], the
        errors ``error_<x|…|position|rotation>``, ``ok``, ``reason``, ``detected``,
        ``image_points`` [m], ``reprojection_rms`` [m]; units in attributes."""
        import xarray as xr

        P, R = self.ok.shape
        L = self.detected.shape[-1]
        units = lambda k: "m" if k in ("x", "y", "z", "position") else "rad"
        data = {"truth": (("pose", "component"), self.truth, {"units": "m (x, y, z), rad (alpha, beta, gamma)"}),
                "estimate": (("pose", "realization", "component"), self.poses,
                             {"units": "m (x, y, z), rad (alpha, beta, gamma)"}),
                "ok": (("pose", "realization"), self.ok), "reason": (("pose", "realization"), self.reason.astype(str)),
                "detected": (("pose", "realization", "led"), np.broadcast_to(self.detected, (P, R, L))),
                "image_points": (("pose", "realization", "led", "axis"), np.broadcast_to(self.image_points, (P, R, L, 2)),
                                 {"units": "m"}),
                "reprojection_rms": (("pose", "realization"), self.reprojection_rms,
                                     {"units": "1 (RMS ratio residual)" if self.room_aware else "m"})}
        for k, v in self.errors.items():
            data[f"error_{k}"] = (("pose", "realization"), v, {"units": units(k), "definition": "estimate − truth"})
        led = list(self.led_ids) if len(self.led_ids) == L else list(range(L))
        attrs = {"algorithm": self.algorithm, "fit": self.fit, "engine": self.engine, "inverse": self.inverse,
                 "noise": self.noise}
        return xr.Dataset(data, coords={"pose": np.arange(P), "realization": np.arange(R), "led": led,
                                        "axis": ["x_r", "y_r"], "component": list(POSE_COLUMNS)}, attrs=attrs)

    def to_dataframe(self):
        """One row per (pose, realization) (a :class:`pandas.DataFrame`): the truth ``<c>_true``, the
        estimate ``<c>``, the errors ``err_<c>`` (c in x … gamma, position, rotation), ``ok``,
        ``reason``, ``n_detected``, ``reprojection_rms``; angles in rad, units in
        ``df.attrs["units"]``."""
        import pandas as pd

        P, R = self.ok.shape
        idx = pd.MultiIndex.from_product([np.arange(P), np.arange(R)], names=["pose", "realization"])
        cols: dict[str, Any] = {}
        units: dict[str, str] = {}
        for i, c in enumerate(POSE_COLUMNS):
            cols[f"{c}_true"] = np.repeat(self.truth[:, i], R)
            cols[c] = self.poses[..., i].reshape(-1)
            units[f"{c}_true"] = units[c] = "m" if i < 3 else "rad"
        for k, v in self.errors.items():
            cols[f"err_{k}"] = v.reshape(-1)
            units[f"err_{k}"] = "m" if k in ("x", "y", "z", "position") else "rad"
        cols["ok"] = self.ok.reshape(-1)
        cols["reason"] = self.reason.astype(str).reshape(-1)
        cols["n_detected"] = np.broadcast_to(self.detected, (P, R, self.detected.shape[-1])).sum(-1).reshape(-1)
        cols["reprojection_rms"] = self.reprojection_rms.reshape(-1)
        df = pd.DataFrame(cols, index=idx)
        df.attrs = {"units": units, "algorithm": self.algorithm}
        return df


def pose_json(p) -> dict[str, float]:
    """A pose (6,) [m, rad] as JSON: x, y, z [m] and the angles in degrees."""
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2]), "alpha_deg": float(np.degrees(p[3])),
            "beta_deg": float(np.degrees(p[4])), "gamma_deg": float(np.degrees(p[5]))}


def _num(v) -> float | None:
    v = float(v)
    return None if np.isnan(v) else v


def _error_json(errs: dict, i: int, j: int) -> dict[str, float | None]:
    d = {f"{k}_m": _num(errs[k][i, j]) for k in ("x", "y", "z", "position")}
    return d | {f"{k}_deg": _num(np.degrees(errs[k][i, j])) for k in ("alpha", "beta", "gamma", "rotation")}


def _one(name: str):
    """A field of the set's one estimate (an AttributeError naming the algorithms if it holds several)."""
    def get(self: "Estimates"):
        return getattr(self.only(), name)
    get.__doc__ = f"``{name}`` of the one estimate (:meth:`Estimates.only`)."
    return property(get)


@dataclass(frozen=True)
class Estimates(Mapping):
    """What :func:`estimate` and :func:`locate` return: one :class:`Estimate` per algorithm (a
    mapping algorithm → Estimate, in the order asked for), from one measurement of one render.

    ===========  ====================================================================
    estimates    algorithm → :class:`Estimate`
    truth        (P, 6) true poses [m, rad]
    response     the rendered :class:`~qadasim.channel.ChannelResponse`
    measurement  the signal chain's :class:`~qadasim.signal.chain.Measurement`; None for
                 :func:`locate` (noise-free: the rendered ratios)
    ===========  ====================================================================

    With one algorithm, the set's ``poses``, ``ok``, ``reason``, ``errors``, ``detected``,
    ``image_points``, ``reprojection_rms`` and ``algorithm`` are that estimate's
    (``estimate(scene, poses).errors``); with several, index it: ``est["lm"].errors``.
    """

    estimates: dict[str, Estimate]
    truth: np.ndarray
    response: ChannelResponse
    measurement: Measurement | None = None

    def __getitem__(self, algorithm: str) -> Estimate:
        try:
            return self.estimates[algorithm]
        except KeyError:
            raise KeyError(f"{algorithm!r}: not estimated here (algorithms: {', '.join(self.estimates)})") from None

    def __iter__(self):
        return iter(self.estimates)

    def __len__(self) -> int:
        return len(self.estimates)

    @property
    def algorithms(self) -> list[str]:
        return list(self.estimates)

    def only(self) -> Estimate:
        """The one estimate of a single-algorithm set."""
        if len(self.estimates) != 1:
            raise AttributeError(f"this set holds the algorithms {', '.join(self.estimates)}: index it, "
                                 "e.g. est['lm'].errors")
        return next(iter(self.estimates.values()))

    poses = _one("poses")
    ok = _one("ok")
    reason = _one("reason")
    errors = _one("errors")
    detected = _one("detected")
    image_points = _one("image_points")
    reprojection_rms = _one("reprojection_rms")
    algorithm = _one("algorithm")
    engine = _one("engine")
    inverse = _one("inverse")
    noise = _one("noise")
    room_aware = _one("room_aware")

    def to_dataframe(self):
        """The estimates of every algorithm as one table (:meth:`Estimate.to_dataframe`, an
        ``algorithm`` level first in the index)."""
        import pandas as pd

        df = pd.concat({a: e.to_dataframe() for a, e in self.estimates.items()}, names=["algorithm"])
        df.attrs = {"units": next(iter(self.estimates.values())).to_dataframe().attrs["units"],
                    "algorithms": self.algorithms}
        return df

    def to_xarray(self):
        """The estimates of every algorithm as one :class:`xarray.Dataset` (:meth:`Estimate.to_xarray`,
        an ``algorithm`` dim first)."""
        import pandas as pd
        import xarray as xr

        parts = [e.to_xarray() for e in self.estimates.values()]
        shared = ("truth", "detected", "image_points")         # one measurement feeds every algorithm
        own = [k for k in parts[0].data_vars if k not in shared]
        return xr.concat(parts, dim=pd.Index(self.algorithms, name="algorithm", dtype=object), data_vars=own,
                         coords="minimal", compat="equals", combine_attrs="drop")


def _solve(scene: Scene, truth: np.ndarray, xr: np.ndarray, valid: np.ndarray, algorithm: str,
           reasons_in: np.ndarray | None = None, led_positions: np.ndarray | None = None, refine: bool = False,
           sigma: np.ndarray | None = None) -> dict:
    P, R, L = xr.shape[:3]
    pts = scene.led_positions if led_positions is None else led_positions
    pts = np.broadcast_to(pts, (P, R, L, 3)).reshape(P * R, L, 3)
    lim = pnp_limits(scene, xr)
    lim["max_rms"] = np.asarray(lim["max_rms"]).reshape(P * R)
    sig = None if sigma is None else np.broadcast_to(sigma, (P, R, L, 2)).reshape(P * R, L, 2)
    res = solve_pnp(pts, xr.reshape(P * R, L, 2), scene.calibration.height, algorithm,
                    mask=valid.reshape(P * R, L), refine=refine, sigma=sig, **lim)
    est = res.poses.reshape(P, R, 6)
    err = pose_errors(est.reshape(-1, 6), np.repeat(truth, R, axis=0))
    reason = res.reason.reshape(P, R).astype(object)
    if reasons_in is not None:  # say why LEDs were missing, not just that points were too few
        missing = ~res.ok.reshape(P, R) & (reasons_in != "")
        reason = np.where(missing, reasons_in + "; " + reason, reason)
    return dict(poses=est, ok=res.ok.reshape(P, R), reason=reason,
                errors={k: v.reshape(P, R) for k, v in err.items()},
                reprojection_rms=res.reprojection_rms.reshape(P, R))


def solve(scene: Scene, image_points: np.ndarray, valid: np.ndarray, algorithm: str = "ippe",
          truth: np.ndarray | None = None, led_positions: np.ndarray | None = None, refine: bool = False) -> Estimate:
    """PnP on image points with the scene's LEDs and calibration (h_ap).

    ==============  ==================================================================
    image_points    (P, L, 2) or (P, R, L, 2) image points, eq. (4) convention [m]
    valid           (P, L) or (P, R, L) bool: the points to use
    algorithm       a solver's name (:func:`~qadasim.estimate.solvers.solver_names`)
    truth           (P, 6) true poses for the errors [m, rad] (default: none, errors NaN)
    led_positions   (P, R, L, 3) LED positions the solver believes [m] (default: the scene's)
    refine          polish every solver's pose by Levenberg–Marquardt
    returns         :class:`Estimate` with R = 1 for (P, L, 2) input
    ==============  ==================================================================
    """
    scene = load_scene(scene)
    algorithm = choice("algorithm", algorithm, solver_names())
    L = len(scene.leds)
    xr = points("image_points", image_points, None, f"(P, {L}, 2) or (P, R, {L}, 2)", finite=False)
    if xr.ndim == 3:
        xr = xr[:, None]
    if xr.ndim != 4 or xr.shape[2:] != (L, 2):
        raise InputError(f"image_points: expected shape (P, {L}, 2) or (P, R, {L}, 2), got {xr.shape}")
    P, R = xr.shape[:2]
    valid = np.asarray(valid, bool)
    valid = points("valid", valid[:, None] if valid.ndim == 2 else valid, (P, R, L),
                   f"(P, {L}) or (P, R, {L})").astype(bool)
    truth = np.full((P, 6), np.nan) if truth is None else as_poses(truth)
    if len(truth) != P:
        raise InputError(f"truth: {len(truth)} poses for {P} sets of image points")
    if led_positions is not None:
        led_positions = points("led_positions", led_positions, (P, R, L, 3), f"(P, R, {L}, 3)")
    out = _solve(scene, truth, xr, valid, algorithm, None, led_positions, refine)
    return Estimate(truth=truth, detected=valid, image_points=xr, algorithm=algorithm, led_ids=scene.led_ids, **out)


def _room(scene: Scene, model, truth: np.ndarray) -> RoomModel | None:
    if model is None or isinstance(model, RoomModel):
        return model
    return room_model(scene, model, poses=truth)


#: fewest LEDs the room-aware fit accepts (6 unknowns, 2 ratios per LED)
MIN_FIT_LEDS = 3


def _solve_room(scene: Scene, truth: np.ndarray, px: np.ndarray, py: np.ndarray, valid: np.ndarray,
                model: RoomModel, reasons_in: np.ndarray | None = None, sigma=0.0) -> tuple[dict, RoomAwareFit]:
    """The pose that makes the assumed room's forward model (direct and reflected light) give
    the measured ratios (:func:`qadasim.estimate.roomaware.fit`), from the nearest pose of its
    start table. A fit that does not converge, or with too few LEDs, is reported, not a pose;
    ``reasons_in`` (P, R) says why LEDs were missing ('L1 clipped'), as the PnP path does.
    A fit whose ratio residual the expected noise ``sigma`` (scalar or (P, L, 2); 0 noise-free)
    does not explain is ``poor_fit`` (:func:`qadasim.estimate.roomaware.judge`: χ², false-alarm
    rate 1e-3): the room model is not the room, or the pose is outside what it describes."""
    P, R, L = px.shape
    pm = np.stack([px, py], axis=-1).reshape(P * R, L, 2)
    v = (valid & np.isfinite(px) & np.isfinite(py)).reshape(P * R, L)
    est, conv, rms = fit(model, pm, v, starts(model, pm, v))
    # a fit left well above the batch's typical residual sat in a local minimum: try the next starts
    for rank in (1, 2):
        again = np.flatnonzero(~(rms <= 3 * np.nanmedian(rms) + 1e-9))          # NaN: retry too
        if not len(again):
            break
        e2, c2, r2 = fit(model, pm[again], v[again], starts(model, pm[again], v[again], rank))
        better = r2 < rms[again]
        i = again[better]
        est[i], conv[i], rms[i] = e2[better], c2[better], r2[better]
    few = v.sum(1) < MIN_FIT_LEDS
    unexplained = ~(rms < RESIDUAL_LIMIT)                 # NaN too
    ok = conv & ~few & ~unexplained & np.all(np.isfinite(est), axis=1)
    reason = np.where(few, f"fewer than {MIN_FIT_LEDS} LEDs detected",
                      np.where(ok, "ok", np.where(conv & unexplained, "the room model explains none of the ratios",
                                                  "room-aware fit did not converge"))).astype(object)
    sig = np.asarray(sigma, float)
    sig = np.broadcast_to(sig[:, None], (P, R, L, 2)).reshape(P * R, L, 2) if sig.ndim else sig
    poor, poor_why = judge(model, np.where(ok[:, None], est, np.nan), pm, v, sig)
    # a fit the noise does not explain may sit in a local minimum: the next starts before giving up
    for rank in (3, 4, 5):
        again = np.flatnonzero(ok & poor)
        if not len(again):
            break
        e2, c2, r2 = fit(model, pm[again], v[again], starts(model, pm[again], v[again], rank))
        p2, w2 = judge(model, np.where(c2[:, None], e2, np.nan), pm[again], v[again],
                       sig[again] if np.ndim(sig) else sig)
        fixed = c2 & ~p2 & np.all(np.isfinite(e2), axis=1)
        i = again[fixed]
        est[i], rms[i], poor[i] = e2[fixed], r2[fixed], False
    reason = np.where(ok & poor, poor_why, reason).astype(object)
    ok &= ~poor
    if reasons_in is not None:  # say why LEDs were missing (clipped, undetected …), not just that too few were left
        why = np.broadcast_to(reasons_in, (P, R)).reshape(P * R)
        missing = ~ok & (why != "")
        reason = np.where(missing, why + "; " + reason, reason)
    est = np.where(ok[:, None], est, np.nan)
    err = pose_errors(est, np.repeat(truth, R, axis=0))
    sol = dict(poses=est.reshape(P, R, 6), ok=ok.reshape(P, R), reason=reason.reshape(P, R),
               errors={k: e.reshape(P, R) for k, e in err.items()}, reprojection_rms=rms.reshape(P, R))
    return sol, RoomAwareFit(room=model.name, not_converged=int((~conv & ~few).sum()), too_few_leds=int(few.sum()))


def _saturated_ratios(scene: Scene, resp: ChannelResponse, m: Measurement) -> np.ndarray:
    """(P, R, L) ratios within ``SATURATION_SIGMAS`` quantization errors of ±1 (either side): the ADC turns a
    saturated p = 1 (the spot no longer straddles the gap) into 0.99996, which the inverse would
    take for a straddling spot and PnP for a point (a pose 2.7 m off, reported ok). The error is the
    quantization of the difference channel correlated over N samples with a reference of mean
    square ½, σ_q = Δ_lr / √(12 · N/2) / a_sum. Noise beyond it is not counted: at 10 dB it would
    refuse every LED with |p| > 0.85, and the residual test (``residual_test``) judges those fits;
    a noisy saturated ratio is therefore only caught when it lands within σ_q of ±1."""
    px, py = np.asarray(m.px, float), np.asarray(m.py, float)
    s = m.settings
    if resp.n_quadrants != 4 or not s.adc.enabled:
        return np.zeros(px.shape, bool)
    n = s.code.length * s.samples_per_chip * s.periods
    with np.errstate(divide="ignore", invalid="ignore"):
        sq = channel_steps(s, 3)[1] / np.sqrt(12 * 0.5 * n) / np.abs(np.asarray(m.amplitude, float))
    tol = SATURATION_SIGMAS * np.nan_to_num(sq, nan=0.0, posinf=0.0)
    # two-sided: a noisy ratio beyond ±1 is a straddling spot plus noise as often as a saturated one, and
    # eq. (3) extrapolates it as it always did; only the quantized ±1 itself is told apart
    with np.errstate(invalid="ignore"):
        return (((np.abs(np.abs(px) - 1.0) <= tol) | (np.abs(np.abs(py) - 1.0) <= tol))
                & np.isfinite(px) & np.isfinite(py))


def _led_reasons(scene: Scene, codes: np.ndarray, names: dict[int, str]) -> np.ndarray:
    """Per (…, L) code array → per-(…) string 'L1 behind, L3 undetected' ('' when all fine)."""
    ids = scene.led_ids
    flat = codes.reshape(-1, codes.shape[-1])
    out = np.array([", ".join(f"{ids[k]} {names[int(c)]}" for k, c in enumerate(row) if c != 0)
                    for row in flat], dtype=object)
    return out.reshape(codes.shape[:-1])


def _render_failures(resp: ChannelResponse, reason: np.ndarray) -> tuple[np.ndarray, dict[int, str]]:
    """The signal chain's reason codes (P, R, L) with ``not_rendered`` replaced by the render's
    status where the response failed the conservation invariant (:mod:`qadasim.engines.invariant`:
    the reason then says which check, not only that the LED was not rendered), and their names."""
    broken = np.isin(resp.status, [STATUS_CODE[c] for c in CHECKS])
    if not broken.any():
        return reason, REASONS
    off = max(REASONS) + 1
    codes = np.where(broken[:, None, :] & (reason == REASON_CODE["not_rendered"]),
                     off + resp.status[:, None, :].astype(np.int64), reason)
    return codes, {**REASONS, **{off + k: v for k, v in STATUS.items()}}


def _estimates(scene: Scene, truth: np.ndarray, resp: ChannelResponse, algs: list[str], inverse: str,
               px: np.ndarray, py: np.ndarray, detected: np.ndarray, why: np.ndarray, noise: str,
               room_model=None, led_positions: np.ndarray | None = None,
               measurement: Measurement | None = None, residual_test: bool = False) -> Estimates:
    """Ratios (P, R, L) → image points → every algorithm's poses (or the one room-aware fit)."""
    xr, valid = image_points(scene, px, py, inverse)
    valid &= detected
    model = _room(scene, room_model, truth)
    linear = linear_leds(scene, truth)
    common = dict(truth=truth, detected=detected, led_ids=scene.led_ids, engine=resp.engine, inverse=inverse,
                  noise=noise, nonlinear=None if linear is None else resp.ok & ~linear)
    out: dict[str, Estimate] = {}
    sigma_p = None                           # the chain's predicted ratio noise (P, L, 2); None noise-free
    if (measurement is not None and measurement.settings.noise.mode != "none" and resp.n_quadrants == 4
            and (model is not None or residual_test)):
        ms = measurement.settings
        sigma_p = np.stack(predict_ratio_std(resp, scene, ms.noise.snr_db if ms.noise.mode == "snr" else None,
                                             ms.noise.mode, ms.noise.snr_reference), -1)
    if sigma_p is None and model is not None and resp.n_quadrants == 4 and np.any(resp.stderr_w > 0):
        # noise-free: the truth's own Monte Carlo error (NaN where an LED gives no light: no test)
        sigma_p = np.nan_to_num(np.stack(ratio_stderr(resp.power_w, resp.stderr_w), -1), nan=0.0)
    if model is not None:      # one fit serves every algorithm name: it needs no PnP solver
        # exact truth (locate on an exact engine): the judge's numerical floor
        sol, info = _solve_room(scene, truth, px, py, detected, model, why, 0.0 if sigma_p is None else sigma_p)
        for alg in algs:
            out[alg] = Estimate(image_points=xr, algorithm=alg, room_aware=info, **common,
                                **dict(sol, errors=dict(sol["errors"])))
    else:
        # on request (``residual_test``), with noise: a pose whose reprojection residual its image
        # points' expected noise (and eq. (3)'s own tolerance) does not explain is poor_fit. Not by
        # default: there the residual is mostly the pinhole model's error (multipath, the plate),
        # which is what a study measures, and dropping those fits would bias its statistics low
        sig = None if sigma_p is None or not residual_test else image_sigma(
            px, py, sigma_p[:, None], scene.receiver, scene.calibration, inverse, xr)
        for alg in algs:
            out[alg] = Estimate(image_points=xr, algorithm=alg, **common,
                                **_solve(scene, truth, xr, valid, alg, why, led_positions, sigma=sig))
    return Estimates(estimates=out, truth=truth, response=resp, measurement=measurement)


def linear_leds(scene: Scene, poses: np.ndarray) -> np.ndarray | None:
    """(P, L) True where the LED's spot, at the pose, lies in the receiver's linear range (on the
    diode, straddling both gaps: :func:`~qadasim.sensor.qada.linear_range`); None where the hole
    has no known outline (a mesh aperture)."""
    if not scene.receiver.aperture.analytic:
        return None
    v, _, _ = los_geometry(scene, as_poses(poses))
    return linear_range(scene.receiver, v)


def locate(scene, poses, engine: str = "analytic", algorithm: str | list[str] = "ippe", inverse: str = "eq3",
           response: ChannelResponse | None = None, room_model=None, **render_options) -> Estimates:
    """Noise-free end-to-end estimate for each pose: :func:`estimate` with the rendered ratios
    instead of the signal chain (R = 1, ``measurement`` None). ``render_options`` go to
    :func:`~qadasim.engines.render` (engine options, checked there); ``room_model`` (an assumed
    room scene, or a :class:`~qadasim.estimate.roomaware.RoomModel`): fit the pose with its
    forward model (room-aware estimation)."""
    scene = load_scene(scene)
    _need_qada(scene, "locate")
    algs = _algorithms(algorithm)
    choice("inverse", inverse, INVERSES)
    truth = as_poses(poses)
    room_model = _room_arg(room_model)
    _no_options_with_response(response, render_options)
    resp = (_response(response, scene, truth) if response is not None
            else render(scene, truth, engine=engine, **render_options))
    px, py = resp.ratios()
    why = _led_reasons(scene, resp.status, STATUS)[:, None]
    return _estimates(scene, truth, resp, algs, inverse, px[:, None], py[:, None], resp.ok[:, None], why, "none",
                      room_model=room_model)


def estimate(scene, poses, engine: str = "analytic", algorithm: str | list[str] = "ippe", inverse: str = "eq3",
             realizations: int = 50, seed: int = 0, snr_db: float | None = None, noise: str | None = None,
             ratio_rule: str | None = None, pose_ids=None, response: ChannelResponse | None = None,
             led_positions: np.ndarray | None = None, snr_reference: str | None = None, room_model=None,
             on_record=None, gain_over=None, residual_test: bool = False, **render_options) -> Estimates:
    """Estimate with the CDMA signal chain: ``realizations`` noise draws per pose on one render.

    ============== ==================================================================
    scene          Scene or path
    poses          (P, 6) true poses [m, rad]
    algorithm      a solver's name, or a list of them (one measurement feeds all)
    inverse        ``"eq3"`` or ``"exact"`` (ratios → image points)
    realizations   noise realizations per pose
    seed           noise seed; with ``pose_ids`` (global pose indices) results do not depend
                   on how poses are batched
    snr_db, noise  override the scene's noise settings (and ``snr_reference``, what the SNR is
                   measured on: :mod:`qadasim.signal.noise`)
    led_positions  (P, R, L, 3) [m]: the LED positions the solver believes (perturbation
                   studies); the render always uses the scene's true positions
    room_model     an assumed room (scene, path, bundled name or
                   :class:`~qadasim.estimate.roomaware.RoomModel`): its predicted reflected
                   light is removed from the measured ratios (room-aware estimation)
    on_record      ``on_record(p, r0, records)`` gets the acquired records (the chain as built:
                   :func:`~qadasim.signal.chain.measure`), e.g. a
                   :class:`~qadasim.signal.recording.Recorder`
    gain_over      (N, 6) with ``signal.gain_poses = "call"``: the poses the automatic gain
                   covers besides the grid (default: ``poses``; a study passes all of its own)
    residual_test  PnP: a pose whose reprojection residual the expected noise does not explain
                   (χ², false-alarm rate 1e-3) is ``poor_fit`` (the room-aware fit is always judged)
    returns        :class:`Estimates`: one :class:`Estimate` per algorithm, the response and
                   the measurement
    ============== ==================================================================
    """
    scene = load_scene(scene)
    _need_qada(scene, "estimate")
    algs = _algorithms(algorithm)
    choice("inverse", inverse, INVERSES)
    realizations = count("realizations", realizations, 1, MAX_REALIZATIONS)
    seed = count("seed", seed, 0)
    snr_db = finite("snr_db", snr_db, optional=True)
    if snr_db is not None and not SNR_DB_RANGE[0] <= snr_db <= SNR_DB_RANGE[1]:
        raise OptionsError(f"snr_db: {snr_db:g} dB is outside {SNR_DB_RANGE[0]:g} … {SNR_DB_RANGE[1]:g} dB "
                           "(10^(SNR/10) would overflow or vanish)")
    choice("noise", noise, NOISE_MODES, optional=True)
    choice("ratio_rule", ratio_rule, RATIO_RULES, optional=True)
    choice("snr_reference", snr_reference, (*SNR_REFERENCES, "paper"), optional=True)
    truth = as_poses(poses)
    P, L = len(truth), len(scene.leds)
    if pose_ids is not None:
        pose_ids = ids("pose_ids", pose_ids, P)
    if led_positions is not None:
        led_positions = points("led_positions", led_positions, (P, realizations, L, 3), f"(P, R, {L}, 3)")
    room_model = _room_arg(room_model)
    check_signal_work(scene, P, realizations)
    _no_options_with_response(response, render_options)
    resp = (_response(response, scene, truth) if response is not None
            else render(scene, truth, engine=engine, **render_options))
    m = measure(resp, scene, realizations=realizations, seed=seed, pose_ids=pose_ids, snr_db=snr_db,
                noise=noise, ratio_rule=ratio_rule, snr_reference=snr_reference, on_record=on_record,
                gain_over=gain_over)
    codes, names = _render_failures(resp, np.asarray(m.reason_code))
    sat = _saturated_ratios(scene, resp, m)
    if sat.any():               # says why the LED was left out, as the chain's own reasons do
        off = max(names) + 1
        codes, names = np.where(sat & (codes == 0), off, codes), {**names, off: "saturated ratio"}
    why = _led_reasons(scene, codes, names)
    return _estimates(scene, truth, resp, algs, inverse, m.px, m.py, m.detected & ~sat, why, m.settings.noise.mode,
                      room_model=room_model, led_positions=led_positions, measurement=m,
                      residual_test=residual_test)


def summarize(est: Estimate | Estimates) -> dict[str, Any]:
    """Absolute-error statistics over all poses and realizations (JSON-ready) of an
    :class:`Estimate` (or a one-algorithm :class:`Estimates`).

    Positions in m, angles in degrees; ``rate`` is the fraction of realizations with a pose.
    """
    if isinstance(est, Estimates):
        est = est.only()
    if not isinstance(est, Estimate):
        raise OptionsError(f"est: summarize() needs an Estimate (from locate, estimate or solve), "
                           f"got {type(est).__name__}")
    out: dict[str, Any] = {"n": int(est.ok.size), "ok_rate": float(est.ok.mean()),
                           "detection_rate": float(est.detected.mean())}
    for k in (*POSE_COLUMNS, "position"):
        e = np.abs(est.errors[k][est.ok])
        unit = "m"
        if k in ("alpha", "beta", "gamma"):
            e, unit = np.degrees(e), "deg"
        key = f"{k}_{unit}" if unit == "deg" else f"{k}_m"
        if e.size == 0:
            out[key] = None
            continue
        out[key] = {"mean": float(e.mean()), "median": float(np.median(e)), "std": float(e.std(ddof=1)) if e.size > 1 else 0.0,
                    "p90": float(np.percentile(e, 90)), "max": float(e.max()),
                    "mean_stderr": float(e.std(ddof=1) / np.sqrt(e.size)) if e.size > 1 else None}
    return out
