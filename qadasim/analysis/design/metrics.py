"""Metrics of one aperture design: optics (FoVs, linear range, sensitivity, lit area) and
positioning (coverage, CRLB, simulated error), and the design scene itself.

:class:`DesignMetrics` holds them as groups computed together (:class:`Optics`, :class:`Crlb`,
:class:`~.multipath.RoomMetrics`, :class:`MonteCarlo`, …); a group that was not computed is None
(no covered pose, no room, no realizations). Its JSON is one flat record of the metrics
(:data:`qadasim.analysis.design.METRICS` names them), a missing group's keys left out.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from ...config import APERTURE_SHAPES, DEG, MM, QADA, Scene
from ...errors import SceneError
from ...engines import render
from ...estimate.calibrate import calibrate_scene
from ...estimate.crlb import image_sigma_from_ratio, pose_std_bound
from ...pipeline import estimate, locate
from ...sensor.laws import last_light, straddle_limit
from ...sensor.qada import quadrant_areas, ratios_from_direction, spot_polygons
from ...signal import predict_ratio_std
from ..common import DATA, FLAT, Failed, Record
from .multipath import RoomContext, RoomMetrics, multipath_metrics
from .options import UNITS, VARY_KEYS, DesignOptions

__all__ = ["TABLE1_POINTS", "CalibrationSummary", "Crlb", "DesignMetrics", "Fitted", "MonteCarlo", "Optics", "SimRmse",
           "Simulated", "calibrated", "covered", "design_scene", "optics_metrics", "mc_poses", "evaluate_design"]


@dataclass(frozen=True)
class Optics(Record):
    """Optics of one receiver (module docstring of :mod:`qadasim.analysis.design`): |dp_x/dθ| at
    normal incidence [1/rad], FoVs (all quadrants lit, any light) [deg], linear range (the smaller
    of axis and diagonal, and each) [deg], lit area at normal incidence [mm²], disc margin [µm]."""

    sensitivity_per_rad: float
    fov_straddle_deg: float
    fov_any_deg: float
    linear_range_deg: float
    linear_range_axis_deg: float
    linear_range_diagonal_deg: float
    area_mm2: float
    disc_margin_um: float


@dataclass(frozen=True)
class CalibrationSummary(Record):
    """An eq.-3 fit: focal scale λ [-], skew δ [rad], centre [mm], residual RMS [µm]."""

    focal_scale: float
    skew_rad: float
    center_mm: tuple[float, float]
    residual_rms_um: float

    @classmethod
    def of(cls, fit) -> "CalibrationSummary":
        """From a :class:`~qadasim.estimate.calibrate.CalibrationFit`."""
        d = fit.as_dict()
        return cls(d["focal_scale"], d["skew_rad"], tuple(d["center_mm"]), d["residual_rms_um"])


@dataclass(frozen=True)
class Crlb(Record):
    """The CRLB of the 3-D position over the covered grid poses: median, mean, p90, max [mm], and the
    median image-point noise σ_x [µm]."""

    crlb_median_mm: float
    crlb_mean_mm: float
    crlb_p90_mm: float
    crlb_max_mm: float
    image_sigma_median_um: float


@dataclass(frozen=True)
class SimRmse(Record):
    """Simulated RMS 3-D position error ± its standard error [mm] and its ratio to the CRLB there [-]."""

    sim_rmse_mm: float
    sim_rmse_stderr_mm: float
    sim_rmse_over_crlb: float


@dataclass(frozen=True)
class Simulated(Record):
    """The Monte Carlo (:func:`qadasim.pipeline.estimate`): the rate of estimates found [-], the
    samples of the error [-] and its RMS (None without a sample)."""

    sim_ok_rate: float
    sim_samples: int
    rmse: SimRmse | None = field(default=None, metadata=FLAT)


@dataclass(frozen=True)
class MonteCarlo(Record):
    """At the covered Monte Carlo poses: the RMS CRLB [mm], the CRLB at the pose under the LED
    centre [mm] (None: no such pose), the noise-free error [mm] and the simulation (None without
    realizations)."""

    sim_crlb_mm: float
    crlb_centre_mm: float | None
    noise_free_error_mm: float
    simulated: Simulated | None = field(default=None, metadata=FLAT)


@dataclass(frozen=True)
class Fitted(Record):
    """What follows the design's eq.-3 calibration: the fit, the CRLB (None: no covered pose), the
    room's metrics (None: no room or no covered pose), the covered Monte Carlo poses [-] and their
    metrics (None: none covered)."""

    calibration: CalibrationSummary
    crlb: Crlb | None = field(default=None, metadata=FLAT)
    room: RoomMetrics | None = field(default=None, metadata=FLAT)
    mc_poses_covered: int = 0
    mc: MonteCarlo | None = field(default=None, metadata=FLAT)


@dataclass(frozen=True)
class DesignMetrics(Record):
    """All metrics of one design: its optics, the grid coverage (every LED straddling; direct light
    from every LED) [-], and what follows its calibration, or why that failed (``error``). Not in
    the JSON: ``covered`` (P,) the grid poses it covers."""

    optics: Optics = field(metadata=FLAT)
    coverage: float
    coverage_seen: float
    fitted: Fitted | Failed = field(metadata=FLAT)
    covered: np.ndarray | None = field(default=None, metadata=DATA, compare=False)

    @cached_property
    def flat(self) -> dict[str, Any]:
        """The metrics by name (:data:`~qadasim.analysis.design.METRICS`), as in the JSON."""
        return self.to_json()

    def metric(self, name: str) -> float | None:
        """The metric ``name``, None where it was not computed."""
        return self.flat.get(name)

#: the seed paper's Table 1 test points (first quadrant) [m]
TABLE1_POINTS = [(0, 0), (0, 0.5), (0, 1), (0.5, 0), (0.5, 0.5), (0.5, 1), (1, 0), (1, 0.5), (1, 1)]


def _flat(prefix: str, d: dict) -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out |= _flat(f"{prefix}.{k}", v)
        else:
            out[f"{prefix}.{k}"] = v
    return out


def design_scene(scene: Scene, values: dict[str, float], signal_updates: dict | None = None) -> Scene:
    """The scene with the varied receiver keys set (SI ``values``); eq. 3's l and h_ap follow the
    aperture; varying ``aperture.diameter`` makes a square hole round, ``aperture.chamfer`` makes
    it chamfered (its diameter then defaults to the square's side); a window created by ``window.thickness`` has n = 1.5;
    ``hood.height`` and ``hood.inner_side`` set the hood (black unless the scene's is reflective;
    inner side by default flush with the hole), the plate grown to carry it; ``signal_updates`` are nested
    ``[signal]`` keys (``{"noise": {"ambient_w_m2": 1.0}}``). Raises SceneError."""
    rc = scene.receiver
    upd: dict[str, Any] = {}
    for key, v in values.items():
        table, name, unit = VARY_KEYS[key]
        if table == "window" and rc.window is None:
            upd["receiver.window"] = {"refractive_index": 1.5, "fresnel": True, name: float(v) / UNITS[unit]}
        else:
            upd[f"receiver.{table}.{name}"] = float(v) / UNITS[unit]
    a = rc.aperture
    shape = a.shape
    if "receiver.aperture.chamfer_mm" in upd:          # varying a chamfer makes the hole chamfered
        shape = "chamfer"
    elif "receiver.aperture.diameter_mm" in upd and shape not in ("round", "chamfer"):
        shape = "round"                                 # varying a diameter makes the hole round
    hole = APERTURE_SHAPES[shape]
    if shape != a.shape:
        upd["receiver.aperture.shape"] = shape
        if hole.size_key not in type(a).model_fields:    # its size defaults to the old hole's nominal side
            upd.setdefault(f"receiver.aperture.{hole.size_key}", a.side / MM)
    for k in [k for k in upd if k.startswith("receiver.aperture.")]:
        if k.rsplit(".", 1)[1] not in hole.model_fields:
            raise SceneError(f"{k}: a {shape} hole has no such key (its size is aperture.{hole.size_key})")
    side = upd.get(f"receiver.aperture.{hole.size_key}", a.side / MM)           # its nominal side l [mm]
    height = upd.get("receiver.aperture.height_mm", rc.aperture.height_mm)
    upd |= {"calibration.side_mm": side, "calibration.height_mm": height, "calibration.focal_scale": 1.0,
            "calibration.skew_rad": 0.0, "calibration.center_mm": [0.0, 0.0]}
    # the plate and the housing (ray tracer only) are not design variables: grow them when a
    # design would violate their constraints (plate > hole diagonal, diode < housing < plate)
    plate = max(rc.aperture.plate_side_mm, 1.5 * side)
    if rc.housing.enabled:
        inner = rc.housing.inner_side_mm
        diam = upd.get("receiver.diode.diameter_mm", rc.diode.diameter_mm)
        if inner <= diam:
            inner = diam + 1.0
        if inner >= plate:
            plate = inner + 1.0
        upd["receiver.housing.inner_side_mm"] = inner
    # a hood must stand on the plate: grow the plate under a wide hood
    hd = rc.hood
    if upd.get("receiver.hood.height_mm", hd.height_mm or 0.0):
        inner = upd.get("receiver.hood.inner_side_mm", hd.inner_side_mm)
        if inner is None:           # flush with the hole: its extent is at most the diagonal
            chamfer = upd.get("receiver.aperture.chamfer_mm", getattr(a, "chamfer_mm", 0.0))
            inner = math.sqrt(2) * (side + 2 * abs(chamfer))
        plate = max(plate, inner + 2 * hd.wall_mm + 1.0)
    upd["receiver.aperture.plate_side_mm"] = plate
    if signal_updates:
        upd |= _flat("signal", signal_updates)
    return scene.replace(upd)


def _ratios_t(rcv: QADA, t, azimuth: float = 0.0) -> np.ndarray:
    """(n, 2) ratios for tangents ``t`` along ``azimuth`` [rad] (NaN where no light)."""
    t = np.atleast_1d(np.asarray(t, float))
    uv = np.stack([t * math.cos(azimuth), t * math.sin(azimuth)], -1)
    return ratios_from_direction(rcv, uv)


def optics_metrics(rcv: QADA, linearity: float = 0.01, n: int = 4000) -> Optics:
    """FoVs, linear range, sensitivity and lit area of one receiver (module docstring).

    The linear range is the smaller of the ranges along the x axis and along the diagonal (where
    the disc edge clips the spot first): the largest θ up to which |p − p'(0)·u| ≤ linearity ·
    |p'(0)·u| (u the 2-D tangent) with all quadrants lit."""
    eps = 1e-6
    pp = ratios_from_direction(rcv, np.array([[eps, 0.0], [-eps, 0.0]]))
    slope = (pp[0, 0] - pp[1, 0]) / (2 * eps)             # dp/dt at t = 0 (= dp/dθ there)
    t_any = last_light(rcv)
    t_lin = []
    for az in (0.0, math.pi / 4):
        t_str = straddle_limit(rcv, az)
        t = np.linspace(t_str / n, t_str, n)
        p = _ratios_t(rcv, t, az)
        lin = slope * np.stack([t * math.cos(az), t * math.sin(az)], -1)
        with np.errstate(divide="ignore", invalid="ignore"):
            dev = np.linalg.norm(p - lin, axis=-1) / np.linalg.norm(lin, axis=-1)
        bad = np.flatnonzero(~(dev <= linearity))
        t_lin.append(t_str if bad.size == 0 else (t[bad[0] - 1] if bad[0] > 0 else 0.0))
    area0 = float(quadrant_areas(rcv, np.array([[0.0, 0.0, 1.0]])).sum())
    # disc margin: r minus the farthest spot vertex from the diode centre at the diagonal straddle
    # limit (> 0: the disc edge never clips a straddling spot; < 0: it does, and eq. 3 keeps a bias)
    t_d = straddle_limit(rcv, math.pi / 4)
    v = np.array([[t_d / math.sqrt(2), t_d / math.sqrt(2), 1.0]])
    poly = spot_polygons(rcv, v / np.linalg.norm(v))[0]
    margin = rcv.diode.radius - float(np.max(np.linalg.norm(poly, axis=1)))
    return Optics(float(abs(slope)), math.degrees(math.atan(straddle_limit(rcv))), math.degrees(math.atan(t_any)),
                  math.degrees(math.atan(min(t_lin))), math.degrees(math.atan(t_lin[0])),
                  math.degrees(math.atan(t_lin[1])), area0 / MM**2, margin * 1e6)


def mc_poses(scene: Scene, gamma_deg: float, quick: bool) -> np.ndarray:
    g = scene.grid
    pts = [(0, 0), (0.5, 0.5), (1, 1)] if quick else TABLE1_POINTS
    pts = [p for p in pts if g.x_m[0] <= p[0] <= g.x_m[1] and g.y_m[0] <= p[1] <= g.y_m[1]] or [(0.5 * sum(g.x_m),
                                                                                              0.5 * sum(g.y_m))]
    return np.array([[x, y, g.z_m, 0.0, 0.0, gamma_deg * DEG] for x, y in pts], float)


def rmse_with_stderr(e: np.ndarray) -> tuple[float, float]:
    """RMS of the errors ``e`` and its standard error (delta method: se(mean e²)/(2·RMS)) [unit of e]."""
    e = np.asarray(e, float)
    e = e[np.isfinite(e)]
    if e.size == 0:
        return float("nan"), float("nan")
    r = float(np.sqrt(np.mean(e**2)))
    se = float(np.std(e**2, ddof=1) / math.sqrt(e.size) / (2 * r)) if e.size > 1 and r > 0 else float("nan")
    return r, se


def covered(resp) -> np.ndarray:
    """(P,) the poses of a response where every LED straddles (all four quadrants lit)."""
    px, py = resp.ratios()
    return np.all(resp.ok & (np.abs(px) < 1 - 1e-12) & (np.abs(py) < 1 - 1e-12), axis=1)


def calibrated(sd: Scene, poses: np.ndarray) -> Scene:
    """The design scene with eq. 3 fitted to its noise-free ratios at ``poses`` (ValueError: no fit)."""
    px, py = render(sd, poses).ratios()
    return calibrate_scene(sd, poses, px, py)[0]


def evaluate_design(sd: Scene, poses: np.ndarray, mc_poses: np.ndarray, opts: DesignOptions,
                    room: RoomContext | None = None) -> DesignMetrics:
    """All metrics of one design scene ``sd`` over the grid ``poses`` (P, 6) and ``mc_poses``
    (the Monte Carlo poses; those where every LED straddles are simulated); with ``room`` (a
    :class:`~.multipath.RoomContext`) the multipath metrics at the covered grid poses too.

    To add a metric: compute it here into its group of :class:`DesignMetrics` and name it in
    :data:`qadasim.analysis.design.METRICS` (the charts and the CSV pick it up)."""
    rcv = sd.receiver
    optics = optics_metrics(rcv, opts.linearity)
    resp = render(sd, poses)
    px, py = resp.ratios()
    cov = covered(resp)
    coverage, coverage_seen = float(cov.mean()), float(np.all(resp.ok, axis=1).mean())
    try:
        sd, f = calibrate_scene(sd, poses, px, py)
    except ValueError as e:
        return DesignMetrics(optics, coverage, coverage_seen, Failed(f"calibration: {e}"), cov)
    cal = sd.calibration
    kw = {"noise": opts.noise}
    if opts.noise == "snr" and opts.snr_db is not None:
        kw["snr_db"] = opts.snr_db

    def sigma_x(response):
        sx, sy = predict_ratio_std(response, sd, **kw)
        return image_sigma_from_ratio(np.sqrt(0.5 * (sx**2 + sy**2)), cal.side, cal.focal_scale)

    b_grid = crlb = room_m = mc = None
    if cov.any():
        sig = sigma_x(resp.subset(cov))
        b = b_grid = pose_std_bound(sd.led_positions, poses[cov], cal.height, sig)["position"]
        crlb = Crlb(float(np.median(b)) / MM, float(np.mean(b)) / MM, float(np.percentile(b, 90)) / MM,
                    float(np.max(b)) / MM, float(np.median(sig)) * 1e6)
    if room is not None and cov.any():
        room_m = multipath_metrics(sd, room, poses[cov], opts)
    # at the Monte Carlo poses: the bound, the noise-free bias and the simulated error (the grid's
    # render, coverage and bound again when the Monte Carlo poses are the grid)
    same = mc_poses is poses
    rm = resp if same else render(sd, mc_poses)
    mc_ok = cov if same else covered(rm)
    if mc_ok.any():
        b = b_grid if same else pose_std_bound(sd.led_positions, mc_poses[mc_ok], cal.height,
                                               sigma_x(rm.subset(mc_ok)))["position"]
        sim_crlb = float(np.sqrt(np.mean(b**2))) / MM
        r_xy = np.linalg.norm(mc_poses[mc_ok, :2], axis=1)      # the bound at the pose under the LED centre
        loc = locate(sd, mc_poses[mc_ok], algorithm=opts.algorithm, inverse=opts.inverse_for(rcv),
                     response=rm.subset(mc_ok))
        simulated = None
        if opts.realizations > 0:
            est = estimate(sd, mc_poses[mc_ok], algorithm=opts.algorithm, realizations=opts.realizations,
                           seed=opts.seed, inverse=opts.inverse_for(rcv), response=rm.subset(mc_ok), **kw)
            e = est.errors["position"][est.ok]
            rmse = None
            if e.size:
                r, se = rmse_with_stderr(e)
                rmse = SimRmse(r / MM, se / MM, (r / MM) / sim_crlb)
            simulated = Simulated(float(est.ok.mean()), int(e.size), rmse)
        # the noise-free error: what eq. 3 (or the inverse) leaves with this design's calibration
        mc = MonteCarlo(sim_crlb, float(b[int(np.argmin(r_xy))]) / MM if r_xy.min() < 1e-9 else None,
                        float(np.sqrt(np.nanmean(loc.errors["position"] ** 2))) / MM, simulated)
    return DesignMetrics(optics, coverage, coverage_seen,
                         Fitted(CalibrationSummary.of(f), crlb, room_m, int(mc_ok.sum()), mc), cov)
