"""The end-to-end path for a batch of poses: render → ratios → image points → PnP → errors.

``locate`` is the noise-free path (ratios read straight from the rendered powers); ``estimate``
puts the time-domain CDMA signal chain in between, with noise realizations that reuse one render.
"""
from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .channel import STATUS, ChannelResponse
from .config import QADA, Scene, load_scene
from .config.args import choice, count, finite
from .config.resources import check_memory
from .engines import render
from .errors import InputError, OptionsError
from .estimate.imagepoints import eq3, exact_inverse
from .estimate.pnp import ALGORITHMS, solve_pnp
from .estimate.roomaware import RESIDUAL_LIMIT, RoomModel, fit, room_model, starts
from .geometry import POSE_COLUMNS, as_poses, pose_errors
from .signal import measure
from .signal.chain import REASONS
from .signal.noise import BLOCK

__all__ = ["image_points", "solve", "locate", "estimate", "Estimate", "summarize", "INVERSES", "pnp_limits",
           "RMS_SIGMAS", "RMS_FLOOR", "VOLUME_MARGIN", "MAX_REALIZATIONS"]

INVERSES = ("eq3", "exact")
NOISE_MODES = ("snr", "physical", "none")
RATIO_RULES = ("peak-lag", "paper-max")

#: the sanity limits of a pose (:func:`pnp_limits`)
RMS_SIGMAS = 10.0      # reprojection limit in units of the measured image-point noise [-]
RMS_FLOOR = 0.2        # ... and never below this fraction of the calibrated half side (l/2)·λ [-]
VOLUME_MARGIN = 3.0    # plausible volume: the LED box grown by this many LED heights [-]
#: most noise realizations per pose in one call
MAX_REALIZATIONS = 1_000_000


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
        reach = rcv.diode.radius + a.side / np.sqrt(2) + float(np.hypot(*a.offset))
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
    if not isinstance(algs, (list, tuple)) or not algs:
        raise OptionsError(f"algorithm: must be one of {', '.join(ALGORITHMS)} or a list of them, got {algorithm!r}")
    return [choice("algorithm", a, ALGORITHMS) for a in algs]


def _signal_bytes(scene: Scene, P: int, R: int, L: int) -> float:
    """Peak memory of the signal chain and the solvers for P poses × R realizations [bytes]:
    the per-realization results (~200 B per pose, realization and LED), and the records of the
    blocks in flight (noise spectrum and time record, 16 B per sample, one block per thread)."""
    s = scene.signal
    n = s.code.length * s.samples_per_chip * s.periods
    threads = max(1, len(os.sched_getaffinity(0))) if hasattr(os, "sched_getaffinity") else 1
    return 200.0 * P * R * L + 16.0 * 3 * n * min(R, BLOCK) * threads + 2 * 16 * 3 * L * n * 16


def image_points(scene: Scene, px: np.ndarray, py: np.ndarray, inverse: str = "eq3") -> tuple[np.ndarray, np.ndarray]:
    """Image points (..., 2) [m] from ratios, by eq. (3) or the exact inverse of the analytic model.

    Returns the points and a bool mask of the ones that are determined.
    """
    _need_qada(scene, "image points")
    if inverse == "eq3":
        xr = eq3(px, py, scene.calibration)
        return xr, np.all(np.isfinite(xr), axis=-1)
    if inverse == "exact":
        return exact_inverse(px, py, scene.receiver, scene.calibration)
    raise ValueError(f"inverse: unknown {inverse!r}; choose one of {INVERSES}")


