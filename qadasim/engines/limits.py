"""Cost and memory of a render, estimated before any work, with the bounds that refuse runaways.

The ray tracer's work is split into lanes of fixed size, so its memory does not grow with the
sample counts; what grows is its time, and the delay histogram of the channel impulse response.
:func:`check_raytrace` refuses a call's :class:`~qadasim.engines.raytrace.plan.Plan` (what it traces, resolved
from the scene and the options), with :class:`~qadasim.errors.ResourceError` naming the option:

==================  ============================================================================
bound               why
==================  ============================================================================
``bounces`` ≤ 100   a reflection order beyond 100 carries < 0.8¹⁰⁰ ≈ 2·10⁻¹⁰ of the light in any
                    room with ρ ≤ 0.8, and each order costs one more pass (hours for thousands)
rays ≤ 10¹²         the estimated rays of the call (direct: P·L·samples; multipath: 4·P·paths per
                    order, times L + 1 for the next-event rays; photons: L·photons per order,
                    when the plan traces them);
                    10¹² rays are about 14 h at 20 Mrays/s
memory              the response (P·L·Q·(B + 3) floats) and the CIR histogram (P·L·Q·T bins,
                    T = :func:`cir_bins`, three 8-byte copies) against the
                    memory available (:mod:`qadasim.config.resources`)
==================  ============================================================================

The light probes (:func:`check_probes`, before a set is built: ``qadasim probes build`` and the
hybrid engine) are refused, with the options to change, beyond

==================  ============================================================================
work ≤ 10¹⁰         K·N·(D + L·n_θ·S): K replicas, N probe points (x × y × planes), D = 2n_θ²
                    directions traced from each, the projection of L LEDs' rings on S = (n + 1)²
                    harmonics; the default probes of a 2 m × 2 m grid (625 points, degree 16, 128
                    directions, 4 replicas) are 4.5·10⁸, about 30 s on two cores: the bound is
                    about 20 times that
memory              the coefficients (K·N·L·S float32) and a launch's radiance and harmonics
                    (L·24 points·(2.5·D + n_θ·S) float64)
==================  ============================================================================

The counts themselves have upper bounds in :class:`~qadasim.config.RaytraceOptions` (``samples``,
``paths``, ``photons``).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..config import Scene
from ..config.options import MAX_BOUNCES
from ..config.resources import check_memory
from ..errors import ResourceError

if TYPE_CHECKING:
    from .raytrace.plan import Plan

__all__ = ["MAX_BOUNCES", "MAX_RAYS", "MAX_ENTRIES", "LIGHT_LANES", "MAX_PROBE_WORK", "SPEED_OF_LIGHT", "TAIL_EXTENTS", "cir_bins", "raytrace_cost",
           "check_raytrace", "probe_cost", "check_probes"]


MAX_RAYS = 1e12
#: entries of one Dr.Jit array at most (jit_var_literal refuses 2^32 and more)
MAX_ENTRIES = 2**32
#: lanes the photons' connection launch aims at (lighttrace.connect: sub-lanes per pose and LED)
LIGHT_LANES = 1 << 16
#: the light probes' work bound [samples] (module docstring)
MAX_PROBE_WORK = 1e10
#: probe points per launch of the probes' tracer (:func:`qadasim.engines.raytrace.probes.build_probes`)
PROBE_CHUNK = 24
SPEED_OF_LIGHT = 299_792_458.0  # [m/s]

#: delay bins of a converged tail reach this many room diagonals beyond the last traced order
TAIL_EXTENTS = 4


def cir_bins(orders: int, extent_m: float, bin_s: float, tail: bool) -> int:
    """Delay bins of a CIR with ``orders`` traced reflection orders (and, with ``tail``, the
    converged rest), every segment at most ``extent_m`` long (the ray tracer allocates this)."""
    return int(math.ceil((orders + 1 + (TAIL_EXTENTS if tail else 0)) * extent_m / SPEED_OF_LIGHT / bin_s)) + 1


def _extent(scene: Scene, poses: np.ndarray) -> float:
    """Longest straight path that matters [m]: the room's diagonal, or in free space the farthest
    LED from any pose."""
    if scene.room is not None:
        return float(np.linalg.norm(scene.room.size_m))
    d = np.linalg.norm(poses[:, None, :3] - scene.led_positions[None], axis=-1)
    return float(d.max()) if d.size else 0.0


def raytrace_cost(scene: Scene, poses: np.ndarray, plan: Plan) -> dict[str, float]:
    """Estimated ``rays``, ``cir_bins`` and ``memory_bytes`` of a ray-traced render of ``plan``
    (table above)."""
    P, L, Q = len(poses), len(scene.leds), scene.receiver.quadrants
    B = plan.passes
    rays = P * L * plan.samples
    if B > 0:
        rays += B * (P * plan.paths * (L + 1) + L * plan.photons * plan.multipath_replicas)
    T = cir_bins(plan.orders, _extent(scene, poses), plan.cir_bin_s, plan.tail)
    mem = 8.0 * P * L * Q * (B + 3) + 3 * 8.0 * P * L * Q * T
    entries = float(P * L * Q * T)
    if B > 0 and plan.photons > 0:     # the photons' CIR: one copy per sub-lane (lighttrace.connect)
        S = max(1, min(plan.photons, -(-LIGHT_LANES // max(P * L, 1))))
        entries = float(P * L * S * Q * T)
        mem += 4.0 * entries
    return {"rays": float(rays), "cir_bins": float(T), "memory_bytes": mem, "bounces": B, "entries": entries}


def check_raytrace(scene: Scene, poses: np.ndarray, plan: Plan) -> None:
    """Refuse a ray-traced render of ``plan`` whose cost is beyond the bounds (module docstring)."""
    B = plan.orders
    if B > MAX_BOUNCES:
        raise ResourceError(f"bounces: {B} reflection orders is beyond the bound of {MAX_BOUNCES} "
                            "(each order costs a pass; beyond 100 the light left is < 1e-9 of it)")
    c = raytrace_cost(scene, poses, plan)
    if c["rays"] > MAX_RAYS:
        raise ResourceError(f"samples/paths/photons: this render would trace about {c['rays']:.2g} rays "
                            f"(bound {MAX_RAYS:.0e}, about 14 h at 20 Mrays/s); lower --samples, --paths, "
                            "--photons or --bounces, or render fewer poses per call")
    if c["entries"] >= MAX_ENTRIES:
        raise ResourceError(f"cir_bin_s: {c['cir_bins']:.3g} delay bins of {plan.cir_bin_s:g} s make an array of "
                            f"{c['entries']:.3g} entries, beyond Dr.Jit's 2^32; raise --cir-bin-s or render fewer "
                            "poses per call")
    check_memory(c["memory_bytes"], f"the ray tracer's response and CIR ({c['cir_bins']:.3g} delay bins of "
                 f"{plan.cir_bin_s:g} s)", "raise --cir-bin-s, lower --bounces, or render fewer poses per call")


def _probe_axis_nodes(lo: float, hi: float, step: float) -> float:
    """Nodes of a probe axis (:func:`qadasim.engines.probes.probe_grid`: every ``step`` and four
    more near the ends), counted without building it."""
    n = max(2.0, math.floor((hi - lo) / step + 0.5) + 1.0)
    return n + (4.0 if n > 2 else 0.0)


def probe_cost(scene: Scene, opts, n_planes: int) -> dict[str, float]:
    """Estimated ``points``, ``work`` [samples] and ``memory_bytes`` of building the light probes
    of ``scene`` with the hybrid options ``opts`` on ``n_planes`` planes (module docstring)."""
    g = scene.grid
    N = _probe_axis_nodes(*g.x_m, opts.probe_step_m) * _probe_axis_nodes(*g.y_m, opts.probe_step_m) * n_planes
    K, L, nt = opts.replicas, len(scene.leds), opts.directions
    S = (opts.degree + 1) ** 2
    D = 2.0 * nt * nt
    work = K * N * (D + L * nt * S)
    mem = 4.0 * K * N * L * S + 8.0 * N * L * S + 8.0 * L * min(N, PROBE_CHUNK) * (2.5 * D + nt * S)
    return {"points": N, "directions": D, "harmonics": float(S), "work": work, "memory_bytes": mem}


def check_probes(scene: Scene, opts, n_planes: int) -> None:
    """Refuse building light probes whose work or memory is beyond the bounds (module docstring),
    before any of it is done; the message names the options and how to lower them."""
    c = probe_cost(scene, opts, n_planes)
    fix = ("raise --probe-step-m, lower --degree, --directions or --replicas, or give fewer "
           "--probe-heights-m")
    if c["work"] > MAX_PROBE_WORK:
        raise ResourceError(
            f"probe_step_m/degree/directions: these light probes would take about {c['work']:.2g} samples "
            f"({c['points']:,.0f} points × {opts.replicas} replicas × ({c['directions']:,.0f} directions + the "
            f"projection on {c['harmonics']:.0f} harmonics)), beyond the bound of {MAX_PROBE_WORK:.0e} (about 20 "
            f"times the default probes, several minutes); {fix}")
    check_memory(c["memory_bytes"], f"the light probes ({c['points']:,.0f} points, degree {opts.degree}, "
                 f"{opts.directions} directions)", fix)
