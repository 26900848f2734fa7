"""Randomised quasi-Monte Carlo points for the tracer: shifted Fibonacci lattices, hashed seeds.

Direct light integrates an indicator (which pad a ray lands on) over the aperture opening. Its
edges are mostly parallel to the lattice axes (square hole, quadrant boundaries), where the
Fibonacci lattice ``x_i = (i/M, frac(i F_{k−1}/M))`` is exactly stratified in each coordinate, so
the error falls like ~1/M instead of MC's 1/√M. A Cranley–Patterson random shift per
*replica* makes each replica an unbiased, independent estimate; the standard error is the
spread of the K replica means, which is honest for QMC (the i.i.d. formula would overstate it).

Every integer that changes between calls (seed, replica, lattice size) enters kernels as an
opaque Dr.Jit value, so changing it does not recompile (docs/conventions.md §4).

==============  ==========================================================
M               lattice size: the smallest Fibonacci number ≥ the request
g               generator F_{k−1}
K               replicas (independent random shifts) [-]
==============  ==========================================================
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import env  # noqa: F401, I001  (Dr.Jit's environment, before it is imported)
import drjit as dr
import mitsuba as mi


__all__ = ["fibonacci_lattice", "rank1_lattice", "lattice_point", "lattice_start", "lattice_next", "lattice_uv", "shifts", "shift2", "mix32",
           "kronecker_alphas", "Kronecker"]


def fibonacci_lattice(n_min: int) -> tuple[int, int]:
    """(M, g): the smallest Fibonacci number M ≥ n_min (≥ 2) and its predecessor g."""
    a, b = 1, 2
    while b < max(int(n_min), 2):
        a, b = b, a + b
    return b, a


def _zaremba(M: int, g: int) -> int:
    """Zaremba figure of merit: min over dual points of max(1,|h1|)·max(1,|h2|) (larger is better)."""
    h = np.arange(1, M, dtype=np.int64)
    r = (h * g) % M
    r = np.minimum(r, M - r)
    return int(np.min(h * np.maximum(r, 1)))


@lru_cache(maxsize=64)
def rank1_lattice(n: int) -> tuple[int, int]:
    """(M, g): a 2-D rank-1 lattice of exactly M = max(n, 2) points and a good generator.

    The generator is the best (Zaremba index) among the integers near M/φ, φ the golden ratio;
    for Fibonacci M that is the Fibonacci lattice itself.
    """
    M = max(int(n), 2)
    if M <= 3:
        return M, 1
    c = int(round(M / ((1 + 5**0.5) / 2)))
    best = (-1, 1)
    for g in range(max(1, c - 64), min(M - 1, c + 64) + 1):
        if np.gcd(g, M) == 1:
            z = _zaremba(M, g)
            if z > best[0]:
                best = (z, g)
    return M, best[1]


def shifts(seed: int, replica: int, n: int) -> np.ndarray:
    """(n, 2) Cranley–Patterson shifts in [0, 1) for n groups, from (seed, replica) (host side)."""
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, int(replica), 0x51ADA]).random((n, 2))


def mix32(x, y):
    """Hash two UInt32 arrays into one (TEA, 8 rounds): decorrelated seeds for groups/replicas."""

    v0, _ = mi.sample_tea_32(x, y, 8)
    return v0


def shift2(group, salt):
    """Two uniform [0, 1) shifts per group index (UInt32) and salt (UInt32, opaque seed/replica)."""

    a, b = mi.sample_tea_32(group, salt, 8)
    scale = 2.0**-24  # 24 bits: exactly representable, strictly below 1
    return mi.Float(a >> 8) * scale, mi.Float(b >> 8) * scale


def lattice_point(i, M, g, su, sv):
    """Point i of the shifted rank-1 lattice (M, g): ``(frac(i/M + su), frac(i g/M + sv))``.

    ``i``, ``M``, ``g`` are UInt32 arrays (``M``, ``g`` opaque); the product i·g is taken in 64 bits.
    """

    iu = mi.UInt64(i)
    u = mi.Float(mi.Float64(i) / mi.Float64(M)) + su
    v = mi.Float(mi.Float64((iu * mi.UInt64(g)) % mi.UInt64(M)) / mi.Float64(M)) + sv
    u = dr.select(u >= 1.0, u - 1.0, u)
    v = dr.select(v >= 1.0, v - 1.0, v)
    return u, v


def lattice_start(i, M, g):
    """j = i·g mod M (UInt32), the second coordinate's index of lattice point i (64-bit product).

    Lanes that walk the lattice with a fixed stride S then carry j in 32 bits: j ← j + (S·g mod M),
    minus M on overflow, instead of a 64-bit product and modulo per point (which LLVM does not
    vectorise: it was a third of the direct-light kernel's time).
    """

    return mi.UInt32((mi.UInt64(i) * mi.UInt64(g)) % mi.UInt64(M))


def lattice_next(j, step, M):
    """(j + step) mod M for j, step < M (UInt32)."""

    j = j + step
    return dr.select(j >= M, j - M, j)


def lattice_uv(i, j, inv_M: float, su, sv):
    """Point (frac(i/M + su), frac(j/M + sv)) of a shifted rank-1 lattice from its two indices
    (i < M ≤ 2²⁴ is exact in float32; a rounded i/M only moves the point by < 2⁻²⁴, and a
    uniformly shifted point set of any shape estimates without bias)."""

    u = dr.fma(mi.Float(i), inv_M, su)
    v = dr.fma(mi.Float(j), inv_M, sv)
    u = dr.select(u >= 1.0, u - 1.0, u)
    v = dr.select(v >= 1.0, v - 1.0, v)
    return u, v


# --------------------------------------------------------------------------- Kronecker (R_d) sequence
@lru_cache(maxsize=16)
def kronecker_alphas(d: int) -> tuple[int, ...]:
    """32-bit fixed-point generators α_j = φ_d^−(j+1) of Roberts' R_d sequence (φ_d: x^{d+1} = x + 1)."""
    x = 2.0
    for _ in range(200):
        x = (1.0 + x) ** (1.0 / (d + 1))
    return tuple(int(((1.0 / x) ** (j + 1)) % 1.0 * 2**32) & 0xFFFFFFFF for j in range(d))


class Kronecker:
    """Randomly shifted R_d sequence in d dimensions, exact in 32-bit fixed point.

    Point i, dimension j: frac(s_j + i α_j), computed as (s_j + i·α_j) mod 2³² in UInt32 (wrapping
    multiplication), so i up to 2³² loses no precision. ``next()`` returns the dimensions in
    order, like a sampler. The shifts s_j come from a TEA hash of (key, salt, j).

    ==========  ======================================================
    i           (n,) UInt32 point index
    key         (n,) UInt32 per-lane randomisation key (e.g. the pose)
    salt        opaque UInt32 (seed, replica)
    d           dimensions [-]
    ==========  ======================================================
    """

    def __init__(self, i, key, salt, d: int):
        self.i, self.d, self.j = mi.UInt32(i), d, 0
        self.alpha = kronecker_alphas(d)
        self.key = mi.sample_tea_32(mi.UInt32(key), salt, 8)[0]

    def next(self):
        if self.j >= self.d:
            raise IndexError("Kronecker: more dimensions requested than allocated")
        s, _ = mi.sample_tea_32(self.key, mi.UInt32(self.j), 4)
        x = s + self.i * mi.UInt32(self.alpha[self.j])
        self.j += 1
        return mi.Float(x >> 8) * (2.0**-24)
