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

__all__ = ["MAX_BOUNCES", "MAX_RAYS", "SPEED_OF_LIGHT", "TAIL_EXTENTS", "cir_bins", "raytrace_cost", "check_raytrace"]


MAX_RAYS = 1e12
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
    return {"rays": float(rays), "cir_bins": float(T), "memory_bytes": mem, "bounces": B}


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
    check_memory(c["memory_bytes"], f"the ray tracer's response and CIR ({c['cir_bins']:.3g} delay bins of "
                 f"{plan.cir_bin_s:g} s)", "raise --cir-bin-s, lower --bounces, or render fewer poses per call")
