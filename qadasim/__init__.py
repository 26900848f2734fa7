"""qadasim — physics-based simulator of infrared indoor positioning with a QADA receiver.

Data flow: scene → :func:`render` → signal chain → image points → PnP → study → report.

=================  ==========================================================================
name               what it is
=================  ==========================================================================
load_scene         a scene TOML (or a bundled name) → validated :class:`Scene`
render             scene + poses → :class:`ChannelResponse` (an engine by name:
                   ``"analytic"``, ``"raytrace"``, ``"hybrid"``, or one registered)
locate, estimate   the end-to-end pose estimates, noise-free or through the CDMA signal chain:
                   an :class:`Estimates` set, one :class:`Estimate` per algorithm
summarize          absolute-error statistics of an :class:`Estimate`
register_engine    add an engine (:class:`~qadasim.engines.base.Engine`)
register_solver    add a PnP solver (:class:`~qadasim.estimate.solvers.Solver`)
=================  ==========================================================================

The names load on first use, so ``import qadasim`` is quick and never imports Mitsuba (the ray
tracer loads when it first renders).
"""
from importlib import import_module

from .errors import BackendError, InputError, OptionsError, ProbeError, ResourceError, SceneError, StudyError
from .version import __version__

#: public name → the module that defines it (imported on first use)
_LAZY = {
    "Scene": "config", "RaytraceOptions": "config", "HybridOptions": "config", "load_scene": "config",
    "scene_to_si": "config",
    "Pose": "geometry", "pose_errors": "geometry", "project": "geometry", "rotation_matrix": "geometry",
    "ChannelResponse": "channel",
    "render": "engines", "engine_names": "engines", "engine_options": "engines", "register_engine": "engines",
    "Engine": "engines",
    "Solver": "estimate.solvers", "register_solver": "estimate.solvers", "solver_names": "estimate.solvers",
    "Estimate": "pipeline", "Estimates": "pipeline", "estimate": "pipeline", "locate": "pipeline",
    "summarize": "pipeline",
}

# ``qadasim.estimate`` is the function, not the sub-package of the same name: the package is imported
# here (it is empty), so that importing its modules later never rebinds the name
from . import estimate as _estimate_package  # noqa: E402, F401

del estimate  # noqa: F821  (bound by the import of the sub-package just above)

__all__ = ["__version__", "SceneError", "StudyError", "OptionsError", "InputError", "ResourceError", "ProbeError",
           "BackendError", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'qadasim' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
