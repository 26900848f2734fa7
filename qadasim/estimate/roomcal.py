"""Room self-calibration: the reflectances of a room's surface groups fitted to a calibration walk.

A walk is N known receiver poses with the ratios measured there, one LED a row. The assumed room
(a scene and its light probes, :mod:`qadasim.estimate.roomaware`) predicts those ratios for any
reflectances ρ of its groups (walls, ceiling, floor); the fit is weighted least squares over ρ,

    χ²(ρ) = Σ_rows ((p_model(ρ) − p_meas) / σ)² ,

by Levenberg–Marquardt (Gauss–Newton, damped), the Jacobian J = ∂p/∂ρ_g from forward differences
of room models built at ρ + Δ·e_g: each a probe build (cached by the probe cache), so one
iteration costs G + 1 builds. The probes are deterministic in their seed (the same random numbers
at every ρ), so the differences are smooth, not Monte Carlo noise. ρ stays in
[``RHO_MIN``, ``RHO_MAX``].

Standard errors from the covariance (Jᵀ W J)⁻¹ at the solution, W = 1/σ², σ the ratios' noise;
with σ unknown (None)
it is estimated from the residual (σ̂² = Σr²/dof) and χ²/dof is 1 by construction. The goodness
of fit is χ² with dof = 2·rows − G.

The model's own error is not in σ: the probes' replicas spread ≈ 100× less than probes of two
seeds differ (medium probes, step 0.25 m, 48 directions, degree 12: 1.3·10⁻³ RMS in the ratios,
``scripts/roomcal_seed_check.py``), so with a truth from other probes χ² at 30 dB is 227/157
(p = 2·10⁻⁴) and the ceiling comes out 0.015 (1.8 σ) low: a rejected χ² says the probes are too
coarse for the walk's noise. With the default probes the difference is 6.9·10⁻⁴ RMS (noise-free:
ρ within 0.0022), and at 30 dB χ² = 164/157 (p = 0.33), every ρ within 1.3 σ.

Only ratios enter, and a ratio is of one LED's own light: the LEDs' powers cancel, so they are not
identifiable from a walk (a fit would need the absolute amplitudes). Furniture is not fitted: the
light probes represent empty diffuse box rooms only.

Identifiability (:func:`fisher`): the Fisher information Jᵀ W J of the ratios w.r.t. ρ at the
walk's poses; its inverse is the Cramér–Rao bound of the fit's covariance, so a walk can be
designed before it is walked. In the paper's room (``aparicio2021-room``, 30 dB, σ(p) ≈ 0.002,
``scripts/roomcal_measure.py``) the bound of 20 poses spread over the floor grid, tilted ±10°, is
σ(ρ) = 0.0014 (walls), 0.008 (ceiling), 0.004 (floor), falling as ≈ 1/√N (5 poses: 0.0025, 0.015,
0.007; 40: 0.0009, 0.005, 0.003). The ceiling is the weakest group: its light reaches an
upward-facing receiver from nearly the LEDs' directions, so it is told from the walls' (correlation
≈ −0.9) only by how the mix changes over the room. Hence: ≥ 10 poses (every σ(ρ) < 0.011, well
inside the ±0.02 the estimator needs), spread over the whole grid, near the walls and corners
too (20 poses within 0.25 m of the centre: 2.7–8× the bound, correlations ±0.98); tilt the
receiver (upright: 1.35× worse; ±30°: 1.6× better than ±10°); a second height (half the poses at
0.75 m) gains 1.5× for walls and ceiling but doubles the probe planes each model builds.

==============  ==========================================================
RoomFit         the fit: groups, ρ, standard errors, χ², dof, poses, iterations, time
fit_room        the fit of a walk
fisher          the walk's Fisher information and Jacobian at given reflectances
with_rho        the scene with the groups' reflectances replaced
groups_of       the room's fittable groups
check_walk      one-line errors for a walk that is too short or degenerate
==============  ==========================================================
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from ..config import HybridOptions, Scene
from ..engines import engine_options
from ..engines.probes import get_probes
from ..errors import InputError
from .residual import ROOM_FLOOR
from .roomaware import RoomModel, forward

__all__ = ["RoomFit", "fit_room", "fisher", "with_rho", "groups_of", "check_walk", "GROUPS", "RHO_MIN", "RHO_MAX",
           "STEP", "ITERATIONS", "STOP", "ABS_STOP",
           "CONDITION_LIMIT"]

#: the fittable surface groups of a box room (its ``room.materials``)
GROUPS = ("walls", "ceiling", "floor")

#: reflectances stay in [RHO_MIN, RHO_MAX]: above, a closed room's reflections converge slowly
#: (and the probes' truncation grows); 0 would be a black group, which has nothing to fit
RHO_MIN, RHO_MAX = 0.01, 0.95

#: forward-difference step of the Jacobian [-]: the ratios are smooth in ρ (curvature ≈ 1 % of the
#: slope per 0.01), so 0.02 keeps the truncation error well below a noisy walk's stderr
STEP = 0.02

#: iterations at most; the fit ends when every step is below STOP stderr
ITERATIONS = 8
STOP = 0.01

#: a step in ρ below which the fit ends whatever the stderr (noise-free walks: ρ to 1e-5) [-]
ABS_STOP = 1e-5


@dataclass(frozen=True)
class RoomFit:
    """A fitted room.

    ============  ==========================================================
    groups        the fitted groups (``room.materials`` keys)
    rho           fitted reflectances [-]
    stderr        their standard errors [-]
    start         the reflectances the fit started from [-]
    correlation   (G, G) correlation of the estimates [-]
    chi2, dof     the weighted residual and its degrees of freedom (2 rows − G)
    p_value       P(χ² ≥ chi2) for a correct model (NaN when σ was estimated)
    sigma         the ratios' σ used: "given" or "residual" (σ̂ from the residual, the value)
    rms           RMS ratio residual [-]
    n_poses       distinct poses of the walk; ``n_rows`` its (pose, LED) rows
    iterations    Gauss–Newton iterations; ``builds`` the room models built (probe sets)
    converged     the last step was below STOP standard errors
    time_s        wall time [s]
    scene         the fitted room as a scene
    ============  ==========================================================
    """

    groups: tuple[str, ...]
    rho: np.ndarray
    stderr: np.ndarray
    start: np.ndarray
    correlation: np.ndarray
    chi2: float
    dof: int
    p_value: float
    sigma: tuple[str, float]
    rms: float
    n_poses: int
    n_rows: int
    iterations: int
    builds: int
    converged: bool
    time_s: float
    scene: Scene = field(repr=False)

    def as_dict(self) -> dict[str, Any]:
        return {"groups": list(self.groups), "reflectance": self.rho.tolist(), "stderr": self.stderr.tolist(),
                "start": self.start.tolist(), "correlation": self.correlation.tolist(), "chi2": self.chi2,
                "dof": self.dof, "chi2_per_dof": self.chi2 / self.dof if self.dof else None,
                "p_value": None if np.isnan(self.p_value) else self.p_value,
                "sigma": {"source": self.sigma[0], "value": self.sigma[1]}, "residual_rms": self.rms,
                "n_poses": self.n_poses, "n_rows": self.n_rows, "iterations": self.iterations,
                "builds": self.builds, "converged": self.converged, "time_s": self.time_s}


def groups_of(scene: Scene, groups=None) -> tuple[str, ...]:
    """The groups to fit: ``groups`` checked, else every group of the room that is not black."""
    room = scene.room
    if room is None:
        raise InputError("room: the scene has no room, so there are no reflectances to calibrate")
    m = room.materials
    if groups is None:
        groups = [g for g in GROUPS if getattr(m, g).bsdf != "black"]
    groups = tuple(groups)
    bad = [g for g in groups if g not in GROUPS]
    if bad or not groups or len(set(groups)) != len(groups):
        raise InputError(f"groups: {list(groups)}; choose distinct ones of {list(GROUPS)}")
    black = [g for g in groups if getattr(m, g).bsdf == "black"]
    if black:
        raise InputError(f"groups: {', '.join(black)} is black in the scene (no reflectance to fit)")
    return groups


def with_rho(scene: Scene, groups: tuple[str, ...], rho) -> Scene:
    """``scene`` with the reflectances of ``groups`` set to ``rho`` (validated: a scene like any)."""
    d = scene.model_dump()
    for g, r in zip(groups, rho):
        d["room"]["materials"][g]["reflectance"] = float(r)
    return scene.model_validate(d)


def _rho0(scene: Scene, groups: tuple[str, ...]) -> np.ndarray:
    return np.array([getattr(scene.room.materials, g).reflectance for g in groups], float)


def check_walk(poses: np.ndarray, n_groups: int) -> np.ndarray:
    """The walk's distinct poses (K, 6), or InputError in one line: fewer than G + 1 poses (χ²
    would have no degrees of freedom to judge the fit with), or all at one point (every pose
    sees the room from the same place: the groups' light cannot be told apart)."""
    poses = np.asarray(poses, float)
    if poses.ndim != 2 or poses.shape[1] != 6 or not np.all(np.isfinite(poses)):
        raise InputError(f"poses: a (N, 6) array of finite known poses, got shape {poses.shape}")
    uniq = np.unique(np.round(poses, 9), axis=0)
    need = n_groups + 1
    if len(uniq) < need:
        raise InputError(f"poses: {len(uniq)} distinct known poses for {n_groups} reflectances; a calibration "
                         f"walk needs at least {need} (better ≥ 10, spread over the room)")
    pts = np.unique(np.round(uniq[:, :3], 3), axis=0)
    if len(pts) < 2:
        x, y, z = pts[0]
        raise InputError(f"poses: all {len(uniq)} poses are at one point ({x:g}, {y:g}, {z:g}) m; a calibration "
                         "walk must move over the room (near the walls and the centre) to tell its surfaces apart")
    return uniq


class _Walk:
    """The walk's rows and the room models built for it (each ρ once)."""

    def __init__(self, scene: Scene, groups, poses, led, opts: HybridOptions, log):
        self.scene, self.groups, self.opts, self.log = scene, groups, opts, log
        self.uniq, self.row = np.unique(np.round(np.asarray(poses, float), 12), axis=0, return_inverse=True)
        self.row = self.row.reshape(-1)
        self.led = np.asarray(led, int)
        self.builds = 0
        self._seen: dict[tuple, np.ndarray] = {}

    def ratios(self, rho) -> np.ndarray:
        """The model's (px, py) per row, (n, 2), at reflectances ``rho``."""
        key = tuple(np.round(rho, 12))
        if key not in self._seen:
            sc = with_rho(self.scene, self.groups, rho)
            m = RoomModel(sc, self.opts, get_probes(sc, self.opts, log=self.log, poses=self.uniq))
            self.builds += 1
            p = forward(m, self.uniq)                                              # (K, L, 2)
            self._seen[key] = p[self.row, self.led]
        return self._seen[key]

    def spread(self, rho) -> np.ndarray:
        """The model's own error per row, (n, 2): the spread of the ratios over the probes'
        replicas, over √K (the error of their mean, which the model uses)."""
        sc = with_rho(self.scene, self.groups, rho)
        ps = get_probes(sc, self.opts, log=self.log, poses=self.uniq)
        K = ps.coeffs.shape[0]
        reps = [forward(RoomModel(sc, self.opts, replace(ps, coeffs=ps.coeffs[k:k + 1])), self.uniq)
                for k in range(K)]
        return np.std(reps, axis=0, ddof=1)[self.row, self.led] / np.sqrt(K)

    def jacobian(self, rho, base) -> np.ndarray:
        """∂(px, py)/∂ρ_g per row, (n, 2, G), forward differences (backward at RHO_MAX)."""
        J = np.empty(base.shape + (len(rho),))
        for g in range(len(rho)):
            h = STEP if rho[g] + STEP <= RHO_MAX else -STEP
            r = np.array(rho, float)
            r[g] += h
            J[..., g] = (self.ratios(r) - base) / h
        return J


def _sigma(sigma, n: int) -> np.ndarray | None:
    if sigma is None:
        return None
    s = np.asarray(sigma, float)
    s = np.broadcast_to(s[:, None] if s.ndim == 1 else s, (n, 2))
    if not np.all(np.isfinite(s)) or np.any(s < 0):
        raise InputError("sigma: the ratios' noise must be finite and ≥ 0")
    return np.sqrt(s ** 2 + ROOM_FLOOR ** 2)            # noise-free data: the model's numerical floor


def fisher(scene: Scene, poses: np.ndarray, led: np.ndarray, sigma, options: HybridOptions | dict | None = None,
           groups=None, log: Callable[[str], None] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(F, J): the Fisher information F = Jᵀ W J (G, G) of the ratios of rows (``poses`` (n, 6),
    ``led`` (n,), ``sigma`` scalar, (n,) or (n, 2)) w.r.t. the reflectances of ``groups`` at the
    scene's own, and J (n, 2, G). √diag(F⁻¹) is the Cramér–Rao bound of the stderr."""
    groups = groups_of(scene, groups)
    opts = engine_options("hybrid", options)
    w = _Walk(scene, groups, poses, led, opts, log)
    rho = _rho0(scene, groups)
    J = w.jacobian(rho, w.ratios(rho))
    s = _sigma(sigma, len(w.led))
    Jw = (J / s[..., None]).reshape(-1, len(groups))
    return Jw.T @ Jw, J


def fit_room(scene: Scene, poses: np.ndarray, led: np.ndarray, px: np.ndarray, py: np.ndarray, sigma=None,
             start=None, groups=None, options: HybridOptions | dict | None = None, iterations: int = ITERATIONS,
             model_error: bool = False, log: Callable[[str], None] | None = None) -> RoomFit:
    """The reflectances of ``groups`` (default: every non-black group) fitted to a walk.

    ``poses`` (n, 6) known [m, rad], ``led`` (n,) the LED index of each row, ``px``, ``py`` (n,) its
    measured ratios, ``sigma`` their noise (scalar, (n,) or (n, 2); None: from the residual);
    ``start`` the reflectances to start from (default the scene's), ``options`` the hybrid
    engine's (its probes); ``model_error``: the probes' replica spread at the start added to a
    given ``sigma`` in quadrature (off by default: measured, it is ≈ 100× below the difference
    between probes of two seeds, so it weights the rows unevenly without covering the model's
    error; module docstring). InputError in one line for a
    walk that is too short or degenerate, or one that does not constrain every group."""
    t0 = time.perf_counter()
    groups = groups_of(scene, groups)
    G = len(groups)
    poses = np.asarray(poses, float)
    led, px, py = np.asarray(led, int), np.asarray(px, float), np.asarray(py, float)
    n = len(poses)
    if not (led.shape == px.shape == py.shape == (n,)):
        raise InputError(f"rows: poses ({n}), led {led.shape}, px {px.shape}, py {py.shape} must have one row each")
    L = len(scene.leds)
    if np.any((led < 0) | (led >= L)):
        raise InputError(f"led: indices must lie in 0…{L - 1}")
    y = np.stack([px, py], axis=1)
    ok = np.all(np.isfinite(y), axis=1)
    if not ok.all():                                     # an LED not measured there: left out
        poses, led, y = poses[ok], led[ok], y[ok]
        sigma = None if sigma is None or np.ndim(sigma) == 0 else np.asarray(sigma)[ok]
    K = len(check_walk(poses, G))
    s = _sigma(sigma, len(led))
    opts = engine_options("hybrid", options)
    w = _Walk(scene, groups, poses, led, opts, log)
    rho = np.clip(_rho0(scene, groups) if start is None else np.broadcast_to(np.asarray(start, float), (G,)),
                  RHO_MIN, RHO_MAX)
    if s is not None and model_error:                   # the model is not exact either: its probes' error
        s = np.sqrt(s ** 2 + w.spread(rho) ** 2)
    rho_start = rho.copy()
    scale = s if s is not None else np.ones_like(y)

    def cost(p):
        return float((((p - y) / scale) ** 2).sum())

    p = w.ratios(rho)
    c = cost(p)
    lam, it, converged = 1e-3, 0, False
    J = None
    while it < iterations:
        J = w.jacobian(rho, p)
        Jw = (J / scale[..., None]).reshape(-1, G)
        rw = ((p - y) / scale).reshape(-1)
        A, g = Jw.T @ Jw, Jw.T @ rw
        _identifiable(A, groups, K)
        it += 1
        while True:                                      # damped until χ² goes down (or no way down)
            step = -np.linalg.solve(A + lam * np.diag(np.diag(A)), g)
            new = np.clip(rho + step, RHO_MIN, RHO_MAX)
            pn = w.ratios(new)
            cn = cost(pn)
            if cn <= c or lam > 1e6:
                break
            lam *= 10
        if cn > c:                                       # at a minimum: nothing lowers χ²
            converged = True
            break
        # a step below STOP stderr changes nothing the data can tell; noise-free, below ABS_STOP
        small = np.all(np.abs(new - rho) <= np.maximum(STOP * np.sqrt(np.diag(np.linalg.inv(A))), ABS_STOP))
        rho, p, c, lam = new, pn, cn, lam / 10
        if small:
            converged = True
            break
    # the covariance at the solution (the Jacobian of the last iteration: its step was negligible)
    Jw = (J / scale[..., None]).reshape(-1, G)
    dof = 2 * len(led) - G
    r = p - y
    if s is None:
        s2 = float((r ** 2).sum()) / max(dof, 1)
        cov, sig, chi2, pv = s2 * np.linalg.inv(Jw.T @ Jw), ("residual", float(np.sqrt(s2))), float(dof), np.nan
    else:
        from scipy.stats import chi2 as chi2_dist

        cov, chi2 = np.linalg.inv(Jw.T @ Jw), c
        sig, pv = ("given", float(np.median(s))), float(chi2_dist.sf(c, dof))
    se = np.sqrt(np.diag(cov))
    return RoomFit(groups=groups, rho=rho, stderr=se, start=rho_start, correlation=cov / np.outer(se, se), chi2=chi2,
                   dof=dof, p_value=pv, sigma=sig, rms=float(np.sqrt((r ** 2).mean())), n_poses=K, n_rows=len(led),
                   iterations=it, builds=w.builds, converged=converged, time_s=time.perf_counter() - t0,
                   scene=with_rho(scene, groups, rho))


#: the Fisher information's condition number beyond which a group is not identifiable
CONDITION_LIMIT = 1e10


def _identifiable(A: np.ndarray, groups: tuple[str, ...], k: int) -> None:
    """InputError naming the groups the walk cannot tell apart (the weakest eigenvector's main
    components), when its Fisher information is (nearly) singular."""
    ev, vec = np.linalg.eigh(A)
    if ev[-1] > 0 and ev[0] > ev[-1] / CONDITION_LIMIT:
        return
    v = np.abs(vec[:, 0])
    names = [groups[i] for i in np.flatnonzero(v > 0.3)]
    raise InputError(f"poses: the {k} poses of the walk do not tell {' and '.join(names)} apart (Fisher "
                     f"information condition {ev[-1] / max(ev[0], 1e-300):.2g}); spread the poses over the room, "
                     "near the walls and the centre, and tilt the receiver")
