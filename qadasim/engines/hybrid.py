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
probes keep power, not delay). ``diagnostics`` (:class:`~qadasim.channel.HybridDiagnostics`) names
the probes used.

Studies: every chunk shares one set of probes (the probes' own seed, not the study's, so probes
built by ``qadasim probes build`` or an earlier run serve; :meth:`HybridEngine.prepare` builds any
that are missing once before the chunks).
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

from ..channel import ChannelResponse, HybridDiagnostics, ProbeUse
from ..config import QADA, HybridOptions, RaytraceOptions, Scene
from ..geometry import as_poses
from ..sensor.photodiode import photodiode_power
from ..sensor.qada import mirror_symmetric, quadrant_powers
from . import sh
from .analytic import check_receiver, render_analytic
from .base import MITSUBA, Engine, backend_errors
from .limits import check_probes
from .probes import ProbeSet, check_inside, get_probes, probe_heights, reflected_power

__all__ = ["HybridEngine", "render_hybrid", "response_coeffs", "RESPONSE_RINGS"]


class HybridEngine(Engine):
    """Direct light exact, reflected light of every order from light probes (module docstring)."""

    name = "hybrid"
    options = HybridOptions
    requires = MITSUBA
    install = "pip install mitsuba (the light probes are traced with it)"
    summary = "direct light exact, reflected light from light probes built once per room"
    reflections = True
    gain_coverage = "grid"          # cheap per pose: the gain's whole grid

    def check(self, scene: Scene, poses: np.ndarray, opts: HybridOptions) -> None:
        if opts.direct == "analytic":
            check_receiver(scene)       # a reflective hood: before any probes are built
        if opts.probes is None and scene.room is not None:      # probes to build (or found in the cache)
            check_probes(scene, opts, len(probe_heights(scene, opts, poses)))
        super().check(scene, poses, opts)

    def render(self, scene: Scene, poses: np.ndarray, opts: HybridOptions, log=None) -> ChannelResponse:
        ps = get_probes(scene, opts, log, poses=poses)
        check_inside(ps, poses)                       # before any direct light is traced
        return render_hybrid(scene, poses, opts, probes=ps)

    def chunk_options(self, opts: HybridOptions, seed: int, chunk: int) -> HybridOptions:
        """One set of probes for every chunk and every command: the probes' own seed (the option
        ``seed``, 0 by default), not the study's, so probes built once (``qadasim probes build``, an
        earlier render or study) serve every study of the same room."""
        return self.with_options(opts, progress=False)

    def describe(self, response: ChannelResponse) -> str:
        d = response.diagnostics
        p = d.probes if isinstance(d, HybridDiagnostics) else None
        planes = "" if p is None else (f" (degree {p.degree}, {p.replicas} replicas, planes at z = "
                                       f"{', '.join(f'{z:g}' for z in p.heights_m)} m)")
        direct = "ray-traced" if isinstance(d, HybridDiagnostics) and d.direct == "raytrace" else "exact"
        return f"engine hybrid: direct light {direct}, every reflection order from light probes{planes}"

    def prepare(self, scene: Scene, opts: HybridOptions, poses: np.ndarray, log=None) -> None:
        get_probes(scene, opts, log, poses=poses)

    def gain_options(self, response: ChannelResponse) -> HybridOptions:
        """The response's options, the probes found in the cache (not a given file), no bar."""
        given = {k: v for k, v in response.options.given().items() if k != "probes"}
        return self.with_options(given, progress=False)

    def gain_poses(self, poses: np.ndarray, response: ChannelResponse, heights: np.ndarray | None = None
                   ) -> np.ndarray:
        """At the response's probe planes (the nearest one): no plane is built for the gain alone.
        With ``heights`` (a study's, whose planes :meth:`prepare` built) and planes found from the
        poses (no probe file or heights given), at the nearest of those instead: every chunk then
        renders the gain alike."""
        probes = response.diagnostics.probes if isinstance(response.diagnostics, HybridDiagnostics) else None
        if probes is None or not probes.heights_m:
            return poses
        at = poses.copy()
        hz = np.asarray(probes.heights_m, float)
        o = response.options
        if heights is not None and len(heights) and not o.probe_heights_m and not o.probes:
            hz = np.unique(np.round(np.asarray(heights, float), 6))       # as probe_heights finds them
        at[:, 2] = hz[np.argmin(np.abs(at[:, 2:3] - hz[None]), axis=1)]
        return at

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
    # the polygon model's symmetric receivers (a round hole) on a quarter of the azimuths; the
    # square hole's closed form is cheap and stays bitwise as it was
    if mode == "analytic" and isinstance(rcv, QADA) and not rcv.aperture.axis_aligned and mirror_symmetric(rcv):
        K = _mirrored_response(rcv, v, nt, 2 * nt)
    elif mode == "analytic":
        cos = v[up, 2]
        # e_plane = cos θ gives area × cos θ [m²]
        K[up] = quadrant_powers(rcv, v[up], cos) if isinstance(rcv, QADA) else photodiode_power(rcv, v[up], cos)
    else:
        with backend_errors("direct 'raytrace'"):
            from .raytrace.probes import angular_response   # Mitsuba
        K[up] = angular_response(scene, v[up], seed=seed)
    k = sh.project_grid(K.T.reshape(Q, nt, 2 * nt), degree).T      # (S, Q)
    if len(_CACHE) >= 16:
        _CACHE.clear()
    _CACHE[key] = k
    return k


