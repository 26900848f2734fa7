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
from ..geometry import project
from ..pipeline import estimate
from ..signal.electronics import draw_unit
from ..signal.records import resolve_settings

__all__ = ["Eq3Calibration", "FlatField", "calibrate_eq3", "simulate_eq3", "flat_field", "simulate_flat_field",
           "MAX_SIMULATE"]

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
