"""Eq. (3)'s calibration (λ, δ, x_c, y_c) from known poses: measured ratios, or simulated ones.

The image point of each LED at a known pose follows from the pinhole projection (eq. 4); eq. (3)
is fitted to those points and the ratios (:func:`qadasim.estimate.calibrate.fit_eq3`: robust least
squares with standard errors). ``l`` and ``h_ap`` stay the scene's: only l·λ/h_ap is identifiable.

==================  ===============================================================================
function            data
==================  ===============================================================================
calibrate_eq3       rows of (pose, LED, p_x, p_y), e.g. a measured calibration walk
simulate_eq3        N random known poses of the scene (x, y in ±1 m, tilt ±5°, any yaw), noise-free
                    (the rendered ratios) or through the signal chain (one realization)
flat_field          the quadrant gains (:mod:`qadasim.estimate.flatfield`) from the same rows; the
                    quadrant fractions at the known poses come from the scene's default engine
simulate_flat_field the same on N simulated known poses through the signal chain (the receiver as
                    built, ``signal.hardware``, with its drawn tolerances)
calibrate_room      the room's reflectances (:mod:`qadasim.estimate.roomcal`) from the same rows
simulate_room_...   the same on a simulated walk (:func:`walk`): truth rendered by the hybrid engine
                    with the scene's room, the fit started from ρ off by ``start_offset``
==================  ===============================================================================
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..config import QADA, Calibration, Scene
from ..config.args import count
from ..engines import render
from ..errors import InputError
from ..estimate.calibrate import CalibrationFit, fit_eq3
from ..estimate.flatfield import FlatFieldFit, fit_quadrant_gains
from ..estimate.roomcal import RHO_MAX, RHO_MIN, RoomFit, check_walk, fit_room, groups_of
from ..geometry import project
from ..pipeline import estimate
from ..signal import predict_ratio_std
from ..signal.electronics import draw_unit
from ..signal.records import resolve_settings

__all__ = ["Eq3Calibration", "FlatField", "RoomCalibration", "calibrate_eq3", "simulate_eq3", "flat_field",
           "simulate_flat_field", "calibrate_room", "simulate_room_calibration", "walk", "MAX_SIMULATE", "MAX_WALK",
           "WALK_TILT_DEG"]

#: most poses :func:`simulate_eq3` draws (each costs a render and, with noise, a signal-chain run)
MAX_SIMULATE = 1_000_000


@dataclass(frozen=True)
class Eq3Calibration:
    """A fitted eq. (3): the scene's name, where the data came from, the fit (with standard errors)
    and the calibration the scene had."""

    scene: str
    data: str
    fit: CalibrationFit
    scene_calibration: Calibration

    def to_json(self) -> dict[str, Any]:
        c = self.scene_calibration
        return {"scene": self.scene, "data": self.data, "fit": self.fit.as_dict(),
                "scene_calibration": {"focal_scale": c.focal_scale, "skew_rad": c.skew_rad,
                                      "center_mm": list(c.center_mm)},
                "note": "l and h_ap held at the scene's calibration values; only l·λ/h_ap is identifiable"}


def _need_qada(scene: Scene) -> None:
    if not isinstance(scene.receiver, QADA):
        raise InputError(f"receiver: eq. (3) calibrates a QADA receiver (receiver.type = 'qada'), not a "
                         f"{scene.receiver.type}")


def calibrate_eq3(scene: Scene, poses: np.ndarray, led: np.ndarray, px: np.ndarray, py: np.ndarray,
                  source: str = "data") -> Eq3Calibration:
    """Eq. (3) fitted to rows: ``poses`` (N, 6) known poses [m, rad], ``led`` (N,) the LED index of
    each row, ``px``, ``py`` (N,) its measured ratios [-]."""
    _need_qada(scene)
    poses = np.asarray(poses, float)
    xr = project(scene.led_positions, poses, scene.calibration.height)[np.arange(len(poses)), np.asarray(led, int)]
    return Eq3Calibration(scene.name, source, fit_eq3(xr, px, py, scene.calibration.side), scene.calibration)


def simulate_eq3(scene: Scene, n: int, seed: int = 0, snr_db: float | None = None,
                 noise: str | None = None) -> Eq3Calibration:
    """Eq. (3) fitted on ``n`` random known poses of ``scene``: noise-free when neither ``snr_db``
    nor ``noise`` is given, else through the signal chain (one realization each)."""
    _need_qada(scene)
    n = count("simulate", n, 2, MAX_SIMULATE)
    rng = np.random.default_rng(count("seed", seed, 0))
    poses = np.c_[rng.uniform(-1, 1, (n, 2)), np.zeros(n), np.radians(rng.uniform(-5, 5, (n, 2))),
                  rng.uniform(0, 2 * np.pi, n)]
    if snr_db is None and noise is None:
        px, py = render(scene, poses).ratios()
        source = f"{n} simulated poses, noise-free"
    else:
        m = estimate(scene, poses, realizations=1, seed=seed, snr_db=snr_db, noise=noise).measurement
        px, py = m.px[:, 0], m.py[:, 0]
        source = f"{n} simulated poses through the signal chain ({m.settings.noise.mode})"
    xr = project(scene.led_positions, poses, scene.calibration.height)
    return Eq3Calibration(scene.name, source, fit_eq3(xr, px, py, scene.calibration.side), scene.calibration)


@dataclass(frozen=True)
class FlatField:
    """Fitted quadrant gains: the scene's name, where the data came from, and the fit; ``truth`` the
    simulated receiver's gains relative to their mean (simulations only)."""

    scene: str
    data: str
    fit: FlatFieldFit
    truth: tuple[float, ...] | None = None

    def to_json(self) -> dict[str, Any]:
        return {"scene": self.scene, "data": self.data, "fit": self.fit.as_dict(),
                "truth": None if self.truth is None else list(self.truth),
                "scene_key": "signal.hardware.receiver.quadrant_gains"}