#: the quadrants under the mirrors x → −x (Q1 ↔ Q2, Q3 ↔ Q4) and y → −y (Q1 ↔ Q4, Q2 ↔ Q3)
_MIRROR_X, _MIRROR_Y = [1, 0, 3, 2], [3, 2, 1, 0]


def _mirrored_response(rcv: QADA, v: np.ndarray, n_theta: int, n_phi: int) -> np.ndarray:
    """K_j on the quadrature (n_theta·n_phi, 4) of a receiver symmetric under both mirrors: traced
    on the first quarter of azimuths (φ ∈ [0, π/2]), the rest by the mirrors (φ → π − φ, φ → −φ
    are nodes too, n_phi a multiple of 4): a quarter of the work."""
    grid = v.reshape(n_theta, n_phi, 3)
    quarter = grid[:, : n_phi // 4 + 1].reshape(-1, 3)
    Kq = np.zeros((len(quarter), 4))
    up = quarter[:, 2] > 0
    Kq[up] = quadrant_powers(rcv, quarter[up], quarter[up, 2])       # e_plane = cos θ: area × cos θ [m²]
    Kq = Kq.reshape(n_theta, -1, 4)
    K = np.empty((n_theta, n_phi, 4))
    k = np.arange(n_phi)
    first = k <= n_phi // 4
    K[:, first] = Kq[:, k[first]]
    second = (k > n_phi // 4) & (k <= n_phi // 2)
    K[:, second] = Kq[:, n_phi // 2 - k[second]][..., _MIRROR_X]
    rest = k > n_phi // 2
    K[:, rest] = K[:, n_phi - k[rest]][..., _MIRROR_Y]
    return K.reshape(-1, 4)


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
        direct, direct_se, rays, d_diag = d.direct_w, np.zeros_like(d.direct_w), 0, None
    else:
        with backend_errors("direct 'raytrace'"):
            from .raytrace import render_raytrace
        d = render_raytrace(scene, poses, RaytraceOptions(bounces=0, samples=o.samples, seed=o.seed,
                                                          progress=o.progress))
        direct, direct_se, rays, d_diag = d.direct_w, d.stderr_w, d.rays_traced, d.diagnostics
    t1 = time.perf_counter()
    k = response_coeffs(scene, ps.degree, o.direct, o.seed)
    refl, refl_se = reflected_power(ps, poses, k, stderr=stderr)
    if refl_se is None:
        refl_se = np.zeros_like(refl)
    t_refl = time.perf_counter() - t1
    power = direct + refl
    resp_a_w = scene.led_responsivity[:, None]               # (L, 1): each LED's light
    P, L, Q = power.shape
    use = ProbeUse(key=ps.key, degree=ps.degree, replicas=int(ps.coeffs.shape[0]), step_m=o.probe_step_m,
                   heights_m=[float(z) for z in ps.zs], build_time_s=ps.meta.get("time_s"),
                   cache_orders=ps.meta.get("cache_orders"), truncation_error=ps.meta.get("truncation_error"))
    diag = HybridDiagnostics(direct=o.direct, probes=use, direct_raytrace=d_diag,
                             time_s={"probes": t_probe, "direct": t1 - t0 - t_probe, "multipath": t_refl,
                                     "total": time.perf_counter() - t0})
    return ChannelResponse(poses=poses, led_ids=scene.led_ids, power_w=power, current_a=resp_a_w * power,
                           status=d.status, direct_w=direct, multipath_w=np.zeros((P, L, Q, 0)),
                           multipath_tail_w=refl, stderr_w=np.sqrt(direct_se**2 + refl_se**2),
                           engine="hybrid", rays_traced=int(rays),
                           led_power_w=np.array([led.power_w for led in scene.leds]),
                           direct_stderr_w=direct_se, multipath_tail_stderr_w=refl_se, reflected_stderr_w=refl_se,
                           options=o, diagnostics=diag)
