"""The electronics error budget: each effect of the receiver as built alone, the prototype profile
combined, and with the remedies (``signal.hardware``, :mod:`qadasim.signal.asbuilt`).

Every row runs the same random floor poses (yaw uniform), seed and noise through the signal chain
and IPPE, on the scene's receiver in free space (line of sight, analytic engine: the budget is the
electronics', not the room's). The noise is the scene's ``physical`` model with its ambient light
(at least 1 W/m², "normal light"), or an SNR when given. The median's standard error is from 200
bootstrap resamples (fixed seed).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...config import Scene
from ...pipeline import estimate
from ..common import DATA, Part, Record

__all__ = ["BUDGET_ROWS", "ElectronicsRow", "ElectronicsBudget", "electronics_budget", "median_stderr"]

_FL = {"flicker_depth": 0.1, "flicker_hz": 100.0}
_MUX = {"channel_delay_s": (0.0, 1 / 3e5, 2 / 3e5)}
_FRAC = {"acquisition": "fractional"}

#: (effect, remedy of the row above or None, ``signal.hardware`` table)
BUDGET_ROWS: tuple[tuple[str, bool, dict], ...] = (
    ("ideal receiver", False, {}),
    ("1 % quadrant gains", False, {"tolerances": {"quadrant_gain": 0.01}}),
    ("TIA pole 100 kHz ± 5 %", False, {"front_end": {"tia_pole_hz": 1e5}, "tolerances": {"tia_pole": 0.05}}),
    ("0.5 % difference-stage gains", False, {"tolerances": {"difference_gain": 0.005}}),
    ("multiplexed ADC, channels 1/3 sample apart", False, {"converter": _MUX}),
    ("fractional receiver (knows the delays)", True, {"converter": _MUX,
                                                      "receiver": _FRAC | {"track_clock": False}}),
    ("ENOB 10 of 12 bits", False, {"converter": {"enob": 10.0}}),
    ("±50 ppm clocks, 0.5 µs sync jitter", False, {"timing": {"clock_ppm": 50.0, "jitter_s": 0.5e-6}}),
    ("fractional receiver", True, {"timing": {"clock_ppm": 50.0, "jitter_s": 0.5e-6}, "receiver": _FRAC}),
    ("random code phases (no synchronisation)", False, {"timing": {"offsets": "random"}}),
    ("fractional receiver", True, {"timing": {"offsets": "random"}, "receiver": _FRAC}),
    ("one-shot (burst) emission, starts jittered 1/6 chip RMS", False,
     {"timing": {"emission": "burst", "jitter_s": 1 / 12500 / 6}}),
    ("fractional receiver", True, {"timing": {"emission": "burst", "jitter_s": 1 / 12500 / 6}, "receiver": _FRAC}),
    ("10 % flicker at 100 Hz, pass band unchanged", False, {"interference": _FL, "receiver": {"reject": "none"}}),
    ("rejecting pass band (the default)", True, {"interference": _FL}),
    ("prototype profile (aparicio2021), combined", False, {"profile": "aparicio2021"}),
    ("fractional receiver", True, {"profile": "aparicio2021", "receiver": _FRAC}),
)


@dataclass(frozen=True)
class ElectronicsRow(Record):
    """One row: the effect, whether it is the remedy of the row above, the ``signal.hardware``
    table, the median 3-D position error with its standard error, the 90th percentile [m] and the
    fraction of fits that are ok."""

    effect: str
    remedy: bool
    hardware: dict[str, Any]
    median_m: float | None
    median_stderr_m: float | None
    p90_m: float | None
    ok: float


@dataclass(frozen=True)
class ElectronicsBudget(Part):
    """The budget's rows and what they share (``poses`` (P, 6) [m, rad] kept for figures only)."""

    noise: str
    snr_db: float | None
    ambient_w_m2: float
    realizations: int
    seed: int
    n_poses: int
    rows: tuple[ElectronicsRow, ...]
    poses: np.ndarray = field(metadata=DATA)


def median_stderr(e: np.ndarray, seed: int = 2, resamples: int = 200) -> float | None:
    """Bootstrap standard error of the median of the finite values of ``e`` (None: fewer than 2)."""
    e = np.asarray(e, float)
    e = e[np.isfinite(e)]
    if e.size < 2:
        return None
    rng = np.random.default_rng(seed)
    return float(np.std([np.median(rng.choice(e, e.size)) for _ in range(resamples)]))


def electronics_budget(scene: Scene, n_poses: int = 24, realizations: int = 8, seed: int = 1,
                       snr_db: float | None = None, rows=BUDGET_ROWS, progress=None) -> ElectronicsBudget:
    """The budget (module docstring) on ``n_poses`` random poses × ``realizations``; ``progress(i, n)``
    is called before each row."""
    rng = np.random.default_rng(seed)
    n = n_poses
    poses = np.c_[rng.uniform(-1, 1, (n, 2)), np.zeros(n), np.zeros((n, 2)), rng.uniform(0, 2 * np.pi, n)]
    base = scene.replace({"room": None}) if scene.room is not None else scene
    amb = max(1.0, base.signal.noise.ambient_w_m2)
    if snr_db is None:
        base = base.replace({"signal.noise.mode": "physical", "signal.noise.ambient_w_m2": amb})
    out = []
    for i, (name, remedy, hw) in enumerate(rows):
        if progress is not None:
            progress(i, len(rows))
        sc = base.replace("signal.hardware", hw) if hw else base
        e = estimate(sc, poses, engine="analytic", realizations=realizations, seed=seed, snr_db=snr_db,
                     algorithm="ippe").only()
        err = e.errors["position"].ravel()
        fin = err[np.isfinite(err)]
        out.append(ElectronicsRow(name, remedy, hw, float(np.median(fin)) if fin.size else None,
                                  median_stderr(err, seed + 1),
                                  float(np.percentile(fin, 90)) if fin.size else None, float(e.ok.mean())))
    return ElectronicsBudget("snr" if snr_db is not None else "physical", snr_db, amb, realizations, seed, n,
                             tuple(out), poses)
