"""The ray-traced engine (Mitsuba 3 / Dr.Jit): receiver geometry, room occlusion and multipath.

=================  ==============================================================================
module             what it does
=================  ==============================================================================
engine             the engine as the rest of qadasim sees it (options, checks, seeds); no Mitsuba
plan               what a call traces, resolved once from scene, pose count and options (orders,
                   multipath mode, angular response, photons, replicas); read by the cost check,
                   the tracer and its diagnostics; no Mitsuba
backend            variant, LLVM discovery, threads, kernel cache, ``qadasim doctor``; no Mitsuba
env                sets Dr.Jit's environment; imported first by every module below
receiver_mesh      the receiver assembly as trimesh meshes (plate, hole, housing, window, pads)
scenes             Mitsuba scenes: the room (world frame) and the receiver (body frame)
device             the receiver (scene, entry faces, angular tables) and the room (scene, diffuse
                   table, box bounds) on the device, built once per call
sampling           rank-1 lattices, Kronecker sequences and hashing kernels
leds               LED intensity tables on the device
receiver_trace     rays through the plate, housing and window (Snell + Fresnel) onto the pads
direct             line of sight: visibility and rays from the LEDs through the opening
angular            the receiver's traced angular response, shared by all poses and paths
lighttrace         first-bounce photons from every LED, combined with gathering by MIS
radiance_cache     bounces ≥ 2 from a node grid on the walls of diffuse box rooms
multipath          reflected light per LED, order and delay bin, with standard errors: a tracer
                   whose stages (NEE, scattering, roulette, room paths, cache, CIR) are methods
irradiance_map     the diode-plane irradiance image (preview data)
preview            a Mitsuba picture of the room with the LEDs and the receiver (preview data)
tracer             the engine's render: plan, direct, multipath → ChannelResponse
=================  ==============================================================================

Importing this package imports neither Dr.Jit nor Mitsuba; the modules that do import :mod:`.env`
first, which sets Dr.Jit's environment (LLVM library, kernel cache) before it loads, and
:func:`configure` then chooses the variant. ``render_raytrace`` is loaded on first use.
"""
from .backend import BackendInfo, configure, doctor, info, is_cuda, prepare_environment
from .engine import RaytraceEngine

__all__ = ["RaytraceEngine", "render_raytrace", "configure", "doctor", "info", "is_cuda", "BackendInfo",
           "prepare_environment"]


def __getattr__(name: str):
    if name == "render_raytrace":      # Mitsuba: on first use
        from .tracer import render_raytrace

        return render_raytrace
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
