"""The table of engines: name → engine class, imported when first used (as xarray's ``backends/plugins.py``).

==========  ===========================================  ==================================
name        engine                                       needs
==========  ===========================================  ==================================
analytic    :class:`qadasim.engines.analytic.AnalyticEngine`  —
raytrace    :class:`qadasim.engines.raytrace.RaytraceEngine`  mitsuba, drjit
hybrid      :class:`qadasim.engines.hybrid.HybridEngine`      mitsuba, drjit to build probes
==========  ===========================================  ==================================

Another package adds an engine through the entry-point group ``qadasim.engines``
(``myengine = "mypkg.engine:MyEngine"`` in its ``pyproject.toml``); code adds one with
:func:`register_engine`. An engine is a subclass of :class:`~qadasim.engines.base.Engine`; the
command line, study files and the Python API find it here by name, its options get their flags
from its options model, and nothing else in qadasim names it.
"""
from __future__ import annotations

import importlib

from ..config import EngineOptions
from ..errors import OptionsError
from .base import Engine, resolve_options

__all__ = ["BUILTIN", "GROUP", "AUTO", "engine_names", "get_engine", "register_engine", "unregister_engine",
           "engine_options", "resolve_engine"]

#: the built-in engines, in the order they are listed: name → "module:class"
BUILTIN = {"analytic": "qadasim.engines.analytic:AnalyticEngine",
           "raytrace": "qadasim.engines.raytrace:RaytraceEngine",
           "hybrid": "qadasim.engines.hybrid:HybridEngine"}
#: the entry-point group that other packages list their engines in
GROUP = "qadasim.engines"
#: the name that picks the engine for the scene (:func:`resolve_engine`): the default of the
#: command line and of study files
AUTO = "auto"

_TARGETS: dict[str, str | type[Engine]] = {}
_ENGINES: dict[str, Engine] = {}


def _table() -> dict[str, str | type[Engine]]:
    if not _TARGETS:
        _TARGETS.update(BUILTIN)
        from importlib.metadata import entry_points

        for ep in entry_points(group=GROUP):
            _TARGETS.setdefault(ep.name, ep.value)
    return _TARGETS


def engine_names() -> tuple[str, ...]:
    """The names of every engine: the built-in ones first, then entry points and registered ones."""
    return tuple(_table())


def register_engine(engine: type[Engine] | str, name: str | None = None) -> None:
    """Add an engine class (or a ``"module:class"`` imported when first used) under ``name``
    (default: the class's ``name``); a later registration under a name replaces the earlier."""
    if not isinstance(engine, str) and not (isinstance(engine, type) and issubclass(engine, Engine)):
        raise OptionsError(f"register_engine: needs an Engine class or 'module:class', got {engine!r}")
    if name is None:
        if isinstance(engine, str):
            raise OptionsError("register_engine: give the name of an engine given as 'module:class'")
        name = engine.name
    if not name or not isinstance(name, str):
        raise OptionsError(f"register_engine: an engine needs a name, got {name!r}")
    _table()[name] = engine
    _ENGINES.pop(name, None)


def unregister_engine(name: str) -> None:
    """Remove an engine added by :func:`register_engine` (a built-in one cannot be removed)."""
    if name in BUILTIN:
        raise OptionsError(f"unregister_engine: {name!r} is built in")
    _table().pop(name, None)
    _ENGINES.pop(name, None)


def get_engine(name: str) -> Engine:
    """The engine called ``name`` (imported on first use). Raises OptionsError for an unknown name."""
    if name in _ENGINES:
        return _ENGINES[name]
    table = _table()
    if not isinstance(name, str) or name not in table:
        raise OptionsError(f"engine: unknown engine {name!r}; choose one of {', '.join(table)}")
    target = table[name]
    if isinstance(target, str):
        mod, _, attr = target.partition(":")
        target = getattr(importlib.import_module(mod), attr)
    if not (isinstance(target, type) and issubclass(target, Engine)):
        raise OptionsError(f"engine {name!r}: {target!r} is not a qadasim.engines.base.Engine subclass")
    eng = target()
    _ENGINES[name] = eng
    return eng


def resolve_engine(name: str, scene) -> str:
    """The engine ``name`` stands for in ``scene``: itself, or for :data:`AUTO` the analytic engine
    in free space and, in a room, the hybrid engine where light probes represent it (an empty
    diffuse box), else the ray tracer — so that a room's reflections are never silently left out."""
    if not isinstance(name, str):        # a list or an array would meet the table as unhashable
        raise OptionsError(f"engine: a name ({', '.join(engine_names())} or {AUTO!r}), got {type(name).__name__} "
                           f"{name!r:.60}")
    if name != AUTO:
        return name
    room = scene.room
    if room is None:
        return "analytic"
    return "hybrid" if room.diffuse_box else "raytrace"


def engine_options(engine: str, options: EngineOptions | dict | None = None, **kw) -> EngineOptions:
    """Validated options of ``engine`` from a model, a dict and/or keywords (keywords win).

    Raises :class:`~qadasim.errors.OptionsError` naming the option: unknown engine, an option the
    engine does not have, or a value out of range."""
    eng = get_engine(engine)
    return resolve_options(eng.options, engine, options, **kw)
