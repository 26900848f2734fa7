"""Spectra and responsivity curves: an LED's (or the ambient's) spectrum S(λ) times the diode's
responsivity curve R(λ) gives the effective responsivity

    R_eff = ∫ S(λ) R(λ) dλ / ∫ S(λ) dλ   [A/W],

the photocurrent per watt of that light (photocurrent_i = R_eff,i · P_i per LED i). Without a
curve (``responsivity_curve`` not given) nothing here is used: every LED and the ambient get the
diode's single ``responsivity_a_per_w``, as before.

=============  ==================================================================================
gaussian       S ∝ exp(−(λ − peak)² / 2σ²), σ = fwhm / √(8 ln 2); an LED's peak is its
               ``wavelength_nm``; integrated over peak ± 3 fwhm (the rest is below 10⁻¹¹)
flat           S = 1 from ``low_nm`` to ``high_nm`` (the ambient's default: 400–1100 nm, a neutral
               band over silicon's whole response, neither a lamp's nor the sun's)
table          a CSV file ``nm,relative``: λ strictly ascending, relative ≥ 0 (not all 0), linear
               between rows, zero beyond
curve          a CSV file ``nm,a_per_w`` (or a bundled name, :data:`CURVES`): λ strictly ascending,
               R ≥ 0 and at most the quantum limit λ·q/(h·c) at every row, linear between rows
=============  ==================================================================================

Every wavelength lies in :data:`NM_RANGE`; lines starting with ``#`` are comments. A spectrum
must lie inside the curve's range (a curve says nothing beyond its rows). The integral is
Simpson's rule on the union of both tables' rows and a fine grid, with midpoints: exact for a
table times a curve (piecewise quadratic), and for a Gaussian within ~10⁻¹² of the exact one.
"""
from __future__ import annotations

import csv
import io
import math
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import Field, ValidationInfo, field_validator, model_validator

from ..errors import SceneError
from .base import Strict
from .paths import REPO_ROOT, resolve_file
from .types import Finite

__all__ = ["CURVES", "NM_RANGE", "FlatSpectrum", "GaussianSpectrum", "Spectrum", "SpectrumError", "TableSpectrum",
           "effective_responsivity", "read_curve", "read_table", "resolve_curve"]

#: wavelengths a spectrum or curve may name [nm]: UV-C to short-wave IR (beyond, no silicon or
#: InGaAs diode of this kind responds, and a value outside is a unit slip: µm or m)
NM_RANGE = (200.0, 2000.0)

#: h·c/q [nm·A/W]: the quantum limit R ≤ λ/1239.84 A/W (one electron per photon)
HC_OVER_Q_NM = 1239.84198

#: the bundled curves by name (``responsivity_curve = "si-pin"``)
CURVES = {"si-pin": REPO_ROOT / "assets" / "responsivity" / "si_pin.csv"}

#: a Gaussian's integration span: peak ± SPAN_FWHM · fwhm (±7.06 σ)
SPAN_FWHM = 3.0

#: points of the fine grid of every integral (the tables' rows are added)
GRID = 4001


class SpectrumError(SceneError):
    """A spectrum or curve file that cannot be used (the message names the file, the line and why)."""


# --------------------------------------------------------------------------- files
def _rows(path: str, what: str, value: str) -> tuple[np.ndarray, np.ndarray]:
    """(nm, values) of a two-column CSV, checked: finite, λ strictly ascending in NM_RANGE, values ≥ 0."""
    name = Path(path).name
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise SpectrumError(f"{what} {name}: not a UTF-8 text file") from None
    data, header = [], False
    for i, r in enumerate(csv.reader(io.StringIO(text)), start=1):
        if not r or not any(x.strip() for x in r) or r[0].lstrip().startswith("#"):
            continue
        if not data and not header:
            try:
                float(r[0])
            except ValueError:                      # the header line (nm,relative)
                header = True
                continue
        if len(r) != 2:
            raise SpectrumError(f"{what} {name}: line {i}: {len(r)} values, expected 2 (nm,{value})")
        try:
            nm, v = float(r[0]), float(r[1])
        except ValueError:
            raise SpectrumError(f"{what} {name}: line {i}: not a number in {','.join(r)!r}") from None
        if not (math.isfinite(nm) and math.isfinite(v)):
            raise SpectrumError(f"{what} {name}: line {i}: not a finite number in {','.join(r)!r}")
        if not NM_RANGE[0] <= nm <= NM_RANGE[1]:
            raise SpectrumError(f"{what} {name}: line {i}: {nm:g} nm is outside {NM_RANGE[0]:g}–{NM_RANGE[1]:g} nm "
                                "(a unit slip, µm?)")
        if v < 0:
            raise SpectrumError(f"{what} {name}: line {i}: {v:g} is negative")
        if data and nm <= data[-1][0]:
            raise SpectrumError(f"{what} {name}: line {i}: {nm:g} nm does not follow {data[-1][0]:g} nm "
                                "(wavelengths must be strictly ascending)")
        data.append((nm, v))
    if len(data) < 2:
        raise SpectrumError(f"{what} {name}: needs at least two rows of data (nm,{value})")
    a = np.array(data)
    return a[:, 0], a[:, 1]


