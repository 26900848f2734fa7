"""Room-aware estimation: fit the pose to the measured ratios with an assumed room's forward model.

Each LED's measured ratio mixes its direct light D (which the pinhole/QADA model describes) and
its reflected light R (which pulls the ratios towards the room's average, ≈ 0.6× in the paper's
room):

    p_meas = (p_D · D + p_R · R) / (D + R) ,   p_D = p_meas · (1 + f) − f · p_R ,  f = R / D

An assumed room (a scene of its own, with its light probes: :mod:`qadasim.engines.probes`)
predicts D and R at any pose, so the estimator finds the pose whose predicted ratios match the
measured ones: least squares over the six pose parameters (:func:`fit`, Levenberg–Marquardt,
batched), from the pose of a start table whose predicted ratios are nearest the measured ones
(:func:`starts`; no PnP and no pinhole model, so the start does not inherit their bias). Only
ratios of each LED's own light enter, so the LEDs' absolute power cancels; the room's
reflectances, the receiver's height and missing furniture do not.

Why not the simpler iteration "pose → (f, p_R) there → corrected ratios → PnP → pose": in the
paper's room f ≈ 3, and the correction f·p_R moves faster with the assumed pose than the direct
light's ratios do (≈ 0.75 against ≈ 0.55 per metre), so the iteration diverges from any start
but the truth (measured). The fit has no such gain.

The model exists inside the probed volume: the reflected light is evaluated at the pose clamped
into it (its x-y box, between its lowest and highest plane), the direct light at the pose
itself. An assumed scene without a room gives the same fit on the direct light alone (the same
estimator in free space).

==============  ==========================================================
RoomModel       the assumed scene, its hybrid options and probes
room_model      build one, checking its LEDs against the true scene's
forward         the model's ratios at poses
fit             least squares of the pose
starts          start poses from the ratio-space table
predict         (f, p_Rx, p_Ry) per pose and LED, the reflected light's share and ratios
correct         the direct light's ratios from the measured ones, given (f, p_R)
judge           the fit's ratio residual against the noise expected of it (χ² test)
==============  ==========================================================

A residual below ``RESIDUAL_LIMIT`` only says the model sees the LEDs; whether it *explains*
the ratios is :func:`judge`'s question: the residual at the fitted pose against the ratio noise
expected (e.g. :func:`qadasim.signal.predict_ratio_std`, plus the render's Monte Carlo error),
``ROOM_FLOOR`` added in quadrature for noise-free data. Line-of-sight ratios fitted with a room
model, a receiver upside down, a pose outside the probed volume: the fit finds some pose, its
residual is 10²…10⁴× the floor, and :func:`judge` says ``poor_fit`` (issue 23.9).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import QADA, HybridOptions, Scene, load_scene
from ..engines import engine_options
from ..engines.analytic import render_analytic
from ..engines.hybrid import render_hybrid, response_coeffs
from ..engines.probes import ProbeSet, get_probes, reflected_power
from ..errors import InputError
from ..sensor.qada import ratios
from .residual import FALSE_ALARM, ROOM_FLOOR, chi2_test

__all__ = ["RoomModel", "room_model", "check_assumed", "forward", "fit", "judge", "starts", "start_table", "predict", "correct",
           "ITERATIONS",
           "TOLERANCE", "STEPS", "YAW_STEP_DEG", "RESIDUAL_LIMIT"]

#: Levenberg–Marquardt iterations at most, and the relative cost change that ends them [-]
ITERATIONS = 60
TOLERANCE = 1e-6

#: RMS ratio residual of a fit at which the model explains nothing: ratios lie in [−1, 1], so a
#: residual of 1 is what any pose achieves (e.g. a detected LED the model sees no light from)
RESIDUAL_LIMIT = 1.0


@dataclass
class RoomModel:
    """An assumed room for the room-aware estimator.

    ============  ==========================================================
    scene         the assumed scene (its room, LEDs and receiver); free space: direct light only
    options       the hybrid engine's options (its probes)
    probes        the assumed room's probes, covering the poses' heights (None in free space)
    heights       the start table's heights in free space [m]
    iterations    the fit's iterations at most
    tolerance     the relative cost change that ends the fit [-]
    ============  ==========================================================
    """

    scene: Scene
    options: HybridOptions
    probes: ProbeSet | None
    iterations: int = ITERATIONS
    tolerance: float = TOLERANCE
    heights: tuple[float, ...] = ()

    @property
    def name(self) -> str:
        return self.scene.name


def check_assumed(true_scene: Scene, assumed: Scene | str) -> Scene:
    """The assumed scene, loaded and checked against the true one: the same LEDs (ids, codes,
    positions: the fit and the PnP use them) and a QADA receiver; InputError naming the cause."""
    sc = load_scene(assumed)
    ids_t, ids_a = true_scene.led_ids, sc.led_ids
    if ids_t != ids_a:
        raise InputError(f"room_model: the assumed room's LEDs {ids_a} differ from the true scene's {ids_t}")
    for a, b in zip(true_scene.leds, sc.leds):
        if a.code != b.code:
            raise InputError(f"room_model: LED {a.id} has code {b.code} in the assumed room, {a.code} in the true scene")
        if not np.allclose(a.position_m, b.position_m, atol=1e-9):
            raise InputError(f"room_model: LED {a.id} is at {list(b.position_m)} m in the assumed room, "
                             f"{list(a.position_m)} m in the true scene (the fit uses the true positions)")
    if not isinstance(sc.receiver, QADA):
        raise InputError("room_model: the assumed scene's receiver must be a QADA")
    return sc


def room_model(true_scene: Scene, assumed: Scene | str, poses: np.ndarray | None = None,
               options: HybridOptions | dict | None = None, iterations: int = ITERATIONS,
               tolerance: float = TOLERANCE) -> RoomModel:
    """The assumed room ``assumed`` for estimating in ``true_scene`` (probes built for the
    heights of ``poses`` when missing).

    Raises :class:`~qadasim.errors.InputError` naming the cause when the assumed room has other
    LEDs (ids, codes or positions) or another receiver type than the true scene."""
    sc = check_assumed(true_scene, assumed)
    o = engine_options("hybrid", options)
    if sc.room is None:                      # free space: the same fit on the direct light alone
        zs = np.unique(np.round(np.asarray(poses)[:, 2], 6)) if poses is not None else [sc.grid.z_m]
        return RoomModel(sc, o, None, int(iterations), float(tolerance), tuple(float(z) for z in zs))
    ps = get_probes(sc, o, poses=poses)
    return RoomModel(sc, o, ps, int(iterations), float(tolerance))


def _axes(model: RoomModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if model.probes is not None:
        return model.probes.xs, model.probes.ys, model.probes.zs
    g = model.scene.grid
    ax = lambda lo, hi: np.linspace(lo, hi, max(2, int(round((hi - lo) / g.step_m)) + 1))
    return ax(*g.x_m), ax(*g.y_m), np.array(model.heights)


def _clamp(model: RoomModel, poses: np.ndarray) -> np.ndarray:
    xs, ys, zs = _axes(model)
    lo, hi = np.array([xs[0], ys[0], zs[0]]), np.array([xs[-1], ys[-1], zs[-1]])
    out = np.array(poses, float, copy=True)
    out[:, :3] = np.clip(out[:, :3], lo, hi)
    return out


def predict(model: RoomModel, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(f, p_Rx, p_Ry), each (N, L), at ``poses`` (N, 6) clamped into the probed volume; NaN
    where the model predicts no direct light."""
    p = _clamp(model, poses)
    resp = render_hybrid(model.scene, p, model.options, probes=model.probes, stderr=False)
    D, R = resp.direct_w, resp.multipath_tail_w
    d = D.sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(d > 0, R.sum(-1) / d, np.nan)
    rx, ry = ratios(R)
    return f, rx, ry


