"""qadasim — physics-based simulator of infrared indoor positioning with a QADA receiver.

Data flow: scene → :func:`render` → signal chain → image points → PnP → study → report.

=================  ==========================================================================
name               what it is
=================  ==========================================================================
load_scene         a scene TOML (or a bundled name) → validated :class:`Scene`
render             scene + poses → :class:`ChannelResponse` (``engine="analytic"|"raytrace"``)
locate, estimate   the end-to-end pose estimate, noise-free or through the CDMA signal chain
summarize          absolute-error statistics of an :class:`Estimate`
=================  ==========================================================================

``import qadasim`` does not import Mitsuba; the ray tracer loads when it is first used.
"""
from .channel import ChannelResponse
from .config import RaytraceOptions, Scene, load_scene, scene_to_si
from .engines import render
from .errors import BackendError, InputError, OptionsError, ResourceError, SceneError, StudyError
from .geometry import Pose, pose_errors, project, rotation_matrix
from .pipeline import Estimate, estimate, locate, summarize
from .version import __version__

__all__ = ["__version__", "Scene", "SceneError", "StudyError", "OptionsError", "InputError", "ResourceError",
           "BackendError",
           "RaytraceOptions", "load_scene", "scene_to_si", "Pose", "pose_errors", "project", "rotation_matrix",
           "ChannelResponse", "render", "locate", "estimate", "summarize", "Estimate"]