@lru_cache(maxsize=64)
def read_table(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(nm, relative) of a spectrum file (module docstring), not all zero."""
    nm, rel = _rows(path, "spectrum file", "relative")
    if not rel.max() > 0:
        raise SpectrumError(f"spectrum file {Path(path).name}: every value is 0 (no light)")
    return nm, rel


@lru_cache(maxsize=16)
def read_curve(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(nm, A/W) of a responsivity curve (module docstring), each row below the quantum limit."""
    nm, r = _rows(path, "responsivity curve", "a_per_w")
    limit = nm / HC_OVER_Q_NM
    bad = np.flatnonzero(r > limit)
    if bad.size:
        k = bad[0]
        raise SpectrumError(f"responsivity curve {Path(path).name}: {r[k]:g} A/W at {nm[k]:g} nm is above the quantum "
                            f"limit λ·q/(h·c) = {limit[k]:.4g} A/W (one electron per photon at most)")
    if not r.max() > 0:
        raise SpectrumError(f"responsivity curve {Path(path).name}: every value is 0")
    return nm, r


def resolve_curve(v: str, context=None) -> str:
    """A bundled curve's name as it is, or a curve file's absolute path; the curve is read and checked."""
    if v in CURVES:
        read_curve(str(CURVES[v]))
        return v
    if not Path(v).suffix:
        raise ValueError(f"{v!r} is neither a bundled curve ({', '.join(map(repr, CURVES))}) nor a file (nm,a_per_w CSV)")
    path = resolve_file(v, context, "responsivity curve")
    read_curve(path)
    return path


def curve_of(name: str) -> tuple[np.ndarray, np.ndarray]:
    """(nm, A/W) of a resolved ``responsivity_curve`` value."""
    return read_curve(str(CURVES.get(name, name)))


# --------------------------------------------------------------------------- spectra
def _in_range(lo: float, hi: float, what: str) -> None:
    if lo < NM_RANGE[0] or hi > NM_RANGE[1]:
        raise ValueError(f"{what} spans {lo:g}–{hi:g} nm, beyond {NM_RANGE[0]:g}–{NM_RANGE[1]:g} nm")


class GaussianSpectrum(Strict):
    """A Gaussian line: S ∝ exp(−(λ − peak)²/2σ²), fwhm = σ √(8 ln 2)."""

    type: Literal["gaussian"] = "gaussian"
    fwhm_nm: Finite = Field(gt=0, description="full width at half maximum [nm]")
    peak_nm: Finite | None = Field(None, description="peak [nm]; an LED's is its wavelength_nm (leave it out)")

    def support(self, peak_nm: float | None = None) -> tuple[float, float]:
        p = self.peak_nm if peak_nm is None else peak_nm
        return p - SPAN_FWHM * self.fwhm_nm, p + SPAN_FWHM * self.fwhm_nm

    def knots(self, peak_nm: float | None = None) -> np.ndarray:
        return np.array(self.support(peak_nm))

    def at(self, nm: np.ndarray, peak_nm: float | None = None) -> np.ndarray:
        p = self.peak_nm if peak_nm is None else peak_nm
        sigma = self.fwhm_nm / math.sqrt(8 * math.log(2))
        return np.exp(-0.5 * ((nm - p) / sigma) ** 2)


class FlatSpectrum(Strict):
    """Equal power per nm over a band."""

    type: Literal["flat"] = "flat"
    low_nm: Finite = Field(400.0, description="lower edge [nm]")
    high_nm: Finite = Field(1100.0, description="upper edge [nm]")

    @model_validator(mode="after")
    def _check(self) -> "FlatSpectrum":
        if not self.high_nm > self.low_nm:
            raise ValueError(f"high_nm: {self.high_nm:g} nm must be above low_nm ({self.low_nm:g} nm)")
        _in_range(self.low_nm, self.high_nm, "the band")
        return self

    def support(self, peak_nm: float | None = None) -> tuple[float, float]:
        return self.low_nm, self.high_nm

    def knots(self, peak_nm: float | None = None) -> np.ndarray:
        return np.array(self.support())

    def at(self, nm: np.ndarray, peak_nm: float | None = None) -> np.ndarray:
        return ((nm >= self.low_nm) & (nm <= self.high_nm)).astype(float)


class TableSpectrum(Strict):
    """A tabulated spectrum: a CSV file ``nm,relative`` (module :mod:`qadasim.config.spectrum`)."""

    type: Literal["table"] = "table"
    file: str = Field(description="the CSV file (nm,relative), relative to the scene file")

    @field_validator("file")
    @classmethod
    def _resolve(cls, v: str, info: ValidationInfo) -> str:
        path = resolve_file(v, info.context, "spectrum file")
        read_table(path)                      # SpectrumError (a ValueError) names the problem
        return path

    def support(self, peak_nm: float | None = None) -> tuple[float, float]:
        nm, _ = read_table(self.file)
        return float(nm[0]), float(nm[-1])

    def knots(self, peak_nm: float | None = None) -> np.ndarray:
        return read_table(self.file)[0]

    def at(self, nm: np.ndarray, peak_nm: float | None = None) -> np.ndarray:
        x, y = read_table(self.file)
        return np.interp(nm, x, y, left=0.0, right=0.0)

    def peak(self) -> float:
        x, y = read_table(self.file)
        return float(x[np.argmax(y)])

    def half_power_band(self) -> tuple[float, float]:
        """Lowest and highest λ where the (linear) table reaches half its peak [nm]."""
        x, y = read_table(self.file)
        h = 0.5 * y.max()
        up = np.flatnonzero(y >= h)
        i, j = up[0], up[-1]
        lo = x[i] if i == 0 else x[i - 1] + (h - y[i - 1]) / (y[i] - y[i - 1]) * (x[i] - x[i - 1])
        hi = x[j] if j == len(x) - 1 else x[j] + (y[j] - h) / (y[j] - y[j + 1]) * (x[j + 1] - x[j])
        return float(lo), float(hi)


Spectrum = Annotated[Union[GaussianSpectrum, FlatSpectrum, TableSpectrum], Field(discriminator="type")]


@lru_cache(maxsize=256)          # frozen models hash by value: one integral per spectrum, curve and peak
def effective_responsivity(spectrum: GaussianSpectrum | FlatSpectrum | TableSpectrum | None, curve: str,
                           peak_nm: float | None = None) -> float:
    """∫ S R dλ / ∫ S dλ [A/W] of ``spectrum`` (None: a line at ``peak_nm``, R(peak_nm)) through the
    resolved curve ``curve`` (module docstring). Raises ValueError where the spectrum reaches beyond
    the curve."""
    cx, cy = curve_of(curve)
    if spectrum is None:
        lo = hi = float(peak_nm)
    else:
        lo, hi = spectrum.support(peak_nm)
    if lo < cx[0] or hi > cx[-1]:
        where = f"{lo:g} nm" if lo == hi else f"{lo:g}–{hi:g} nm"
        raise ValueError(f"the light ({where}) reaches beyond the responsivity curve ({cx[0]:g}–{cx[-1]:g} nm)")
    if spectrum is None:
        return float(np.interp(lo, cx, cy))
    inner = cx[(cx > lo) & (cx < hi)]
    x = np.unique(np.concatenate([np.linspace(lo, hi, GRID), inner, spectrum.knots(peak_nm)]))
    x = x[(x >= lo) & (x <= hi)]
    m = 0.5 * (x[1:] + x[:-1])
    h = np.diff(x)

    def simpson(f):
        return float(np.sum(h / 6 * (f(x[:-1]) + 4 * f(m) + f(x[1:]))))

    def s(v):
        return spectrum.at(v, peak_nm)

    return simpson(lambda v: s(v) * np.interp(v, cx, cy)) / simpson(s)
