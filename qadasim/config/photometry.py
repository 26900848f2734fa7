"""LED photometry files: tabulated relative intensity f(C, γ) from CSV, IES LM-63 and EULUMDAT.

The files are read when a scene is loaded (:class:`~qadasim.config.scene.TablePattern` parses and
checks its file), so every problem is a one-line error of ``qadasim scene``, never a traceback
of ``render``. Only the *shape* of the distribution is used: qadasim scales it so that its
integral over the sphere is the LED's ``power_w`` (the files' candela, cd/klm, mW/sr or %
all give the same pattern).

Angles: γ is the polar angle from the LED's axis (``pointing``; IES/LDT: from nadir for a
downward LED), C the azimuth about it (C-planes, Type C photometry): C = 0 along the world x axis
projected onto the plane normal to the axis (world y if the axis is along x), turned by the
pattern's ``rotation_deg``; C = 90° lies 90° counter-clockwise from it seen from behind the LED
(for an LED pointing down, seen from above: +y).

=========  ===========================================================================================
format     content
=========  ===========================================================================================
CSV        header ``angle_deg,relative`` (or ``relative_percent``, ``percent``): one profile, γ from 0
           up, or a symmetric datasheet profile from −90° (or −γmax) to +γmax, folded onto 0…γmax after
           checking that both halves agree within ``symmetry_tolerance`` of the peak; or
           ``angle_deg,c0,c45,…`` one column per C-plane [deg] (an azimuth-dependent table)
IES        IESNA LM-63-1995/2002/2019 (``IESNA:LM-63-2002`` …, or the 1991 format), Type C
           photometry, ``TILT=NONE`` or ``TILT=INCLUDE``; horizontal angles 0 (axisymmetric), 0–90,
           0–180 or 0–360 (the symmetries of LM-63)
LDT        EULUMDAT: symmetry indicator Isym 0–4, Mc C-planes every Dc, Ng γ angles
=========  ===========================================================================================

Interpolation is linear in γ and periodic-linear in C; zero beyond the last γ. The integral over
the sphere is exact for that interpolant (piecewise-linear f against sin γ dγ, trapezoids in C).
"""
from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import SceneError

__all__ = ["PatternTable", "read_pattern", "read_csv", "read_ies", "read_ldt", "PhotometryError"]


class PhotometryError(SceneError):
    """A pattern file that cannot be used (the message names the file, the line and the reason)."""


#: the largest intensity a table may hold, in whatever unit it uses (cd, cd/klm, mW/sr, %): only
#: the shape is used, and values beyond this overflow the ray tracer's single precision once scaled
MAX_VALUE = 1e12


@dataclass(frozen=True)
class PatternTable:
    """Relative intensity f[c, g] at C-planes ``c`` (n_c,) [rad] in [0, 2π) ascending and polar
    angles ``gamma`` (n_g,) [rad] from 0 ascending; ``omega`` = ∫ f dΩ [sr]; ``source`` the file."""

    c: np.ndarray
    gamma: np.ndarray
    f: np.ndarray
    omega: float
    source: str

    @property
    def axisymmetric(self) -> bool:
        return self.f.shape[0] == 1 or bool(np.all(np.ptp(self.f, axis=0) <= 1e-12 * max(self.f.max(), 1e-300)))

    def average(self) -> np.ndarray:
        """(n_g,) the azimuthal average of f at ``gamma`` (exact for the periodic-linear interpolant)."""
        if self.f.shape[0] == 1:
            return self.f[0].copy()
        w = _c_weights(self.c)
        return (w[:, None] * self.f).sum(0) / (2 * math.pi)

    def relative(self, gamma: np.ndarray, c: np.ndarray | None = None) -> np.ndarray:
        """f at polar angles ``gamma`` [rad] and azimuths ``c`` [rad] (None: the azimuthal average)."""
        g = np.asarray(gamma, float)
        if c is None or self.f.shape[0] == 1:
            prof = self.average() if c is None else self.f[0]
            return np.interp(g, self.gamma, prof, right=0.0)
        g, cc = np.broadcast_arrays(g, np.mod(np.asarray(c, float), 2 * math.pi))
        nodes = np.r_[self.c, self.c[0] + 2 * math.pi]
        cc = np.where(cc < self.c[0], cc + 2 * math.pi, cc)           # into [c₀, c₀ + 2π)
        k = np.clip(np.searchsorted(nodes, cc, side="right") - 1, 0, len(self.c) - 1)
        w = (cc - nodes[k]) / (nodes[k + 1] - nodes[k])
        flat_g, flat_k, flat_w = g.ravel(), k.ravel(), w.ravel()
        res = np.empty(flat_g.shape)
        for j in np.unique(flat_k):
            m = flat_k == j
            a = np.interp(flat_g[m], self.gamma, self.f[j], right=0.0)
            b = np.interp(flat_g[m], self.gamma, self.f[(j + 1) % len(self.c)], right=0.0)
            res[m] = a + flat_w[m] * (b - a)
        return res.reshape(g.shape)