def flat_field(scene: Scene, poses: np.ndarray, led: np.ndarray, px: np.ndarray, py: np.ndarray,
               source: str = "data") -> FlatField:
    """Quadrant gains fitted to rows: ``poses`` (N, 6) known [m, rad], ``led`` (N,) LED index per row,
    ``px``, ``py`` (N,) the measured ratios."""
    _need_qada(scene)
    poses = np.asarray(poses, float)
    r = render(scene, poses)
    w = r.power_w[np.arange(len(poses)), np.asarray(led, int)]                           # (N, 4)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = w / w.sum(-1, keepdims=True)
    return FlatField(scene.name, source, fit_quadrant_gains(f, px, py))


def simulate_flat_field(scene: Scene, n: int, seed: int = 0, snr_db: float | None = None,
                        noise: str | None = None) -> FlatField:
    """Quadrant gains fitted on ``n`` random known poses (as :func:`simulate_eq3`), every LED a row,
    measured through the signal chain (one realization; noise-free unless ``snr_db``/``noise``)."""
    _need_qada(scene)
    n = count("simulate", n, 2, MAX_SIMULATE)
    rng = np.random.default_rng(count("seed", seed, 0))
    poses = np.c_[rng.uniform(-1, 1, (n, 2)), np.zeros(n), np.radians(rng.uniform(-5, 5, (n, 2))),
                  rng.uniform(0, 2 * np.pi, n)]
    m = estimate(scene, poses, realizations=1, seed=seed, snr_db=snr_db,
                 noise="none" if snr_db is None and noise is None else noise).measurement
    L = m.px.shape[-1]
    rows = np.repeat(np.arange(n), L)
    led = np.tile(np.arange(L), n)
    ff = flat_field(scene, poses[rows], led, m.px[:, 0].ravel(), m.py[:, 0].ravel(),
                    f"{n} simulated poses × {L} LEDs through the signal chain ({m.settings.noise.mode})")
    g = 1.0 + draw_unit(resolve_settings(scene), 4).gain
    return FlatField(ff.scene, ff.data, ff.fit, tuple(float(v) for v in g / g.mean()))


# --------------------------------------------------------------------------- the room's reflectances
#: most poses of a simulated walk (each row is a pose × LED of every probe build's evaluation)
MAX_WALK = 100_000

#: tilt of a simulated walk's poses, uniform in ±WALK_TILT_DEG about x and y [°]: a tilted receiver
#: sees more of one wall than of the other, which tells the walls' light from the ceiling's
WALK_TILT_DEG = 10.0


