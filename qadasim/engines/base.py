"""The engine interface: what an engine is to the rest of qadasim.

An engine turns a scene and a batch of poses into a :class:`~qadasim.channel.ChannelResponse`.
Everything else — ``--engine`` and its flags, study files, the automatic front-end gain, the cost
checks — reaches an engine only through this class and the table of :mod:`.plugins`, so a new
engine is one module with a subclass (and its options model) plus one row of that table, or an
entry point of another package.

==================  ==========================================================================
member              what it is
==================  ==========================================================================
name                the engine's name (``--engine``, a study's ``[engine] name``)
options             its options model (:class:`~qadasim.config.EngineOptions`): one validated
                    default per option, one command-line flag per field
requires            import names of the optional packages it needs; their ImportError becomes a
                    :class:`~qadasim.errors.BackendError` naming the engine
summary             one line for ``--help``
reflections         whether it models the room's reflected light (False: line of sight only)
gain_coverage       how the automatic gain (:mod:`qadasim.signal.gain`) includes its reflected
                    light in a room: None (it has none), ``"grid"`` (the gain's whole pose grid is
                    rendered with it: cheap per pose), ``"extremes"`` (the brightest grid pose,
                    the centre and the corners: costly per pose)
check()             refuse a call it cannot do, or that costs too much, before any work
render()            the response (its ``options`` and ``diagnostics`` set)
chunk_options()     the options of one chunk of a study: its seed policy
prepare()           work that every chunk of a study shares, done once before the workers start
gain_options()      the options the automatic gain renders with, from a response's own
gain_poses()        the poses the automatic gain renders at (default: as asked)
describe()          one line on the light a response holds (the engine and its reflections)
==================  ==========================================================================
"""
from __future__ import annotations

from contextlib import contextmanager
from typing import Any, Callable, ClassVar

import numpy as np
from pydantic import ValidationError

from ..channel import ChannelResponse
from ..config import AnalyticOptions, EngineOptions, Scene
from ..config.resources import check_memory
from ..errors import BackendError, OptionsError

__all__ = ["Engine", "resolve_options", "backend_errors", "MITSUBA", "MITSUBA_INSTALL"]

Log = Callable[[str], None]


def resolve_options(model: type[EngineOptions], engine: str, options: EngineOptions | dict | None = None,
                    **kw) -> EngineOptions:
    """Validated options of ``model`` from a model, a dict and/or keywords (keywords win).

    Raises :class:`~qadasim.errors.OptionsError` naming the option: one the engine does not have,
    a value out of range, or a model of another engine."""
    if isinstance(options, EngineOptions):
        if not isinstance(options, model):
            raise OptionsError(f"options: {type(options).__name__} given for engine {engine!r}")
        data = options.given()
    elif options is None or isinstance(options, dict):
        data = dict(options or {})
    else:
        raise OptionsError(f"options: a {model.__name__}, a dict or None for engine {engine!r}, got "
                           f"{type(options).__name__}")
    data.update(kw)
    unknown = sorted(set(data) - set(model.model_fields), key=str)
    if unknown:
        has = ", ".join(model.model_fields) or "none"
        raise OptionsError(f"{unknown[0]}: not an option of the {engine} engine (its options: {has})")
    try:
        return model(**data)
    except ValidationError as e:
        err = e.errors()[0]
        name = str(err["loc"][0]) if err["loc"] else "options"    # the field, not pydantic's union branch
        raise OptionsError(f"{name}: {err['msg'].removeprefix('Value error, ')} (got {err.get('input')!r})") from None


#: the packages of the ray tracer, and how to get them
MITSUBA = ("mitsuba", "drjit")
MITSUBA_INSTALL = "pip install mitsuba"


@contextmanager
def backend_errors(what: str, requires: tuple[str, ...] = MITSUBA, install: str = MITSUBA_INSTALL):
    """An ImportError of one of the packages ``requires`` becomes a one-line BackendError saying
    ``what`` needed it (the one place this translation is made: every lazy import of an optional
    package runs inside it)."""
    try:
        yield
    except ImportError as e:
        root = (e.name or "").split(".")[0]
        if root not in requires:
            raise
        raise BackendError(f"{what}: cannot import {root} ({e}); {install}") from None


class Engine:
    """Base of the engines (module docstring). Subclasses set the class attributes and
    :meth:`render`; the other methods have defaults that suit a deterministic engine."""

    name: ClassVar[str] = ""
    options: ClassVar[type[EngineOptions]] = AnalyticOptions
    requires: ClassVar[tuple[str, ...]] = ()
    install: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    reflections: ClassVar[bool] = False
    gain_coverage: ClassVar[str | None] = None

    def __repr__(self) -> str:
        return f"<engine {self.name!r}: {self.summary}>"

    def check(self, scene: Scene, poses: np.ndarray, opts: EngineOptions) -> None:
        """Refuse (with an InputError naming the key) what this engine cannot render, and calls
        beyond a stated bound (:class:`~qadasim.errors.ResourceError`). Default: the response's
        memory."""
        check_memory(8.0 * 4 * len(poses) * len(scene.leds) * scene.receiver.quadrants,
                     f"render ({len(poses)} poses)", "render fewer poses per call")

    def render(self, scene: Scene, poses: np.ndarray, opts: EngineOptions, log: Log | None = None
               ) -> ChannelResponse:
        """The optical channel of ``poses`` (P, 6) [m, rad] in ``scene``."""
        raise NotImplementedError

    def chunk_options(self, opts: EngineOptions, seed: int, chunk: int) -> EngineOptions:
        """The options of chunk ``chunk`` of a study with seed ``seed`` (default: unchanged)."""
        return opts

    def prepare(self, scene: Scene, opts: EngineOptions, poses: np.ndarray, log: Log | None = None) -> None:
        """Work every chunk of a study shares, done once before the chunks (default: none)."""

    def gain_options(self, response: ChannelResponse) -> EngineOptions:
        """The options the automatic gain renders the scene's grid with (default: the response's)."""
        return response.options if response.options is not None else self.options()

    def gain_poses(self, poses: np.ndarray, response: ChannelResponse, heights: np.ndarray | None = None
                   ) -> np.ndarray:
        """The poses the automatic gain renders at, for grid ``poses`` (default: as given); ``heights``
        [m]: those of every pose the gain covers (``gain_poses = "call"``; None: the response's)."""
        return poses

    def describe(self, response: ChannelResponse) -> str:
        """One line on the light ``response`` holds: the engine and which reflections (every text
        output of the command line starts with it)."""
        return f"engine {self.name}: {self.summary}"

    def with_options(self, opts: EngineOptions, **kw: Any) -> EngineOptions:
        """``opts`` with ``kw`` set where this engine has the option (validated)."""
        return resolve_options(self.options, self.name, opts,
                               **{k: v for k, v in kw.items() if k in self.options.model_fields})