def correct(px: np.ndarray, py: np.ndarray, f: np.ndarray, rx: np.ndarray, ry: np.ndarray):
    """The direct light's ratios from the measured ones (module docstring)."""
    return px * (1 + f) - f * rx, py * (1 + f) - f * ry


def forward(model: RoomModel, poses: np.ndarray) -> np.ndarray:
    """The model's ratios (N, L, 2) at ``poses`` (N, 6): direct and reflected light together."""
    poses = np.asarray(poses, float)
    direct = render_analytic(model.scene, poses).direct_w
    if model.probes is None:
        return np.stack(ratios(direct), axis=-1)
    k = response_coeffs(model.scene, model.probes.degree)
    refl, _ = reflected_power(model.probes, _clamp(model, poses), k, stderr=False)   # the room's light: clamped
    return np.stack(ratios(direct + refl), axis=-1)


#: yaw step of the start table [deg]
YAW_STEP_DEG = 15.0


def start_table(model: RoomModel) -> tuple[np.ndarray, np.ndarray]:
    """The model's ratios (M, L, 2) on a table of poses (M, 6): every probe point of every plane,
    upright, at yaws every ``YAW_STEP_DEG`` (cached on the model)."""
    if getattr(model, "_table", None) is None:
        xs, ys, zs = _axes(model)
        yaw = np.radians(np.arange(0.0, 360.0, YAW_STEP_DEG))
        Z, Y, X, G = np.meshgrid(zs, ys, xs, yaw, indexing="ij")
        poses = np.stack([X.ravel(), Y.ravel(), Z.ravel(), 0 * X.ravel(), 0 * X.ravel(), G.ravel()], axis=1)
        model._table = (poses, forward(model, poses))
    return model._table


