"""The error types of qadasim (a leaf module: it imports nothing from the package).

Every expected failure is an :class:`InputError` (bad scene, study, options, CSV or argument) or a
:class:`BackendError` (the ray tracer cannot run here). Their messages name the key or argument
and the reason in one line; the command line prints them as ``qadasim <cmd>: error: …`` and exits
with code 2. Anything else that escapes is a bug.
"""
from __future__ import annotations

__all__ = ["one_line", "QadasimWarning", "InputError", "SceneError", "StudyError", "OptionsError", "ResourceError", "ProbeError", "BackendError"]


class QadasimWarning(UserWarning):
    """Something the user should know before trusting a result (the command line prints it as one
    line ``qadasim <cmd>: warning: …``)."""


class InputError(ValueError):
    """Bad user input; the message names the key or argument and the reason."""


class SceneError(InputError):
    """A scene file (or a variant made from it) is invalid."""


class StudyError(InputError):
    """A study file, or the directory of a study run, is invalid."""


class OptionsError(InputError, TypeError):
    """An engine or analysis option is unknown, inapplicable or out of range."""


class ProbeError(InputError):
    """Light probes that are missing, stale, unreadable or cannot be built for a room, or a pose
    outside the probed volume."""


class BackendError(RuntimeError):
    """Mitsuba / Dr.Jit cannot run here; the message says why and how to fix it."""


class ResourceError(InputError):
    """A run would exceed this machine's memory or a stated bound; the message gives the estimate
    and the option to change."""


def one_line(message: str) -> str:
    """A multi-line error (``source: invalid scene`` and one line per problem) as one line: the
    first problem and how many more there are."""
    lines = [l.strip() for l in str(message).splitlines() if l.strip()]
    if len(lines) <= 1:
        return lines[0] if lines else ""
    more = f" (and {len(lines) - 2} more)" if len(lines) > 2 else ""
    return f"{lines[0]}: {lines[1]}{more}"
