"""The PnP solvers: a table of name → :class:`Solver`, each built from stages.

=========  ===========  ===========  ===============================================================
name       min points   LED plane    stages
=========  ===========  ===========  ===============================================================
``ippe``   4            required     IPPE (Collins & Bartoli 2014, :mod:`.ippe`): both solutions,
                                     the lower reprojection error first, the other kept
``epnp``   4            best fit     EPnP (Lepetit et al. 2009, :mod:`.epnp`) with its planar branch
                                     on the best-fit plane (OpenCV's has none)
``rpnp``   4            any          RPnP (Li, Xu & Xie 2012, :mod:`.rpnp`, written from the paper)
``sqpnp``  3            any          OpenCV SQPnP (:mod:`.opencv`)
``lm``     4            any          IPPE on coplanar LEDs, else (or where IPPE finds nothing)
                                     SQPnP, then Levenberg–Marquardt (:mod:`.lm`): maximum likelihood
=========  ===========  ===========  ===============================================================

``planar`` says how a solver treats the LED set: ``"required"`` (coplanar LEDs only; a set that
is not is refused, and the problems are solved on their best-fit plane), ``"best-fit"`` (nearly
coplanar sets are solved on their best-fit plane, others as given) or ``"any"``.

A solver's ``solve(X, u, planar)`` takes problems that share their visible-point count, in the
plane frame of :func:`~qadasim.estimate.pnp.plane_frame` (a coplanar set lies on z ≈ 0): ``X``
(N, n, 3) [m], ``u`` (N, n, 2) normalized image points [-], ``planar`` (N,) bool; it returns R
(N, 3, 3) and t (N, 3) (camera from plane frame, NaN where it finds none), the alternative
solution (R, t, NaN where there is none) and a reason per problem ('' when fine).
:func:`register_solver` adds one; every entry point (``solve_pnp``, the pipeline, studies, the
command line, design, validate and the twin) finds solvers here.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Callable

import numpy as np
from pydantic import AfterValidator

from ..errors import OptionsError
from .epnp import epnp
from .ippe import ippe
from .lm import normalized_rms, refine_lm
from .opencv import opencv_sqpnp
from .rpnp import rpnp

__all__ = ["Solver", "SOLVERS", "PLANAR", "Algorithm", "get_solver", "solver_names", "register_solver", "flat"]

PLANAR = ("required", "best-fit", "any")

Solve = Callable[[np.ndarray, np.ndarray, np.ndarray],
                 tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Solver:
    """A PnP solver (module docstring): its ``name``, the fewest points it needs, how it treats the
    LED plane, its ``solve`` function, whether that already refines the pose by maximum likelihood
    (``refined``: ``refine=True`` adds nothing), and a one-line ``summary``."""

    name: str
    min_points: int
    planar: str
    solve: Solve
    refined: bool = False
    summary: str = ""

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise OptionsError(f"solver: a name is required, got {self.name!r}")
        if self.planar not in PLANAR:
            raise OptionsError(f"solver {self.name!r}: planar must be one of {', '.join(PLANAR)}, got {self.planar!r}")
        if not (isinstance(self.min_points, int) and self.min_points >= 3):
            raise OptionsError(f"solver {self.name!r}: min_points must be an integer ≥ 3 (6 unknowns, 2 per point)")


# --------------------------------------------------------------------------- stages
def flat(X: np.ndarray, planar: np.ndarray) -> np.ndarray:
    """``X`` with the coplanar problems put exactly on z = 0 (OpenCV's IPPE mirrors the pose otherwise)."""
    Xf = X.copy()
    Xf[planar, :, 2] = 0.0
    return Xf


def _none(N: int) -> tuple[np.ndarray, np.ndarray]:
    return np.full((N, 3, 3), np.nan), np.full((N, 3), np.nan)


def _ippe_stage(X: np.ndarray, u: np.ndarray, planar: np.ndarray):
    """IPPE on the coplanar problems: the solution with the lower reprojection error and the other."""
    N = X.shape[0]
    Xflat = flat(X, planar)
    R, t = _none(N)
    alt_R, alt_t = _none(N)
    if planar.any():
        Rs, ts = ippe(Xflat[planar], u[planar])
        e = np.stack([normalized_rms(Rs[:, k], ts[:, k], Xflat[planar], u[planar]) for k in range(2)], axis=1)
        e = np.where(np.isfinite(e), e, np.inf)
        best = np.argmin(e, axis=1)
        ii = np.arange(len(best))
        idx = np.flatnonzero(planar)
        R[idx], t[idx] = Rs[ii, best], ts[ii, best]
        alt_R[idx], alt_t[idx] = Rs[ii, 1 - best], ts[ii, 1 - best]
    return R, t, alt_R, alt_t


def _reasons(N: int) -> np.ndarray:
    return np.full(N, "", dtype=object)


def _solve_ippe(X, u, planar):
    R, t, aR, at = _ippe_stage(X, u, planar)
    why = _reasons(len(X))
    why[~planar] = "ippe needs coplanar LEDs (use epnp, rpnp, sqpnp or lm)"
    return R, t, aR, at, why


def _solve_lm(X, u, planar):
    """IPPE where the LEDs are coplanar; SQPnP starts the others and those where IPPE found nothing
    (it does at a few symmetric poses on exact data, e.g. (1, 0, 0) m at γ = 120°); then LM."""
    R, t, aR, at = _ippe_stage(X, u, planar)
    redo = ~planar | ~np.all(np.isfinite(t), axis=1)
    if redo.any():
        R[redo], t[redo] = opencv_sqpnp(X[redo], u[redo])
    ok = np.all(np.isfinite(t), axis=1)
    R[ok], t[ok] = refine_lm(R[ok], t[ok], X[ok], u[ok])
    return R, t, aR, at, _reasons(len(X))


def _single(fn: Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]) -> Solve:
    """A solver of one solution per problem as a :data:`Solve` (no alternative, no reasons)."""
    def solve(X, u, planar):
        R, t = fn(X, u, planar)
        aR, at = _none(len(X))
        return R, t, aR, at, _reasons(len(X))
    solve.__doc__ = fn.__doc__
    return solve