def starts(model: RoomModel, p_meas: np.ndarray, valid: np.ndarray, rank: int = 0) -> np.ndarray:
    """Start poses (N, 6): the table pose whose model ratios are the ``rank``-th nearest the
    measured ones (over the valid LEDs): no solver and no pinhole model, so the start does not
    inherit their bias."""
    from scipy.spatial import cKDTree

    poses, tab = start_table(model)
    M, L, _ = tab.shape
    out = np.empty((len(p_meas), 6))
    full = valid.all(1)
    tab = np.nan_to_num(tab, nan=9.0)                                  # an LED the table pose cannot see
    if full.any():
        tree = cKDTree(tab.reshape(M, -1))
        idx = tree.query(p_meas[full].reshape(-1, 2 * L), k=rank + 1)[1]
        out[full] = poses[idx if rank == 0 else idx[:, rank]]
    for i in np.flatnonzero(~full):                                    # LEDs missing: masked distance
        m = valid[i]
        d = ((tab[:, m] - p_meas[i, m]) ** 2).sum((1, 2)) if m.any() else np.zeros(M)
        out[i] = poses[int(np.argsort(d)[min(rank, M - 1)])]
    return out


#: finite-difference steps of the fit: position [m], angles [rad]
STEPS = np.array([1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4])