def _c_weights(c: np.ndarray) -> np.ndarray:
    """Trapezoid weights of periodic-linear interpolation over C ∈ [0, 2π) [rad]."""
    d = np.diff(np.r_[c, c[0] + 2 * math.pi])
    return 0.5 * (d + np.roll(d, 1))


def _gamma_integral(g: np.ndarray, f: np.ndarray) -> np.ndarray:
    """∫ f(γ) sin γ dγ of the piecewise-linear f over the table (last axis), exactly."""
    a0, a1 = g[:-1], g[1:]
    f0, f1 = f[..., :-1], f[..., 1:]
    s = (f1 - f0) / (a1 - a0)
    prim = lambda phi, fa, sl, a: -(fa + sl * (phi - a)) * np.cos(phi) + sl * np.sin(phi)
    return np.sum(prim(a1, f0, s, a0) - prim(a0, f0, s, a0), axis=-1)


def _finish(c_deg, g_deg, f, source: str) -> PatternTable:
    c = np.deg2rad(np.asarray(c_deg, float))
    g = np.deg2rad(np.asarray(g_deg, float))
    f = np.asarray(f, float).reshape(len(c), len(g))
    name = Path(source).name
    if not np.all(np.isfinite(f)):
        raise PhotometryError(f"pattern file {name}: a value is not a finite number")
    if np.any(f < 0):
        raise PhotometryError(f"pattern file {name}: intensities must be ≥ 0 (found {f.min():g})")
    if len(g) < 2 or np.any(np.diff(g) <= 0):
        raise PhotometryError(f"pattern file {name}: the polar angles must increase (found {list(np.round(g_deg, 6))[:6]}…)")
    if g[0] < -1e-9 or g[-1] > math.pi + 1e-9:
        raise PhotometryError(f"pattern file {name}: polar angles must lie in 0…180° (found {g_deg[0]:g}…{g_deg[-1]:g})")
    if g[0] > 1e-9:   # the table starts off-axis: nothing is said about the axis; refuse rather than guess
        raise PhotometryError(f"pattern file {name}: the polar angles must start at 0° (found {g_deg[0]:g}°)")
    if len(c) > 1 and (np.any(np.diff(c) <= 0) or c[0] < 0 or c[-1] >= 2 * math.pi - 1e-9):
        raise PhotometryError(f"pattern file {name}: C-planes must increase within 0…360° (found {list(np.asarray(c_deg))})")
    if f.max() <= 0:
        raise PhotometryError(f"pattern file {name}: every intensity is 0")
    if f.max() > MAX_VALUE:
        raise PhotometryError(f"pattern file {name}: intensity {f.max():g} is absurd (more than {MAX_VALUE:g} in any "
                              "unit); only the shape is used, so rescale the table")
    per_plane = _gamma_integral(g, f)
    omega = float(per_plane[0] * 2 * math.pi) if len(c) == 1 else float(np.sum(_c_weights(c) * per_plane))
    if not omega > 0:
        raise PhotometryError(f"pattern file {name}: the pattern emits no power")
    return PatternTable(c=c, gamma=g, f=f, omega=omega, source=str(source))


