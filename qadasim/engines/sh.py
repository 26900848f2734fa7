"""Real spherical harmonics: evaluation, quadrature, projection and fast batched rotation.

A function on the sphere f(ω) is kept as coefficients f_lm = ∫ f Y_lm dω of the orthonormal real
harmonics up to degree n, at index ``l² + l + m`` (−l ≤ m ≤ l). The integral of a product is then
the dot product of the coefficients: ∫ f g dω = Σ f_lm g_lm, exactly when either function is
band-limited to degree n.

Rotating a function, (T_R f)(ω) = f(Rᵀω), maps its coefficients band by band with a matrix D(R)
(T_{R₁R₂} = T_{R₁} T_{R₂}). For a batch of rotations :func:`rotate` uses the Z-X-Z-X-Z
factorisation R = Rz(a) Rx(−90°) Rz(b) Rx(90°) Rz(c) (a, b, c the ZYZ Euler angles, Ry(b) =
Rx(−90°) Rz(b) Rx(90°)): the two fixed 90° matrices are computed once by quadrature, and a
rotation about z mixes only the (m, −m) pairs, so a batch costs two small dense products per band.

===============  ==================================================================================
function         what it gives
===============  ==================================================================================
``real_sh``      Y_lm at directions (…, 3) → (…, (n+1)²)
``quadrature``   directions and weights exact for degree ≤ 2·n_theta − 1 in cos θ, < n_phi in φ
``project``      coefficients of sampled values
``project_grid`` the same on the ``quadrature`` grid, fast (FFT in φ, then Legendre in θ)
``rotate``       the coefficients of T_R f for a batch of rotations
===============  ==================================================================================
"""
from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from functools import lru_cache

import numpy as np
from scipy.special import sph_harm_y

__all__ = ["n_coeffs", "real_sh", "quadrature", "project", "project_grid", "rotate", "zyz_angles",
           "rotation_matrix_sh"]


def n_coeffs(n: int) -> int:
    """Coefficients up to degree n: (n + 1)²."""
    return (n + 1) ** 2


def real_sh(n: int, v: np.ndarray) -> np.ndarray:
    """Real orthonormal spherical harmonics Y_lm up to degree ``n`` at unit vectors ``v`` (…, 3).

    m > 0: √2 (−1)^m Re Y_l^m, m < 0: √2 (−1)^m Im Y_l^|m|, m = 0: Y_l^0 (Condon–Shortley phase
    as scipy's). Returns (…, (n+1)²)."""
    v = np.asarray(v, float)
    shape = v.shape[:-1]
    v = v.reshape(-1, 3)
    theta = np.arccos(np.clip(v[:, 2], -1.0, 1.0))
    phi = np.arctan2(v[:, 1], v[:, 0])
    out = np.empty((v.shape[0], n_coeffs(n)))
    for l in range(n + 1):
        for m in range(0, l + 1):
            y = sph_harm_y(l, m, theta, phi)
            if m == 0:
                out[:, l * l + l] = y.real
            else:
                s = np.sqrt(2.0) * (-1) ** m
                out[:, l * l + l + m] = s * y.real
                out[:, l * l + l - m] = s * y.imag
    return out.reshape(shape + (n_coeffs(n),))