def fit(model: RoomModel, p_meas: np.ndarray, valid: np.ndarray, start: np.ndarray
        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least squares of the measured ratios against the model's, over the pose (Levenberg–
    Marquardt, batched over N poses, forward differences).

    ``p_meas`` (N, L, 2), ``valid`` (N, L), ``start`` (N, 6). Returns (poses (N, 6), converged
    (N,), RMS residual (N,))."""
    iterations, tolerance = model.iterations, model.tolerance
    N, L, _ = p_meas.shape
    w = np.repeat(valid, 2, axis=1).astype(float)                         # (N, 2L)
    y = np.nan_to_num(p_meas.reshape(N, 2 * L))

    def res(x, i):      # an LED the model sees no light from at x: far off (as in the start table)
        f = np.nan_to_num(forward(model, x).reshape(-1, 2 * L), nan=9.0)
        return np.where(w[i] > 0, f - y[i], 0.0)
    x = np.array(start, float, copy=True)
    r = res(x, slice(None))
    cost = (r ** 2).sum(1)
    lam = np.full(N, 1e-3)
    done = np.zeros(N, bool)
    eye = np.eye(6)
    for _ in range(iterations):
        act = np.flatnonzero(~done)
        if not len(act):
            break
        xa = x[act]
        pert = np.repeat(xa[:, None], 6, axis=1) + eye[None] * STEPS      # (n, 6, 6)
        rp = res(pert.reshape(-1, 6), np.repeat(act, 6)).reshape(len(act), 6, 2 * L)
        J = (rp - r[act, None]) / STEPS[None, :, None]                     # (n, 6, 2L): dr/dθ_k
        A = np.einsum("nki,nli->nkl", J, J)
        g = np.einsum("nki,ni->nk", J, r[act])
        D = np.einsum("nkk->nk", A) + 1e-12
        step = -np.linalg.solve(A + lam[act, None, None] * D[:, :, None] * eye, g[..., None])[..., 0]
        xn = xa + step
        rn = res(xn, act)
        cn = (rn ** 2).sum(1)
        better = cn < cost[act]
        i_b = act[better]
        x[i_b], r[i_b], lam[i_b] = xn[better], rn[better], lam[i_b] / 3
        small = np.abs(cost[i_b] - cn[better]) <= tolerance * np.maximum(cost[i_b], 1e-12) + 1e-20
        small |= np.max(np.abs(step[better]) / STEPS, axis=1) < 1e-2     # < 1 µm and 1 µrad
        cost[i_b] = cn[better]
        done[i_b[small]] = True
        worse = act[~better]
        lam[worse] *= 4
        done[worse[lam[worse] > 1e8]] = True                                # no way down: at a minimum
    done &= np.isfinite(cost)
    return x, done, np.sqrt(cost / np.maximum(w.sum(1), 1))


def judge(model: RoomModel, poses: np.ndarray, p_meas: np.ndarray, valid: np.ndarray, sigma,
          false_alarm: float = FALSE_ALARM) -> tuple[np.ndarray, np.ndarray]:
    """Whether the model explains the measured ratios at the fitted poses.

    ``poses`` (N, 6) from :func:`fit`, ``p_meas`` (N, L, 2), ``valid`` (N, L), ``sigma`` the
    ratios' expected noise, scalar, (N, L) or broadcast to (N, L, 2) (0: noise-free; NaN:
    unknown, no test). The
    residual r = forward(pose) − p_meas over the valid ratios is tested by
    :func:`~qadasim.estimate.residual.chi2_test` (``ROOM_FLOOR`` in quadrature, 2n − 6 degrees of
    freedom for n LEDs). Returns (N,) bool poor fits and (N,) reasons (``""`` where it passes);
    a pose that is not finite is not judged (its fit failed, and says so)."""
    poses = np.asarray(poses, float)
    p_meas = np.asarray(p_meas, float)
    N, L, _ = p_meas.shape
    fin = np.all(np.isfinite(poses), axis=1)
    r = np.full((N, L, 2), np.nan)
    if fin.any():
        r[fin] = forward(model, poses[fin]) - p_meas[fin]
    used = np.repeat(np.asarray(valid, bool)[..., None], 2, axis=-1) & fin[:, None, None]
    s = np.asarray(sigma, float)
    s = np.broadcast_to(s[..., None] if s.ndim == 2 else s, (N, L, 2))        # (N, L): both axes alike
    return chi2_test(r.reshape(N, -1), s.reshape(N, -1), used.reshape(N, -1), ROOM_FLOOR, "ratio residual",
                     1.0, "", false_alarm)