@dataclass(frozen=True)
class RoomCalibration:
    """Fitted reflectances: the scene's name, where the data came from, the fit, and (simulations
    only) the true reflectances and the fit's error in standard errors."""

    scene: str
    data: str
    fit: RoomFit
    truth: tuple[float, ...] | None = None

    def to_json(self) -> dict[str, Any]:
        out = {"scene": self.scene, "data": self.data, "fit": self.fit.as_dict(),
               "scene_key": "room.materials.<group>.reflectance",
               "note": "ratios cancel the LEDs' powers: they are not identifiable from a walk"}
        if self.truth is not None:
            out["truth"] = list(self.truth)
            out["error_in_stderr"] = ((self.fit.rho - self.truth) / self.fit.stderr).tolist()
        return out


def calibrate_room(scene: Scene, poses: np.ndarray, led: np.ndarray, px: np.ndarray, py: np.ndarray,
                   source: str = "data", sigma=None, start=None, groups=None, options=None) -> RoomCalibration:
    """The room's reflectances fitted to rows: ``poses`` (N, 6) known [m, rad], ``led`` (N,) LED index
    per row, ``px``, ``py`` (N,) the measured ratios; ``sigma`` their noise (None: from the
    residual), ``start`` the reflectances to start from (default the scene's), ``options`` the
    hybrid engine's (its probes)."""
    _need_qada(scene)
    f = fit_room(scene, poses, led, px, py, sigma=sigma, start=start, groups=groups, options=options)
    return RoomCalibration(scene.name, source, f)


def walk(scene: Scene, n: int, seed: int = 0) -> np.ndarray:
    """``n`` known poses (n, 6) over the scene's grid (x, y uniform in its range, at its height),
    tilted ±WALK_TILT_DEG, any yaw: a calibration walk that sees every surface from many places."""
    rng = np.random.default_rng(count("seed", seed, 0))
    g = scene.grid
    t = np.radians(WALK_TILT_DEG)
    return np.c_[rng.uniform(*g.x_m, n), rng.uniform(*g.y_m, n), np.full(n, float(g.z_m)),
                 rng.uniform(-t, t, (n, 2)), rng.uniform(0, 2 * np.pi, n)]


def simulate_room_calibration(scene: Scene, n: int, seed: int = 0, snr_db: float | None = None,
                              start_offset=0.1, groups=None, options=None, poses: np.ndarray | None = None,
                              truth_options=None) -> RoomCalibration:
    """The room's reflectances fitted on a simulated walk of ``n`` poses (:func:`walk`, or ``poses``):
    the truth rendered by the hybrid engine with the scene's room (noise-free, or through the signal
    chain at ``snr_db``, one realization, σ from :func:`qadasim.signal.predict_ratio_std`), the fit
    started from the scene's ρ + ``start_offset`` (scalar or per group), kept in [RHO_MIN, RHO_MAX].
    ``truth_options`` (default ``options``) renders the truth with other probes (e.g. another
    seed), so that the model does not share the truth's Monte Carlo error."""
    _need_qada(scene)
    groups = groups_of(scene, groups)
    n = count("simulate", n, 1, MAX_WALK)
    P = walk(scene, n, seed) if poses is None else np.asarray(poses, float)
    check_walk(P, len(groups))                         # before the truth is rendered
    truth = tuple(float(getattr(scene.room.materials, g).reflectance) for g in groups)
    start = np.clip(np.asarray(truth) + np.broadcast_to(np.asarray(start_offset, float), (len(groups),)),
                    RHO_MIN, RHO_MAX)
    resp = render(scene, P, "hybrid", options=options if truth_options is None else truth_options)
    if snr_db is None:
        px, py = resp.ratios()
        sigma, source = 0.0, f"{len(P)} simulated poses, noise-free"
    else:
        m = estimate(scene, P, response=resp, realizations=1, seed=seed, snr_db=snr_db).measurement
        px, py = m.px[:, 0], m.py[:, 0]
        sx, sy = predict_ratio_std(resp, scene, snr_db=snr_db)
        sigma = np.stack([sx.ravel(), sy.ravel()], axis=1)
        source = f"{len(P)} simulated poses at {snr_db:g} dB ({m.settings.noise.mode})"
    L = len(scene.leds)
    rows = np.repeat(np.arange(len(P)), L)
    led = np.tile(np.arange(L), len(P))
    f = fit_room(scene, P[rows], led, px.ravel(), py.ravel(), sigma=sigma, start=start, groups=groups,
                 options=options)
    return RoomCalibration(scene.name, source + f", start ρ {np.round(start, 3).tolist()}", f, truth)
