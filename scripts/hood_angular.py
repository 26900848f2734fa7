"""Why a hood helps only so much: from which zenith angles the reflected light reaches an
upward-facing receiver, against the zenith angles of the LEDs it must keep in view.

An ideal hood passes every direction within a cone of half-angle θ_c and none outside it. On a
horizontal receiver at x the reflected irradiance it lets through is

    E_R(x, θ_c) = ∫_{θ < θ_c} L_R(x, ω) cos θ dω = Σ_lm c_lm(x) k_lm(θ_c),

c the room's light-probe coefficients and k the harmonic coefficients of cos θ · 1[θ < θ_c],
projected here by quadrature (independent of the design code). The direct irradiance of an LED
in view is I(φ) cos θ / d² (:func:`qadasim.emission.led_intensities`). The script prints, per
point, the LEDs' zenith angles and the reflected/direct irradiance ratio for an ideal cone just
wide enough to see every LED from there, and for no hood; it writes the curves to JSON.

    python scripts/hood_angular.py [--out docs/hood_angular.json]
"""
from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import qadasim as q  # noqa: E402
from qadasim.config import HybridOptions  # noqa: E402
from qadasim.emission import led_intensities  # noqa: E402
from qadasim.engines import sh  # noqa: E402
from qadasim.engines.probes import get_probes  # noqa: E402
from qadasim.errors import InputError  # noqa: E402

POINTS = {"centre": (0.0, 0.0), "mid-edge": (0.5, 0.0), "diagonal": (0.5, 0.5), "corner": (0.9, 0.9)}


def cone_coeffs(n: int, theta_c: np.ndarray, n_theta: int = 2048) -> np.ndarray:
    """(T, S) harmonic coefficients of cos θ · 1[θ < θ_c] (axisymmetric: m = 0 terms only)."""
    x, w = np.polynomial.legendre.leggauss(n_theta)               # x = cos θ
    v = np.stack([np.sqrt(1 - x**2), np.zeros_like(x), x], axis=-1)
    Y0 = sh.real_sh(n, v)                                         # φ = 0; m = 0 columns are φ-free
    k = np.zeros((len(theta_c), sh.n_coeffs(n)))
    for t, tc in enumerate(theta_c):
        f = np.where(x > np.cos(tc), x, 0.0) * w * 2 * np.pi       # ∫ dφ of an axisymmetric function
        for l in range(n + 1):
            k[t, l * l + l] = f @ Y0[:, l * l + l]
    return k


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="aparicio2021-room")
    ap.add_argument("--out", default=None, help="JSON with the curves")
    args = ap.parse_args()
    scene = q.load_scene(args.scene)
    opts = HybridOptions()
    z = float(scene.grid.z_m)
    ps = get_probes(scene, opts)
    iz = int(np.argmin(np.abs(ps.zs - z)))
    mean = ps.coeffs.astype(np.float64)[:, iz]                     # (K, Ny, Nx, L, S)
    thetas = np.radians(np.arange(0, 90.5, 0.5))
    k = cone_coeffs(ps.degree, thetas)
    out = {"scene": scene.name, "probes": ps.key, "z_m": z, "theta_deg": np.degrees(thetas).tolist(), "points": {}}
    print(f"{scene.name}, z = {z:g} m, probes {ps.key} (degree {ps.degree}); per LED:")
    print(f"{'point':>10} {'LED':>4} {'zenith':>7} {'R/D open':>9} {'R/D cone':>9} {'cone':>6}  (± s.e.)")
    for name, (x, y) in POINTS.items():
        ix, iy = int(np.argmin(np.abs(ps.xs - x))), int(np.argmin(np.abs(ps.ys - y)))
        p = np.array([[ps.xs[ix], ps.ys[iy], z]])
        I, d, u = led_intensities(scene.leds, p)
        cos_t = -u[0, :, 2]                                        # LED → point, receiver looks up
        zen = np.degrees(np.arccos(cos_t))
        E_d = I[0] * cos_t / d[0] ** 2
        E_r = np.einsum("kls,ts->ktl", mean[:, iy, ix], k)        # (K, T, L)
        cone = np.radians(zen.max())
        E_rc = np.einsum("kls,s->kl", mean[:, iy, ix], cone_coeffs(ps.degree, np.array([cone]))[0])
        rec = {"position_m": p[0].tolist(), "led_zenith_deg": zen.tolist(), "direct_w_m2": E_d.tolist(),
               "reflected_w_m2": E_r.mean(0).tolist(), "reflected_stderr_w_m2":
               (E_r.std(0, ddof=1) / np.sqrt(E_r.shape[0])).tolist()}
        out["points"][name] = rec
        K = E_r.shape[0]
        for j, led in enumerate(scene.leds):
            r_open, r_cone = E_r[:, -1, j] / E_d[j], E_rc[:, j] / E_d[j]
            print(f"{name:>10} {led.id:>4} {zen[j]:6.1f}° {r_open.mean():6.3f}±{r_open.std(ddof=1) / np.sqrt(K):.3f}"
                  f" {r_cone.mean():6.3f}±{r_cone.std(ddof=1) / np.sqrt(K):.3f} {np.degrees(cone):5.1f}°")
        frac = E_r.mean(0).sum(1) / E_r.mean(0)[-1].sum()
        q50, q90 = (np.degrees(np.interp(f, frac, thetas)) for f in (0.5, 0.9))
        print(f"{'':>10} half the reflected irradiance within {q50:.1f}°, 90 % within {q90:.1f}°")
        rec["half_within_deg"], rec["p90_within_deg"] = float(q50), float(q90)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)
        print(args.out)


if __name__ == "__main__":
    try:
        main()
    except InputError as e:                     # a bad scene or a room the probes cannot represent
        sys.exit(f"hood_angular: {e}")