# --------------------------------------------------------------------------- CSV
_PROFILE = {"relative": 1.0, "relative_percent": 0.01, "percent": 0.01, "relative_pct": 0.01}


def read_csv(path: str, symmetry_tolerance: float = 0.05) -> PatternTable:
    """A CSV pattern (module docstring)."""
    name = Path(path).name
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise PhotometryError(f"pattern file {name}: not a UTF-8 text file") from None
    rows = [r for r in csv.reader(io.StringIO(text)) if r and any(x.strip() for x in r)]
    if not rows:
        raise PhotometryError(f"pattern file {name}: empty")
    head = [h.strip().lower() for h in rows[0]]
    if head[0] != "angle_deg" or len(head) < 2:
        raise PhotometryError(f"pattern file {name}: line 1: expected the header 'angle_deg,relative' (or "
                              f"relative_percent, or C-plane columns c0,c45,…), got {','.join(rows[0])!r}")
    if len(head) == 2 and head[1] in _PROFILE:
        planes, scale = None, _PROFILE[head[1]]
    else:
        try:
            planes = [float(h.removeprefix("c").removesuffix("_deg")) for h in head[1:] if h.startswith("c")]
        except ValueError:
            planes = []
        if len(planes) != len(head) - 1:
            raise PhotometryError(f"pattern file {name}: line 1: columns after angle_deg must be 'relative', "
                                  f"'relative_percent' or C-planes c0,c45,… [deg]; got {','.join(rows[0][1:])!r}")
        scale = 1.0
    data = []
    for i, r in enumerate(rows[1:], start=2):
        if len(r) != len(head):
            raise PhotometryError(f"pattern file {name}: line {i}: {len(r)} values, the header has {len(head)}")
        try:
            v = [float(x) for x in r]
        except ValueError:
            raise PhotometryError(f"pattern file {name}: line {i}: not a number in {','.join(r)!r}") from None
        if not all(math.isfinite(x) for x in v):
            raise PhotometryError(f"pattern file {name}: line {i}: not a finite number in {','.join(r)!r}")
        data.append(v)
    if len(data) < 2:
        raise PhotometryError(f"pattern file {name}: needs at least two rows of data")
    a = np.array(data)
    ang, vals = a[:, 0], a[:, 1:] * scale
    if np.any(np.diff(ang) <= 0):
        i = int(np.flatnonzero(np.diff(ang) <= 0)[0])
        raise PhotometryError(f"pattern file {name}: line {i + 3}: angles must increase ({ang[i]:g} then {ang[i + 1]:g})")
    if ang[0] < 0:                     # a symmetric datasheet profile −γmax…+γmax: fold it
        if planes is not None:
            raise PhotometryError(f"pattern file {name}: negative angles are only allowed in a one-profile table")
        ang, vals = _fold(name, ang, vals[:, 0], symmetry_tolerance)
        vals = vals[:, None]
    if planes is None:
        return _finish([0.0], ang, vals.T, path)
    c = np.array(planes)
    order = np.argsort(c)
    return _finish(c[order], ang, vals.T[order], path)