@dataclass
class Estimate:
    """Pose estimates for P poses × R realizations.

    ============  ===============================================================
    truth         (P, 6) true poses [m, rad]
    poses         (P, R, 6) estimates [m, rad], NaN where not ok
    ok            (P, R) bool
    reason        (P, R) str, ``"ok"`` or why no pose was produced
    errors        dict of (P, R) arrays from :func:`qadasim.geometry.pose_errors`
    detected      (P, R, L) LEDs detected (signal chain) or rendered ok (noise-free)
    image_points  (P, R, L, 2) [m]
    ============  ===============================================================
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
    response: ChannelResponse | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def to_xarray(self):
        """The estimates as an :class:`xarray.Dataset` with dims ``pose``, ``realization``, ``led``,
        ``axis`` (x_r, y_r) and ``component`` (x … gamma): ``truth``, ``estimate`` [m, rad], the
        errors ``error_<x|…|position|rotation>``, ``ok``, ``reason``, ``detected``,
        ``image_points`` [m], ``reprojection_rms`` [normalized image units]; units in attributes."""
        import xarray as xr

        P, R = self.ok.shape
        L = self.detected.shape[-1]
        comp = list(POSE_COLUMNS)
        units = lambda k: "m" if k in ("x", "y", "z", "position") else "rad"
        data = {"truth": (("pose", "component"), self.truth, {"units": "m (x, y, z), rad (alpha, beta, gamma)"}),
                "estimate": (("pose", "realization", "component"), self.poses,
                             {"units": "m (x, y, z), rad (alpha, beta, gamma)"}),
                "ok": (("pose", "realization"), self.ok), "reason": (("pose", "realization"), self.reason.astype(str)),
                "detected": (("pose", "realization", "led"), np.broadcast_to(self.detected, (P, R, L))),
                "image_points": (("pose", "realization", "led", "axis"), np.broadcast_to(self.image_points, (P, R, L, 2)),
                                 {"units": "m"}),
                "reprojection_rms": (("pose", "realization"), self.reprojection_rms, {"units": "1 (normalized image)"})}
        for k, v in self.errors.items():
            data[f"error_{k}"] = (("pose", "realization"), v, {"units": units(k), "definition": "estimate − truth"})
        led = list(self.response.led_ids) if self.response is not None else list(range(L))
        return xr.Dataset(data, coords={"pose": np.arange(P), "realization": np.arange(R), "led": led,
                                        "axis": ["x_r", "y_r"], "component": comp},
                          attrs={"algorithm": self.algorithm,
                                 "meta": str({k: v for k, v in self.meta.items() if k != "measurement"})})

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


def _solve(scene: Scene, truth: np.ndarray, xr: np.ndarray, valid: np.ndarray, algorithm: str,
           reasons_in: np.ndarray | None = None, led_positions: np.ndarray | None = None) -> dict:
    P, R, L = xr.shape[:3]
    pts = scene.led_positions if led_positions is None else led_positions
    pts = np.broadcast_to(pts, (P, R, L, 3)).reshape(P * R, L, 3)
    lim = pnp_limits(scene, xr)
    lim["max_rms"] = np.asarray(lim["max_rms"]).reshape(P * R)
    res = solve_pnp(pts, xr.reshape(P * R, L, 2), scene.calibration.height, algorithm,
                    mask=valid.reshape(P * R, L), **lim)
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
          truth: np.ndarray | None = None, led_positions: np.ndarray | None = None) -> Estimate:
    """PnP on image points with the scene's LEDs and calibration (h_ap).

    ==============  ==================================================================
    image_points    (P, L, 2) or (P, R, L, 2) image points, eq. (4) convention [m]
    valid           (P, L) or (P, R, L) bool: the points to use
    algorithm       a PnP algorithm (:data:`qadasim.estimate.pnp.ALGORITHMS`)
    truth           (P, 6) true poses for the errors [m, rad] (default: none, errors NaN)
    led_positions   (P, R, L, 3) LED positions the solver believes [m] (default: the scene's)
    returns         :class:`Estimate` with R = 1 for (P, L, 2) input
    ==============  ==================================================================
    """
    scene = load_scene(scene)
    algorithm = choice("algorithm", algorithm, ALGORITHMS)
    xr = np.asarray(image_points, float)
    valid = np.asarray(valid, bool)
    if xr.ndim == 3:
        xr, valid = xr[:, None], valid[:, None]
    P = xr.shape[0]
    truth = np.full((P, 6), np.nan) if truth is None else as_poses(truth)
    out = _solve(scene, truth, xr, valid, algorithm, None, led_positions)
    return Estimate(truth=truth, detected=valid, image_points=xr, algorithm=algorithm, **out)


def _room(scene: Scene, model, truth: np.ndarray) -> RoomModel | None:
    if model is None or isinstance(model, RoomModel):
        return model
    return room_model(scene, model, poses=truth)


#: fewest LEDs the room-aware fit accepts (6 unknowns, 2 ratios per LED)
MIN_FIT_LEDS = 3


def _solve_room(scene: Scene, truth: np.ndarray, px: np.ndarray, py: np.ndarray, valid: np.ndarray,
                model: RoomModel) -> dict:
    """The pose that makes the assumed room's forward model (direct and reflected light) give
    the measured ratios (:func:`qadasim.estimate.roomaware.fit`), from the nearest pose of its
    start table. A fit that does not converge, or with too few LEDs, is reported, not a pose."""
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
    est = np.where(ok[:, None], est, np.nan)
    err = pose_errors(est, np.repeat(truth, R, axis=0))
    return dict(poses=est.reshape(P, R, 6), ok=ok.reshape(P, R), reason=reason.reshape(P, R),
                errors={k: e.reshape(P, R) for k, e in err.items()}, reprojection_rms=rms.reshape(P, R),
                room_aware={"room": model.name, "not_converged": int((~conv & ~few).sum()),
                            "too_few_leds": int(few.sum()), "residual": "RMS ratio residual [-]"})


def _led_reasons(scene: Scene, codes: np.ndarray, names: dict[int, str]) -> np.ndarray:
    """Per (…, L) code array → per-(…) string 'L1 behind, L3 undetected' ('' when all fine)."""
    ids = scene.led_ids
    flat = codes.reshape(-1, codes.shape[-1])
    out = np.array([", ".join(f"{ids[k]} {names[int(c)]}" for k, c in enumerate(row) if c != 0)
                    for row in flat], dtype=object)
    return out.reshape(codes.shape[:-1])


def locate(scene, poses, engine: str = "analytic", algorithm: str = "ippe", inverse: str = "eq3",
           response: ChannelResponse | None = None, room_model=None, **render_options) -> Estimate:
    """Noise-free end-to-end estimate for each pose (R = 1); ``render_options`` go to
    :func:`~qadasim.engines.render` (engine options, checked there); ``room_model`` (an assumed
    room scene, or a :class:`~qadasim.estimate.roomaware.RoomModel`): remove its predicted
    reflected light (room-aware estimation)."""
    scene = load_scene(scene)
    _need_qada(scene, "locate")
    algorithm = choice("algorithm", algorithm, ALGORITHMS)
    choice("inverse", inverse, INVERSES)
    truth = as_poses(poses)
    _no_options_with_response(response, render_options)
    resp = response if response is not None else render(scene, truth, engine=engine, **render_options)
    px, py = resp.ratios()
    xr, valid = image_points(scene, px, py, inverse)
    valid &= resp.ok
    why = _led_reasons(scene, resp.status, STATUS)[:, None]
    model = _room(scene, room_model, truth)
    meta = {"engine": resp.engine, "inverse": inverse, "noise": "none"}
    if model is not None:
        out = _solve_room(scene, truth, px[:, None], py[:, None], resp.ok[:, None], model)
        meta["room_aware"] = out.pop("room_aware")
    else:
        out = _solve(scene, truth, xr[:, None], valid[:, None], algorithm, why)
    return Estimate(truth=truth, detected=resp.ok[:, None], image_points=xr[:, None], algorithm=algorithm,
                    response=resp, meta=meta, **out)


def estimate(scene, poses, engine: str = "analytic", algorithm: str | list[str] = "ippe", inverse: str = "eq3",
             realizations: int = 50, seed: int = 0, snr_db: float | None = None, noise: str | None = None,
             ratio_rule: str | None = None, pose_ids=None, response: ChannelResponse | None = None,
             led_positions: np.ndarray | None = None, snr_reference: str | None = None, room_model=None,
             **render_options):
    """Estimate with the CDMA signal chain: ``realizations`` noise draws per pose on one render.

    ============== ==================================================================
    scene          Scene or path
    poses          (P, 6) true poses [m, rad]
    algorithm      a PnP algorithm, or a list of them (one measurement feeds all)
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
    returns        :class:`Estimate`, or a dict algorithm → Estimate for a list
    ============== ==================================================================
    """
    scene = load_scene(scene)
    _need_qada(scene, "estimate")
    algs = _algorithms(algorithm)
    choice("inverse", inverse, INVERSES)
    realizations = count("realizations", realizations, 1, MAX_REALIZATIONS)
    seed = count("seed", seed, 0)
    snr_db = finite("snr_db", snr_db, optional=True)
    choice("noise", noise, NOISE_MODES, optional=True)
    choice("ratio_rule", ratio_rule, RATIO_RULES, optional=True)
    truth = as_poses(poses)
    check_memory(_signal_bytes(scene, len(truth), realizations, len(scene.leds)),
                 f"estimate ({len(truth)} poses × {realizations} realizations)",
                 "lower the realizations, the poses per call, or signal.samples_per_chip / periods")
    _no_options_with_response(response, render_options)
    resp = response if response is not None else render(scene, truth, engine=engine, **render_options)
    m = measure(resp, scene, realizations=realizations, seed=seed, pose_ids=pose_ids, snr_db=snr_db,
                noise=noise, ratio_rule=ratio_rule, snr_reference=snr_reference)
    xr, valid = image_points(scene, m.px, m.py, inverse)
    valid &= m.detected
    why = _led_reasons(scene, np.asarray(m.reason_code), REASONS)
    model = _room(scene, room_model, truth)
    out = {}
    for alg in algs:
        meta = {"engine": resp.engine, "inverse": inverse, "measurement": m}
        if model is not None:      # one fit serves every algorithm name: it needs no PnP solver
            if "room" not in out:
                out["room"] = _solve_room(scene, truth, m.px, m.py, m.detected, model)
            sol = dict(out["room"])
            sol["errors"] = dict(sol["errors"])
            meta["room_aware"] = sol.pop("room_aware")
            meta["algorithm_used"] = "room-aware fit"
            pts = xr
        else:
            sol, pts = _solve(scene, truth, xr, valid, alg, why, led_positions), xr
        out[alg] = Estimate(truth=truth, detected=m.detected, image_points=pts, algorithm=alg, response=resp,
                            meta=meta, **sol)
    out.pop("room", None)
    return out[algs[0]] if isinstance(algorithm, str) else out


def summarize(est: Estimate) -> dict[str, Any]:
    """Absolute-error statistics over all poses and realizations (JSON-ready).

    Positions in m, angles in degrees; ``rate`` is the fraction of realizations with a pose.
    """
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