def quadrature(n_theta: int, n_phi: int, phi_shift: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre nodes in cos θ × uniform φ (shifted by ``phi_shift`` [rad]): directions
    (n_theta·n_phi, 3) and weights [sr] summing to 4π."""
    x, w = np.polynomial.legendre.leggauss(n_theta)
    phi = phi_shift + 2 * np.pi * np.arange(n_phi) / n_phi
    ct, ph = np.meshgrid(x, phi, indexing="ij")
    st = np.sqrt(1 - ct**2)
    v = np.stack([st * np.cos(ph), st * np.sin(ph), ct], axis=-1).reshape(-1, 3)
    return v, np.repeat(w, n_phi) * (2 * np.pi / n_phi)


def project(values: np.ndarray, Y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Coefficients Σ_i w_i f(ω_i) Y_lm(ω_i) of samples ``values`` (…, N) with ``Y`` (N, S)."""
    return np.einsum("...i,is->...s", np.asarray(values, float) * w, Y)


@lru_cache(maxsize=8)
def _ring_table(n: int, n_theta: int) -> np.ndarray:
    """θ-parts A_l|m|(θ_i) of the real harmonics on the Gauss–Legendre rings, (n_theta, S):
    Y_lm(θ, φ) = A_l|m|(θ) · (cos mφ for m ≥ 0, sin |m|φ for m < 0)."""
    x, _ = np.polynomial.legendre.leggauss(n_theta)
    A = real_sh(n, np.stack([np.sqrt(1 - x**2), np.zeros_like(x), x], axis=-1))   # φ = 0: cos terms
    for l in range(1, n + 1):
        for m in range(1, l + 1):
            A[:, l * l + l - m] = A[:, l * l + l + m]
    return A


def project_grid(values: np.ndarray, n: int) -> np.ndarray:
    """Coefficients up to degree ``n`` of samples ``values`` (…, n_theta, n_phi) on the
    ``quadrature(n_theta, n_phi)`` grid (no φ shift): the same sums as :func:`project`, by an FFT
    over each ring (n_phi > 2n is needed) and a Legendre sum over the rings."""
    values = np.asarray(values, float)
    n_theta, n_phi = values.shape[-2:]
    if n_phi <= 2 * n:
        raise ValueError(f"project_grid: n_phi = {n_phi} must exceed 2n = {2 * n}")
    _, w = np.polynomial.legendre.leggauss(n_theta)
    F = np.fft.rfft(values, axis=-1)[..., : n + 1] * (2 * np.pi / n_phi)   # Σ f e^{−imφ}
    G = np.empty(values.shape[:-1] + (n_coeffs(n),))
    for l in range(n + 1):
        G[..., l * l + l] = F[..., 0].real
        for m in range(1, l + 1):
            G[..., l * l + l + m] = F[..., m].real          # Σ f cos mφ
            G[..., l * l + l - m] = -F[..., m].imag         # Σ f sin mφ
    return np.einsum("...ts,ts->...s", G, _ring_table(n, n_theta) * w[:, None])


def _rx(deg: float) -> np.ndarray:
    t = np.radians(deg)
    c, s = np.cos(t), np.sin(t)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


@lru_cache(maxsize=8)
def _fixed(n: int) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """Per band l ≤ n, the matrices of T_{Rx(90°)} and T_{Rx(−90°)} (exact quadrature)."""
    return tuple(rotation_matrix_sh(n, _rx(90.0))), tuple(rotation_matrix_sh(n, _rx(-90.0)))


def rotation_matrix_sh(n: int, R: np.ndarray) -> list[np.ndarray]:
    """The band matrices D^l of T_R for one rotation R (3, 3), by quadrature (slow; exact)."""
    v, w = quadrature(n + 2, 2 * n + 3)
    Y = real_sh(n, v)
    Yr = real_sh(n, v @ R)                          # Y(Rᵀ ω): rows are ω, (v @ R)_i = Rᵀ v_i
    full = np.einsum("i,is,it->st", w, Y, Yr)       # ∫ Y_s(ω) Y_t(Rᵀω) dω
    return [full[l * l:(l + 1) ** 2, l * l:(l + 1) ** 2] for l in range(n + 1)]


def zyz_angles(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, b, c) with R = Rz(a) Ry(b) Rz(c) for rotations (P, 3, 3) [rad]."""
    R = np.asarray(R, float)
    b = np.arccos(np.clip(R[:, 2, 2], -1.0, 1.0))
    sb = np.sin(b)
    regular = sb > 1e-9
    a = np.where(regular, np.arctan2(R[:, 1, 2], R[:, 0, 2]), 0.0)
    c = np.where(regular, np.arctan2(R[:, 2, 1], -R[:, 2, 0]), 0.0)
    # b ≈ 0 or π: only a ± c is defined; put it all in a
    a = np.where(regular, a, np.where(R[:, 2, 2] > 0, np.arctan2(R[:, 1, 0], R[:, 0, 0]),
                                      np.arctan2(-R[:, 1, 0], -R[:, 0, 0])))
    return a, b, c


def _rz(x: np.ndarray, angle: np.ndarray, n: int) -> np.ndarray:
    """T_{Rz(angle)} on coefficients laid out (S, P, Q), in place: mixes (m, −m):
    g_m = f_m cos mφ − f_−m sin mφ, g_−m = f_m sin mφ + f_−m cos mφ."""
    for m in range(1, n + 1):
        c = np.cos(m * angle).astype(x.dtype)[:, None]
        s = np.sin(m * angle).astype(x.dtype)[:, None]
        ip = np.array([l * l + l + m for l in range(m, n + 1)])
        fp, fm = x[ip], x[ip - 2 * m]
        x[ip] = fp * c - fm * s
        x[ip - 2 * m] = fp * s + fm * c
    return x


def _band(x: np.ndarray, mats: tuple[np.ndarray, ...], n: int) -> np.ndarray:
    """A fixed matrix per band on (S, P, Q) coefficients: one matrix product per band."""
    out = np.empty_like(x)
    for l in range(n + 1):
        sl = slice(l * l, (l + 1) ** 2)
        out[sl] = (mats[l] @ x[sl].reshape(2 * l + 1, -1)).reshape(x[sl].shape)
    return out


def rotate(coef: np.ndarray, R: np.ndarray, n: int, chunk: int = 512, dtype=np.float64,
           workers: int | None = None) -> np.ndarray:
    """Coefficients of T_R f for each rotation: ``coef`` (S, Q), ``R`` (P, 3, 3) → (S, P, Q)
    (coefficient-major, so each band's fixed matrix is one matrix product over the batch; poses
    in chunks that stay in the CPU's cache, spread over ``workers`` threads, default one per
    core: numpy releases the GIL in the products); ``dtype`` float32 halves the memory traffic
    (relative error ~1e-7)."""
    R = np.asarray(R, float)
    coef = np.asarray(coef, dtype)
    plus, minus = _fixed(n)
    if dtype != np.float64:
        plus, minus = tuple(m.astype(dtype) for m in plus), tuple(m.astype(dtype) for m in minus)
    a, b, c = zyz_angles(R)
    P = R.shape[0]
    out = np.empty((coef.shape[0], P, coef.shape[1]), dtype)

    def one(p0: int) -> None:
        sl = slice(p0, min(P, p0 + chunk))
        x = np.repeat(coef[:, None, :], sl.stop - sl.start, axis=1)   # (S, chunk, Q)
        x = _rz(x, c[sl], n)
        x = _band(x, plus, n)
        x = _rz(x, b[sl], n)
        x = _band(x, minus, n)
        out[:, sl] = _rz(x, a[sl], n)

    starts = range(0, P, chunk)
    nw = min(workers or os.cpu_count() or 1, len(starts))
    if nw > 1:
        with ThreadPoolExecutor(nw) as pool:
            list(pool.map(one, starts))
    else:
        for p0 in starts:
            one(p0)
    return out
