"""Hybrid engine: direct light exact, reflected light from light probes.

    P_jl(pose) = P_jl^direct  +  Σ_lm c_l,lm(x) · (D(R) k_j)_lm

The direct term is the analytic engine's closed form (``direct = "analytic"``, exact for a box
room, where nothing occludes the line of sight) or the ray tracer's with no reflections
(``direct = "raytrace"``: the receiver's geometry, room occlusion). The reflected term integrates
the probes' radiance (:mod:`.probes`: every order, converged) against the receiver's angular
response K_j(ω) = area_j(ω) cos θ [m²] in harmonics: from the analytic QADA model (its square
hole and window), or from the ray tracer's angular table with ``direct = "raytrace"``.

The response's coefficients k_j are projected once per receiver (cached): a new aperture costs a
projection, not new ray tracing. A pose costs one rotation of k and a dot product per LED
(speed: ``benchmarks/README_hybrid.md``).

Output: ``direct_w`` the direct light, ``multipath_tail_w`` the reflected light of every order
(``multipath_w`` has no separate orders: shape (P, L, Q, 0)), ``stderr_w`` the replicas' standard
error (probes) combined with the ray-traced direct light's; no delay profile (``cir_w`` None: the
probes keep power, not delay). ``meta["probes"]`` names the probes used.
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

from ..channel import ChannelResponse
from ..config import QADA, HybridOptions, Photodiode, RaytraceOptions, Scene
from ..errors import BackendError
from ..geometry import as_poses
from ..sensor.photodiode import photodiode_power
from ..sensor.qada import quadrant_powers
from . import sh
from .analytic import render_analytic
from .probes import ProbeSet, get_probes, reflected_power

__all__ = ["render_hybrid", "response_coeffs", "RESPONSE_RINGS"]

#: Gauss–Legendre rings of the quadrature on which the receiver's response is projected (its
#: kinks, where the aperture's shadow crosses a gap, make it converge as 1/rings²)
RESPONSE_RINGS = 384


_CACHE: dict[tuple, np.ndarray] = {}


def response_coeffs(scene: Scene, degree: int, mode: str = "analytic", seed: int = 0) -> np.ndarray:
    """Harmonic coefficients k_j of the receiver's angular response K_j(ω) (body frame) [m²], (S, Q);
    cached per receiver, degree and mode."""
    rcv = scene.receiver
    key = (rcv.model_dump_json(), degree, mode, seed if mode != "analytic" else 0)
    if key in _CACHE:
        return _CACHE[key]
    nt = RESPONSE_RINGS
    v, _ = sh.quadrature(nt, 2 * nt)
    up = v[:, 2] > 0
    Q = rcv.quadrants
    K = np.zeros((len(v), Q))
    if mode == "analytic":
        cos = v[up, 2]
        # e_plane = cos θ gives area × cos θ [m²]
        K[up] = quadrant_powers(rcv, v[up], cos) if isinstance(rcv, QADA) else photodiode_power(rcv, v[up], cos)
    else:
        try:
            from .raytrace.probes import angular_response   # Mitsuba
        except ImportError as e:
            raise BackendError(f"direct 'raytrace': cannot import Mitsuba/Dr.Jit ({e}); pip install mitsuba") from None
        K[up] = angular_response(scene, v[up], seed=seed)
    k = sh.project_grid(K.T.reshape(Q, nt, 2 * nt), degree).T      # (S, Q)
    if len(_CACHE) >= 16:
        _CACHE.clear()
    _CACHE[key] = k
    return k


def render_hybrid(scene: Scene, poses, options: HybridOptions | None = None,
                  log: Callable[[str], None] | None = None, probes: ProbeSet | None = None,
                  stderr: bool = True) -> ChannelResponse:
    """Direct light exact plus reflected light from the scene's probes (module docstring);
    ``probes`` given, or found/built by :func:`~.probes.get_probes`; ``stderr=False`` skips the
    replicas' standard error (zeros), for callers that evaluate the model many times.

    Raises :class:`~qadasim.engines.probes.ProbeError` for probes that are stale or cannot be
    built for this room, or a pose outside the probed volume."""
    o = options if options is not None else HybridOptions()
    t0 = time.perf_counter()
    poses = as_poses(poses)
    ps = probes if probes is not None else get_probes(scene, o, log, poses=poses)
    t_probe = time.perf_counter() - t0
    if o.direct == "analytic":
        d = render_analytic(scene, poses)
        direct, direct_se, rays, dmeta = d.direct_w, np.zeros_like(d.direct_w), 0, {}
    else:
        from .raytrace import render_raytrace
        d = render_raytrace(scene, poses, RaytraceOptions(bounces=0, samples=o.samples, seed=o.seed,
                                                          progress=o.progress))
        direct, direct_se, rays = d.direct_w, d.stderr_w, d.rays_traced
        dmeta = {k: d.meta[k] for k in ("variant", "threads", "samples", "direct_replicas")}
    t1 = time.perf_counter()
    k = response_coeffs(scene, ps.degree, o.direct, o.seed)
    refl, refl_se = reflected_power(ps, poses, k, stderr=stderr)
    if refl_se is None:
        refl_se = np.zeros_like(refl)
    t_refl = time.perf_counter() - t1
    power = direct + refl
    rcv = scene.receiver
    resp_a_w = rcv.responsivity_a_per_w if isinstance(rcv, Photodiode) else rcv.diode.responsivity_a_per_w
    P, L, Q = power.shape
    meta = dmeta | {
        "options": {k: v for k, v in o.given().items() if k not in ("progress",)},
        "direct": o.direct, "bounces": "all", "orders_traced": 0, "multipath_mode": "probes",
        "probes": {"key": ps.key, "degree": ps.degree, "replicas": int(ps.coeffs.shape[0]),
                   "step_m": o.probe_step_m, "heights_m": [float(z) for z in ps.zs],
                   "build_time_s": ps.meta.get("time_s"), "cache_orders": ps.meta.get("cache_orders"),
                   "truncation_error": ps.meta.get("truncation_error")},
        "direct_stderr_w": direct_se, "multipath_tail_stderr_w": refl_se, "multipath_total_stderr_w": refl_se,
        "time_s": {"probes": t_probe, "direct": t1 - t0 - t_probe, "multipath": t_refl,
                   "total": time.perf_counter() - t0},
    }
    return ChannelResponse(poses=poses, led_ids=scene.led_ids, power_w=power, current_a=resp_a_w * power,
                           status=d.status, direct_w=direct, multipath_w=np.zeros((P, L, Q, 0)),
                           multipath_tail_w=refl, stderr_w=np.sqrt(direct_se**2 + refl_se**2),
                           engine="hybrid", rays_traced=int(rays), meta=meta,
                           led_power_w=np.array([led.power_w for led in scene.leds]))