def _fold(name: str, ang: np.ndarray, f: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Fold a profile over −γmax…+γmax onto 0…γmax (the mean of both halves), checking that the
    halves agree within ``tol`` × the peak at every angle of either half."""
    if ang[-1] <= 0:
        raise PhotometryError(f"pattern file {name}: angles are all negative; give 0…γmax or −γmax…+γmax")
    if not math.isclose(-ang[0], ang[-1], rel_tol=1e-6, abs_tol=1e-6):
        raise PhotometryError(f"pattern file {name}: a symmetric table must span −γ…+γ (found {ang[0]:g}…{ang[-1]:g})")
    g = np.unique(np.round(np.abs(ang), 9))
    pos = np.interp(g, ang, f)
    neg = np.interp(-g, ang, f)
    dev = np.abs(pos - neg)
    peak = float(np.max(f)) or 1.0
    k = int(np.argmax(dev))
    if dev[k] > tol * peak:
        raise PhotometryError(f"pattern file {name}: the halves −γ and +γ disagree by {100 * dev[k] / peak:.3g} % of the "
                              f"peak at {g[k]:g}° (symmetry_tolerance = {tol:g}); give a C-plane table instead")
    return g, 0.5 * (pos + neg)


# --------------------------------------------------------------------------- IES LM-63
def _tokens(lines: list[str], start: int):
    """Whitespace/comma separated numbers from line ``start`` on, with their line numbers."""
    for n, line in enumerate(lines[start:], start=start + 1):
        for tok in line.replace(",", " ").split():
            yield n, tok


def _take(it, count: int, name: str, what: str) -> list[float]:
    out = []
    for _ in range(count):
        try:
            n, tok = next(it)
        except StopIteration:
            raise PhotometryError(f"pattern file {name}: ends before all {what} ({len(out)} of {count})") from None
        try:
            x = float(tok)
        except ValueError:
            raise PhotometryError(f"pattern file {name}: line {n}: {tok!r} is not a number ({what})") from None
        if not math.isfinite(x):
            raise PhotometryError(f"pattern file {name}: line {n}: {tok!r} is not a finite number ({what})")
        out.append(x)
    return out


def _count(x: float, name: str, what: str, least: int = 0) -> int:
    """A count read as a number: an integer ≥ ``least`` (and not absurdly large)."""
    if x != int(x) or x < least or x > 1e7:
        raise PhotometryError(f"pattern file {name}: {what} = {x:g} must be a whole number ≥ {least}")
    return int(x)


def read_ies(path: str) -> PatternTable:
    """An IES LM-63 file (Type C photometry); the horizontal-angle symmetries of LM-63 are expanded."""
    name = Path(path).name
    raw = Path(path).read_bytes()
    text = raw.decode("utf-8", errors="strict") if raw[:3] != b"\xef\xbb\xbf" else raw[3:].decode("utf-8")
    lines = text.splitlines()
    tilt = next((i for i, l in enumerate(lines) if l.strip().upper().startswith("TILT")), None)
    if tilt is None:
        raise PhotometryError(f"pattern file {name}: no TILT= line (not an IES LM-63 file?)")
    first = lines[0].strip().upper() if lines else ""
    if not (first.startswith("IESNA") or first.startswith("[") or tilt == 0):
        raise PhotometryError(f"pattern file {name}: line 1: expected 'IESNA:LM-63-…' or a [KEYWORD] line, got {lines[0][:40]!r}")
    mode = lines[tilt].split("=", 1)[1].strip().upper() if "=" in lines[tilt] else ""
    it = _tokens(lines, tilt + 1)
    if mode == "INCLUDE":
        _take(it, 1, name, "the TILT lamp geometry")
        n_t = _count(_take(it, 1, name, "the TILT angle count")[0], name, "the TILT angle count", 1)
        _take(it, 2 * n_t, name, "the TILT angles and factors")
    elif mode != "NONE":
        raise PhotometryError(f"pattern file {name}: line {tilt + 1}: TILT={mode} (a separate tilt file) is not supported; "
                              "use TILT=NONE")
    head = _take(it, 13, name, "the 13 header numbers")
    n_v, n_h = _count(head[3], name, "the number of vertical angles"), _count(head[4], name, "the number of horizontal angles")
    ptype = _count(head[5], name, "the photometric type")
    if ptype != 1:
        raise PhotometryError(f"pattern file {name}: photometric type {ptype} (only Type C, 1, is supported)")
    if n_v < 2 or n_h < 1:
        raise PhotometryError(f"pattern file {name}: {n_v} vertical and {n_h} horizontal angles; need ≥ 2 and ≥ 1")
    v = np.array(_take(it, n_v, name, "vertical angles"))
    h = np.array(_take(it, n_h, name, "horizontal angles"))
    cd = np.array(_take(it, n_v * n_h, name, "candela values")).reshape(n_h, n_v)
    extra = next(it, None)
    if extra is not None:
        raise PhotometryError(f"pattern file {name}: line {extra[0]}: more numbers than {n_v} × {n_h} candela values")
    if np.any(np.diff(v) <= 0) or np.any(np.diff(h) < 0):
        raise PhotometryError(f"pattern file {name}: vertical and horizontal angles must increase")
    if v[0] > 1e-9 and v[0] >= 90 - 1e-9:
        raise PhotometryError(f"pattern file {name}: vertical angles {v[0]:g}…{v[-1]:g}° light only the upper "
                              "hemisphere (γ from nadir); an LED table starts at 0°")
    if n_h == 1:
        c, f = [0.0], cd
    else:
        c, f = _expand_c(name, h, cd)
    return _finish(c, v, f, path)


def _expand_c(name: str, h: np.ndarray, cd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """LM-63 horizontal symmetries → C-planes over 0…360° (exclusive)."""
    lo, hi = h[0], h[-1]
    if lo != 0:
        raise PhotometryError(f"pattern file {name}: horizontal angles must start at 0° (found {lo:g})")
    if math.isclose(hi, 90):          # quadrant symmetry: mirror to 0–180, then 0–360
        h = np.r_[h, 180 - h[::-1][1:]]
        cd = np.r_[cd, cd[::-1][1:]]
        hi = 180.0
    if math.isclose(hi, 180):         # bilateral about the 0–180 plane
        h = np.r_[h, 360 - h[::-1][1:]]
        cd = np.r_[cd, cd[::-1][1:]]
        hi = 360.0
    if not math.isclose(hi, 360):
        raise PhotometryError(f"pattern file {name}: the last horizontal angle must be 0, 90, 180 or 360° (found {hi:g})")
    return h[:-1], cd[:-1]            # 360° is 0°


# --------------------------------------------------------------------------- EULUMDAT
def read_ldt(path: str) -> PatternTable:
    """A EULUMDAT file: symmetry Isym 0 (none), 1 (axisymmetric), 2 (about C0–C180), 3 (about
    C90–C270), 4 (about both); intensities in cd/klm (only the shape is used)."""
    name = Path(path).name
    raw = Path(path).read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")   # EULUMDAT is ISO-8859-1 by tradition
    lines = [l.strip() for l in text.splitlines()]

    def num(i: int, what: str) -> float:
        if i >= len(lines):
            raise PhotometryError(f"pattern file {name}: ends at line {len(lines)}, before {what} (line {i + 1})")
        try:
            x = float(lines[i].replace(",", "."))
        except ValueError:
            raise PhotometryError(f"pattern file {name}: line {i + 1}: {lines[i]!r} is not a number ({what})") from None
        if not math.isfinite(x):
            raise PhotometryError(f"pattern file {name}: line {i + 1}: {lines[i]!r} is not a finite number ({what})")
        return x

    isym = num(2, "Isym")
    if isym not in (0, 1, 2, 3, 4):
        raise PhotometryError(f"pattern file {name}: line 3: symmetry indicator Isym = {isym:g} (must be 0…4)")
    isym = int(isym)
    mc, ng = _count(num(3, "Mc"), name, "Mc (line 4)"), _count(num(5, "Ng"), name, "Ng (line 6)")
    num(4, "Dc"), num(6, "Dg")        # present and numeric (the angle lists below are what counts)
    if ng < 2 or mc < 1:
        raise PhotometryError(f"pattern file {name}: Mc = {mc}, Ng = {ng}; need Mc ≥ 1 and Ng ≥ 2")
    n_sets = _count(num(25, "the number of lamp sets"), name, "the number of lamp sets (line 26)")
    i = 26 + 6 * n_sets + 10          # lamp sets, then 10 direct ratios
    c = np.array([num(i + k, "C angles") for k in range(mc)])
    i += mc
    g = np.array([num(i + k, "γ angles") for k in range(ng)])
    i += ng
    stored = {0: mc, 1: 1, 2: mc // 2 + 1, 3: mc // 2 + 1, 4: mc // 4 + 1}[isym]
    vals = np.array([num(i + k, "intensities") for k in range(stored * ng)]).reshape(stored, ng)
    rest = [l for l in lines[i + stored * ng:] if l]
    if rest:
        raise PhotometryError(f"pattern file {name}: line {i + stored * ng + 1}: more lines than the {stored} × {ng} "
                              "intensities that Isym, Mc and Ng announce")
    if isym == 1:
        return _finish([0.0], g, vals, path)
    if np.any(np.diff(c) <= 0) or c[0] != 0:
        raise PhotometryError(f"pattern file {name}: C angles must start at 0 and increase")
    if isym == 0:
        return _finish(c, g, vals, path)
    # the stored half (Isym 2, 3) or quarter (Isym 4) of the C-planes, as angles that increase
    # through the stored range, and every C-plane folded into that range by the symmetry
    if isym == 3:                     # C270…C90 stored (through 0); I(C) = I(180 − C)
        signed = (c + 180.0) % 360.0 - 180.0                          # −180…180
        start = int(np.flatnonzero(np.isclose(c, 270.0))[0]) if np.any(np.isclose(c, 270.0)) else None
        have = None if start is None else signed[(start + np.arange(stored)) % mc]
        span, what = (-90.0, 90.0), "C270…C90"
        fold = np.where(np.abs(signed) > 90, np.sign(signed) * 180 - signed, signed)
    else:
        have = c[:stored]
        span, what = ((0.0, 180.0), "C0…C180") if isym == 2 else ((0.0, 90.0), "C0…C90")
        fold = np.where(c > 180, 360 - c, c) if isym == 2 else np.abs((c + 90) % 180 - 90)
    if (have is None or not np.isclose(have[0], span[0]) or not np.isclose(have[-1], span[1])
            or np.any(np.diff(have) <= 0)):
        got = "no C270 plane" if have is None else f"the {stored} stored planes span C{have[0]:g}…C{have[-1]:g}"
        raise PhotometryError(f"pattern file {name}: Isym = {isym} stores {what}, but {got}; the C angles do not "
                              f"fit that symmetry (give every C-plane with Isym = 0)")
    # each C-plane from the stored planes at its folded angle (the stored planes themselves exactly;
    # a plane whose mirror image is not a stored angle by linear interpolation between its neighbours)
    k = np.clip(np.searchsorted(have, fold, side="right") - 1, 0, stored - 2) if stored > 1 else np.zeros(mc, int)
    if stored > 1:
        w = np.clip((fold - have[k]) / (have[k + 1] - have[k]), 0.0, 1.0)[:, None]
        full = (1 - w) * vals[k] + w * vals[k + 1]
    else:
        full = np.repeat(vals, mc, axis=0)
    return _finish(c, g, full, path)


# --------------------------------------------------------------------------- any
FORMATS = {".csv": "csv", ".ies": "ies", ".ldt": "ldt"}


@lru_cache(maxsize=64)
def _read(path: str, fmt: str, tol: float, _mtime: float) -> PatternTable:
    if fmt == "csv":
        return read_csv(path, tol)
    if fmt == "ies":
        return read_ies(path)
    return read_ldt(path)


def read_pattern(path: str, fmt: str = "auto", symmetry_tolerance: float = 0.05) -> PatternTable:
    """Read and check a pattern file (cached by path and modification time)."""
    if fmt == "auto":
        fmt = FORMATS.get(Path(path).suffix.lower(), "")
        if not fmt:
            raise PhotometryError(f"pattern file {Path(path).name}: unknown format; name it .csv, .ies or .ldt, "
                                  "or set format")
    try:
        return _read(str(path), fmt, float(symmetry_tolerance), os.path.getmtime(path))
    except UnicodeDecodeError:
        raise PhotometryError(f"pattern file {Path(path).name}: not a text file") from None
    except OSError as e:
        raise PhotometryError(f"pattern file {Path(path).name}: cannot read ({e.strerror})") from None
