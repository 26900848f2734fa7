"""The ray tracer as an engine (:class:`~qadasim.engines.base.Engine`): what the rest of qadasim sees
of it without importing Mitsuba — its options, checks, seed policy and the settings the automatic
gain re-renders with. Rendering imports :mod:`.tracer` (Mitsuba) on first use."""
from __future__ import annotations

import numpy as np

from ...channel import ChannelResponse, RaytraceDiagnostics
from ...config import QADA, Photodiode, RaytraceOptions, Scene
from ...errors import InputError, OptionsError
from ...seeds import derive_seed
from ..base import MITSUBA, Engine
from ..limits import check_raytrace
from .plan import resolve

__all__ = ["RaytraceEngine"]


class RaytraceEngine(Engine):
    """Mitsuba 3: the receiver's geometry, room occlusion and multipath (:mod:`.tracer`)."""

    name = "raytrace"
    options = RaytraceOptions
    requires = MITSUBA
    install = "pip install mitsuba"
    summary = "Mitsuba 3 with the receiver's geometry and the room (occlusion, reflections of every order)"
    reflections = True
    gain_coverage = "extremes"      # costly per pose: the brightest grid pose, the centre, the corners

    def check(self, scene: Scene, poses: np.ndarray, opts: RaytraceOptions) -> None:
        """The receiver's type, then the call's plan (:mod:`.plan`: an OptionsError for a
        multipath mode or angular table the scene cannot have) against the cost bounds."""
        if not isinstance(scene.receiver, (QADA, Photodiode)):
            raise OptionsError(f"engine 'raytrace': receiver.type {scene.receiver.type!r} is not supported")
        if len(poses) == 0:      # its launches are sized by the pose count: none would divide by zero
            raise InputError("poses: none given; the ray tracer renders at least one pose")
        check_raytrace(scene, poses, resolve(scene, len(poses), opts))

    def render(self, scene: Scene, poses: np.ndarray, opts: RaytraceOptions, log=None) -> ChannelResponse:
        from .tracer import render_raytrace   # Mitsuba

        return render_raytrace(scene, poses, opts)

    def describe(self, response: ChannelResponse) -> str:
        d = response.diagnostics
        if not isinstance(d, RaytraceDiagnostics) or d.bounces == 0:
            return "engine raytrace: the receiver's geometry, direct light only (no reflections)"
        mode = {"cache": "radiance cache", "path": "path tracing"}.get(d.multipath_mode, d.multipath_mode)
        if d.bounces == "all":
            tail = "" if d.truncation is None else f"; the rest by {d.truncation.method.split(' (')[0]}"
            tr = d.truncation
            if tr is not None and not tr.converged:        # say it where the result is read
                e = tr.error_fraction
                e = max(e) if isinstance(e, list) else e
                tail += (f"; not converged to {tr.tolerance:g}: up to {e:.3g} of the reflected light may be missing"
                         if e is not None else "; not converged: the missing light is not bounded")
            return (f"engine raytrace: the receiver's geometry, every reflection order ({d.orders_traced} traced "
                    f"by {mode}{tail})")
        return f"engine raytrace: the receiver's geometry, {d.bounces} reflection order(s) ({mode})"

    def chunk_options(self, opts: RaytraceOptions, seed: int, chunk: int) -> RaytraceOptions:
        """Every chunk its own Monte Carlo stream: the seed from the study's and the chunk's index."""
        return self.with_options(opts, seed=derive_seed(seed, 1, chunk), progress=False)

    def gain_options(self, response: ChannelResponse) -> RaytraceOptions:
        """The response's reflection orders, direct samples, source model and multipath estimator,
        seed 0 and the other options at their defaults (the gain needs the light's level, not its
        noise), no bar."""
        d = response.diagnostics
        if not isinstance(d, RaytraceDiagnostics):
            return self.with_options({}, progress=False, seed=0)
        kw = {"bounces": d.bounces, "samples": d.samples, "source": d.source}
        if d.multipath_mode in ("cache", "path"):      # the same estimator of the reflected light
            kw["multipath"] = d.multipath_mode
        return self.with_options({k: v for k, v in kw.items() if v is not None}, progress=False, seed=0)