def _epnp(X, u, planar):
    """EPnP, its planar branch on the best-fit plane of the nearly coplanar problems."""
    R, t, _ = epnp(np.where(planar[:, None, None], flat(X, planar), X), u)
    return R, t


def _rpnp(X, u, planar):
    R, t, _ = rpnp(X, u)
    return R, t


def _sqpnp(X, u, planar):
    return opencv_sqpnp(X, u)


# --------------------------------------------------------------------------- the table
SOLVERS: dict[str, Solver] = {s.name: s for s in (
    Solver("ippe", 4, "required", _solve_ippe, summary="IPPE, both solutions kept (coplanar LEDs)"),
    Solver("epnp", 4, "best-fit", _single(_epnp), summary="EPnP with its planar branch"),
    Solver("rpnp", 4, "any", _single(_rpnp), summary="RPnP (Li, Xu & Xie 2012)"),
    Solver("sqpnp", 3, "any", _single(_sqpnp), summary="OpenCV SQPnP"),
    Solver("lm", 4, "any", _solve_lm, refined=True,
           summary="maximum likelihood: IPPE or SQPnP refined by Levenberg–Marquardt"),
)}


def solver_names() -> tuple[str, ...]:
    """The names of every solver, built-in first."""
    return tuple(SOLVERS)


def get_solver(name: str) -> Solver:
    """The solver called ``name``; OptionsError naming the choices for an unknown one."""
    if not isinstance(name, str) or name not in SOLVERS:
        raise OptionsError(f"algorithm: unknown {name!r}; choose one of {', '.join(SOLVERS)}")
    return SOLVERS[name]


def _known(name: str) -> str:
    if name not in SOLVERS:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {', '.join(SOLVERS)}")
    return name


#: a solver's name in an options model (validated against the table when the model is built)
Algorithm = Annotated[str, AfterValidator(_known)]


def register_solver(solver: Solver) -> Solver:
    """Add ``solver`` to the table (a later one with the same name replaces it); returns it."""
    if not isinstance(solver, Solver):
        raise OptionsError(f"register_solver: needs a Solver, got {type(solver).__name__}")
    SOLVERS[solver.name] = solver
    return solver
